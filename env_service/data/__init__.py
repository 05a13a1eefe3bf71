"""Data files of env_service (test sets); a package so that setuptools ships the JSON."""
