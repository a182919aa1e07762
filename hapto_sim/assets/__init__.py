"""Reproducible asset generators (meshes written into ``models/``)."""
