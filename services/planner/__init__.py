"""Planner process: canonical blocks in, one exact motion profile per motion block out
(core: ``planning.planner``)."""
