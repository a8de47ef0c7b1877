"""Sequence drivers: a whole particle sequence converted frame by frame, with its settings."""
