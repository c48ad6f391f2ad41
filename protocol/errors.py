"""Structured errors carried in error replies and events: a code, a message, and where."""
from __future__ import annotations

from enum import StrEnum


class ErrorCode(StrEnum):
    """Every code an error reply or event carries (on the wire: the lower-case string)."""
    MALFORMED = "malformed"  # not a payload v1 can decode
    UNKNOWN_TYPE = "unknown_type"  # a message type v1 does not have
    UNSUPPORTED_VERSION = "unsupported_version"  # a protocol version this is not
    INVALID_FIELD = "invalid_field"  # a field missing, of the wrong type or out of range
    OVERSIZED = "oversized"  # a payload over its size limit
    UNKNOWN_COMMAND = "unknown_command"  # no such command on that process
    REFUSED = "refused"  # not in this state, or not allowed to this caller
    BAD_PROGRAM = "bad_program"  # the G-code program has an error (its line and column)
    INTERNAL = "internal"  # a bug: the process goes on, the request fails
    UNREACHABLE = "unreachable"  # no process answered (said by the caller's side)


class ProtocolError(ValueError):
    """A payload, key or command that v1 does not accept: an :class:`ErrorCode`, a
    message, and where (field, line …)."""

    def __init__(self, code: ErrorCode | str, message: str, **where: object) -> None:
        super().__init__(message)
        self.code = ErrorCode(code).value  # (an unknown code is a bug: said here)
        self.message = message
        self.where = {k: v for k, v in where.items() if v is not None}
