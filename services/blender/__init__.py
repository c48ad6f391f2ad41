"""Blender process: planned moves in, the timed trajectory out (the look-ahead by
default; the superposition and polynomial blends, or exact stops, on request; core:
``planning.blend``)."""
