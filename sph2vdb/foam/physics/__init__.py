"""Foam physics: potentials, thresholds, emission, types, motion and merging of diffuse matter."""
