"""Data files shipped with the package (``pkg:NAME`` paths in configs)."""
