"""Recorder process: every message on the bus to an MCAP file (the format:
``protocol.recording``; reading, recovering, replaying and reporting: ``snapcnc``)."""
