"""Data files shipped in the wheel, read through importlib.resources."""
