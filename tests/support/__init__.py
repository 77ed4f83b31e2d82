"""Helpers shared by the test suite (importable because pyproject.toml puts tests/ on the path)."""
