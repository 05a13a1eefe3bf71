"""Measurements of the software itself; each script prints one JSON object as its last line."""
