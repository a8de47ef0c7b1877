"""Foam at run time: the generator that steps frames, its particle pool, states and output files."""
