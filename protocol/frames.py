"""Binary frames: the coprocessor's 16-byte step-buffer entry and encoder sample batches.

An entry is what a real coprocessor would consume (ARCHITECTURE.md, "Machine time"):
``bufferState`` u8 (0 free, 1 being written, 2 ready, 3 being executed), ``cmdType`` u8
(0 motion, 1 spindle, 2 coolant, 3 dwell, 4 spindle orientation) and a 14-byte body.  The motion body is seven
little-endian int16 step counts (X, Y, Z, then spare axes); the other bodies are views of
the same 16 bytes.  A frame message is a 32-byte header followed by its entries, so a
stream of them can carry a sequence number and a job like the JSON streams.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol import VERSION
from protocol.errors import ErrorCode, ProtocolError

FREE, WRITING, READY, EXECUTING = 0, 1, 2, 3
CMD_MOTION, CMD_SPINDLE, CMD_COOLANT, CMD_DWELL, CMD_ORIENT = 0, 1, 2, 3, 4
ORIENT_MODES = ("cw", "ccw", "shortest")  # M19 P: the way the spindle turns to its angle
STEP_AXES = 7

ENTRY = np.dtype([("state", "u1"), ("cmd", "u1"), ("steps", "<i2", (STEP_AXES,))])
SPINDLE_ENTRY = np.dtype([("state", "u1"), ("cmd", "u1"), ("on", "u1"), ("ccw", "u1"),
                          ("rpm", "<f4"), ("pad", "V8")])
COOLANT_ENTRY = np.dtype([("state", "u1"), ("cmd", "u1"), ("flood", "u1"), ("mist", "u1"),
                          ("pad", "V12")])
DWELL_ENTRY = np.dtype([("state", "u1"), ("cmd", "u1"), ("pad0", "V2"), ("periods", "<u4"),
                        ("pad", "V8")])
ORIENT_ENTRY = np.dtype([("state", "u1"), ("cmd", "u1"), ("mode", "u1"), ("pad0", "V1"),
                         ("angle", "<f4"), ("pad", "V8")])  # angle: degrees, 0 ≤ angle ≤ 360
assert all(d.itemsize == 16 for d in (ENTRY, SPINDLE_ENTRY, COOLANT_ENTRY, DWELL_ENTRY,
                                      ORIENT_ENTRY))

MAGIC = b"SNCF"
KIND_STEPS, KIND_ENCODERS, KIND_TRACE = 1, 2, 3
HEADER = np.dtype([("magic", "S4"), ("version", "<u2"), ("kind", "<u2"), ("job", "<u4"),
                   ("count", "<u4"), ("seq", "<u8"), ("first_period", "<u8")])
assert HEADER.itemsize == 32
MAX_FRAME_BYTES = 16 * 1024 * 1024


def encoder_sample(channels: int) -> np.dtype:
    """One encoder sample: the control period it was taken at and the counts per channel."""
    return np.dtype([("period", "<u8"), ("counts", "<i4", (channels,))])


def trace_sample(channels: int) -> np.dtype:
    """One time-aligned measurement (motion.contour): the period, the free reference, the
    commanded (quantised) reference and the encoder position per channel (mm), and the
    contour and tracking errors (mm)."""
    return np.dtype([("period", "<u8"), ("reference", "<f8", (channels,)),
                     ("quantized", "<f8", (channels,)), ("measured", "<f8", (channels,)),
                     ("contour", "<f8"), ("tracking", "<f8")])


def _channels(payload: bytes, count: int, fixed: int, per_channel: int) -> int:
    """Channels of a sample with ``fixed`` bytes plus ``per_channel`` bytes a channel."""
    body = (len(payload) - HEADER.itemsize) // max(count, 1)
    return max(0, (body - fixed) // per_channel)


@dataclass(frozen=True)
class Frame:
    kind: int
    job: int
    seq: int
    first_period: int
    data: np.ndarray  # entries (ENTRY) or encoder samples


def motion_entries(steps: np.ndarray) -> np.ndarray:
    """Ready motion entries from per-period step counts of shape (axes<=7, N)."""
    entries = np.zeros(steps.shape[1], dtype=ENTRY)
    entries["state"] = READY
    entries["cmd"] = CMD_MOTION
    entries["steps"][:, : steps.shape[0]] = steps.T
    return entries


def command_entry(cmd: int, **fields) -> np.ndarray:
    """One ready non-motion entry: ``command_entry(CMD_SPINDLE, on=1, ccw=0, rpm=1000.0)``,
    ``(CMD_COOLANT, flood=1, mist=0)``, ``(CMD_DWELL, periods=n)`` or ``(CMD_ORIENT,
    mode=0, angle=90.0)``, viewed as ENTRY."""
    dtype = {CMD_SPINDLE: SPINDLE_ENTRY, CMD_COOLANT: COOLANT_ENTRY, CMD_DWELL: DWELL_ENTRY,
             CMD_ORIENT: ORIENT_ENTRY}[cmd]
    entry = np.zeros(1, dtype=dtype)
    entry["state"], entry["cmd"] = READY, cmd
    for k, v in fields.items():
        entry[k] = v
    return entry.view(ENTRY)


def ticks(entries: np.ndarray) -> np.ndarray:
    """Control periods each entry takes: a motion entry one, a dwell its ``periods``, a
    spindle, coolant or orientation switch none (it acts at the start of the next period)."""
    out = (entries["cmd"] == CMD_MOTION).astype(np.int64)
    dwell = entries["cmd"] == CMD_DWELL
    if dwell.any():
        out[dwell] = entries[dwell].view(DWELL_ENTRY)["periods"]
    return out


def _check_commands(data: np.ndarray) -> None:
    """Non-motion bodies: flags 0/1, a finite non-negative speed, a dwell of >= 1 period,
    an orientation's mode 0-2 and angle 0-360 degrees."""
    cmd = data["cmd"]
    checks = ((CMD_SPINDLE, SPINDLE_ENTRY,
               lambda e: (e["on"] > 1) | (e["ccw"] > 1) | ~np.isfinite(e["rpm"])
               | (e["rpm"] < 0), "spindle flags must be 0/1 and rpm finite and >= 0"),
              (CMD_COOLANT, COOLANT_ENTRY, lambda e: (e["flood"] > 1) | (e["mist"] > 1),
               "coolant flags must be 0/1"),
              (CMD_DWELL, DWELL_ENTRY, lambda e: e["periods"] == 0,
               "a dwell must last at least one period"),
              (CMD_ORIENT, ORIENT_ENTRY,
               lambda e: (e["mode"] >= len(ORIENT_MODES)) | ~(e["angle"] >= 0)
               | ~(e["angle"] <= 360), "orientation mode must be 0-2 and angle 0-360"))
    for code, dtype, bad_of, what in checks:
        where = np.flatnonzero(cmd == code)
        if where.size:
            bad = where[bad_of(data[where].view(dtype))]
            if bad.size:
                raise ProtocolError(ErrorCode.MALFORMED, f"entry {int(bad[0])}: {what}",
                                    field="entries")


def encode(kind: int, job: int, seq: int, first_period: int, data: np.ndarray) -> bytes:
    header = np.zeros(1, dtype=HEADER)
    header[0] = (MAGIC, VERSION, kind, job, len(data), seq, first_period)
    return header.tobytes() + np.ascontiguousarray(data).tobytes()


def is_frame(payload: bytes) -> bool:
    return payload[:4] == MAGIC


def decode(payload: bytes, channels: int | None = None) -> Frame:
    """Validate and view a frame; ``channels`` is needed for encoder batches."""
    if len(payload) > MAX_FRAME_BYTES:
        raise ProtocolError(ErrorCode.OVERSIZED, f"frame of {len(payload)} bytes exceeds "
                            f"{MAX_FRAME_BYTES}")
    if len(payload) < HEADER.itemsize or payload[:4] != MAGIC:
        raise ProtocolError(ErrorCode.MALFORMED, "frame does not start with a snapcnc frame header")
    h = np.frombuffer(payload, dtype=HEADER, count=1)[0]
    if int(h["version"]) != VERSION:
        raise ProtocolError(ErrorCode.UNSUPPORTED_VERSION, f"frame version {int(h['version'])} is "
                            f"not supported (v{VERSION})", field="version")
    kind = int(h["kind"])
    if kind == KIND_STEPS:
        dtype = ENTRY
    elif kind == KIND_ENCODERS:
        if channels is None:
            channels = _channels(payload, int(h["count"]), 8, 4)
        dtype = encoder_sample(channels)
    elif kind == KIND_TRACE:
        dtype = trace_sample(channels if channels is not None
                             else _channels(payload, int(h["count"]), 24, 24))
    else:
        raise ProtocolError(ErrorCode.MALFORMED, f"unknown frame kind {kind}", field="kind")
    count = int(h["count"])
    if len(payload) != HEADER.itemsize + count * dtype.itemsize:
        raise ProtocolError(ErrorCode.MALFORMED,
                            f"frame of {count} entries has {len(payload)} bytes, "
                            f"expected {HEADER.itemsize + count * dtype.itemsize}",
                            field="count")
    data = np.frombuffer(payload, dtype=dtype, offset=HEADER.itemsize, count=count)
    if kind == KIND_STEPS:
        bad = np.flatnonzero((data["state"] != READY) | (data["cmd"] > CMD_ORIENT))
        if bad.size:
            raise ProtocolError(ErrorCode.MALFORMED, f"entry {int(bad[0])}: state "
                                f"{int(data['state'][bad[0]])} cmd {int(data['cmd'][bad[0]])} "
                                "is not a ready command", field="entries")
        _check_commands(data)
    return Frame(kind, int(h["job"]), int(h["seq"]), int(h["first_period"]), data)
