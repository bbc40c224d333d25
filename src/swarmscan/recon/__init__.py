"""Offline photogrammetry with pycolmap: pose-guided matching, mapping with priors, CPU densification, meshing."""
