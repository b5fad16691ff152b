"""Geometrically exact references (Exudyn ANCF models) for tests and benches; Exudyn is a test and bench extra, imported lazily."""
