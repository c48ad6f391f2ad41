"""The simulated machine's process: the bus adapter of ``hardware_sim`` (frames in,
encoder counts and machine events out)."""
