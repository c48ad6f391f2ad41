"""Pure motion math: 1-D profiles, 3-D moves, timed trajectories, step quantization.

No I/O and no bus: everything here is plain functions and data, tested directly and
shared by the planner, blender, executor and the offline CLI commands.
"""
