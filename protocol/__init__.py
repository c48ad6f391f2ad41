"""snapcnc protocol v1: the single source of message types, frame formats and key expressions.

Imports nothing of the project.  ``protocol.bus`` (the one zenoh adapter) is imported
explicitly by processes that need the bus, so the message and frame definitions stay
importable without zenoh.
"""
VERSION = 1
