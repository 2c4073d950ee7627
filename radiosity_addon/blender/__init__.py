"""Blender translation layer: scene extraction, material/light conversion, attribute writing."""
