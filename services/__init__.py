"""One package per process (interpreter, planner, blender, executor, recorder,
hardware_sim): each adapts the bus to its core (``gcode``, ``planning``, ``execution``,
``hardware_sim``); ``codec`` translates between the cores' types and the messages."""
