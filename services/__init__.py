"""One package per process on the motion path; each is a thin adapter from the bus to a pure core."""
