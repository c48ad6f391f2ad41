"""Blender process: planned moves in, the timed trajectory out (exact stop for now)."""
