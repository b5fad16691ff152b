"""Geometrically exact references (Exudyn, test and bench extra only)."""
