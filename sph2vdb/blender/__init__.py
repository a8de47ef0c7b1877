"""Blender bridge: jobs run in a Blender child process (render, USD export)."""
