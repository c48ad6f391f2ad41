"""Recorder process: every message on the bus to an MCAP file; and reading, recovering,
replaying and reporting recordings."""
