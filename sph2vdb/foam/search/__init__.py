"""Foam neighbour search: the fluid grid and cell columns, with their thread and scratch helpers."""
