"""Interpreter process: program text in, canonical blocks out (core: ``gcode``)."""
