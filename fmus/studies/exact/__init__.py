"""Geometrically exact references (Exudyn ANCF models) for tests and benches; imports Exudyn lazily."""
