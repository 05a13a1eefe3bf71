"""Environments (Stump Tracks, Parkour) on pymunk with the gymnasium API, and env workers."""
