"""Structured errors carried in error replies and events: a code, a message, and where."""
from __future__ import annotations


class ProtocolError(ValueError):
    """A payload, key or command that v1 does not accept.

    ``code`` is one of: malformed, unknown_type, unsupported_version, invalid_field,
    oversized, unknown_command, refused, bad_program, internal.
    """

    def __init__(self, code: str, message: str, **where: object) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.where = {k: v for k, v in where.items() if v is not None}
