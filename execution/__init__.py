"""Execution (pure): the machine's states and commands, steps from the timed trajectory,
and the contour measurement of a job."""
