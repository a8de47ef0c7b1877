"""Helpers shared by the tests: synthetic output folders and hand-built particle scenes."""
