"""Radiosity core: numpy arrays in, numpy arrays out. Knows nothing of Blender."""
