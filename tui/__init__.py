"""The terminal UI (Textual) arrives with its own issue; it will reach the machine only
through ``protocol`` on the bus, never by importing ``services``."""
