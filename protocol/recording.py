"""Recordings of the bus as MCAP files that Foxglove reads in full: write, read, recover.

Layout (``docs/recordings.md`` has the field tables):

- **Bus channels**: one topic per (key, message type), so every topic has one schema —
  ``/<machine>/<process>/<topic>``, with ``/<type>`` appended where the key carries
  another type too (a motion stream carries ``job_start``, its items and ``end``); the
  key and the type are in the channel's metadata (``key``, ``type``).  JSON messages as
  sent (encoding ``json``, schema ``jsonschema`` exported from ``protocol.messages``).
  Binary frames (``protocol.frames``) as JSON too: their header fields, the decoded items
  as numeric arrays (``x``, ``y``, … per channel) and ``payload``, the frame's exact
  bytes in base64 (what replay sends).  A payload that is neither (a foreign or garbled
  message on a snapcnc key): ``snapcnc.raw``, its bytes in base64.
- **Foxglove channels** (``protocol.foxglove``): ``/scene``, ``/tf``, ``/tool/trail``,
  ``/log`` in Foxglove's own protobuf schemas, ``/measured`` in JSON; metadata
  ``source: view``.  Replay leaves them out: they are not bus messages.
- **Time**: a message's log time is *machine time* (:class:`MachineClock`: the step clock
  while a job runs, continuous across jobs, the wall clock between them), so a
  ``--speed max`` recording plots as a real-time one does; its publish time is the wall
  time the recorder received it.
- **Metadata**: ``snapcnc`` (versions, machine), ``machine_config`` (the validated TOML
  tree as JSON) and ``program/<job>`` (name, text) for each program the interpreter
  accepted.

Chunks are ZSTD-compressed and at most 64 KiB; ``flush`` closes the chunk in progress, so
a writer killed mid-run loses at most what arrived since its last flush.  Recordings of
the earlier layout (frames as raw bytes, one topic per key) read the same.
"""
from __future__ import annotations

import base64
import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from protocol import frames, keys, messages
from protocol.config import AXIS_NAMES, MachineConfig
from protocol.errors import ProtocolError
from protocol.foxglove import CHANNELS, ChannelSpec, FoxgloveView

JSON, JSONSCHEMA = "json", "jsonschema"
VIEW = "view"  # channel metadata ``source`` of the Foxglove channels
CHUNK_BYTES = 64 * 1024
FOOTER_OPCODE = 0x02
FRAME_TYPES = {frames.KIND_STEPS: "frame.steps", frames.KIND_ENCODERS: "frame.encoders",
               frames.KIND_TRACE: "frame.trace"}
DECODED = {"job_start", "job_report", "status", "block", "event", "end"}  # what the clock and the
# view read; the other JSON messages are written as they came, never parsed
STALL_S = 0.5  # no machine time for this long (wall): the clock runs with the wall
_TYPE = re.compile(rb'^\{"type":"([A-Za-z0-9_]+)"')


def payload_type(payload: bytes) -> str:
    """The message type of a payload: a JSON ``type``, ``frame.<kind>``, or ``raw``."""
    if frames.is_frame(payload):
        kind = int.from_bytes(payload[6:8], "little") if len(payload) >= 8 else 0
        return FRAME_TYPES.get(kind, "raw")
    m = _TYPE.match(payload[:80])
    if m:
        name = m.group(1).decode()
        return name if name in messages.REGISTRY else "raw"
    return "raw"


def bus_topic(key: str, kind: str) -> str:
    """The topic of a bus key's messages of one type: ``/<machine>/<process>/<topic>``,
    plus ``/<type>`` unless the key's last chunk names the type (``…/status``)."""
    rest = key[len(keys.ROOT):] if key.startswith(keys.ROOT + "/") else "/" + key
    suffix = kind.replace(".", "_")
    last = rest.rsplit("/", 1)[-1]
    return rest if last in (kind, suffix) else f"{rest}/{suffix}"


# ---- frames as JSON -------------------------------------------------------------------
_NUMBERS = {"type": "array", "items": {"type": "number"}}
_INTEGERS = {"type": "array", "items": {"type": "integer"}}


def _per_axis(names: list[str], items: dict) -> dict:
    return {"type": "object", "properties": {n: items for n in names}}


def frame_schema(kind: str, axes: list[str]) -> dict:
    """The JSON schema of a frame written as JSON (``frame_object``)."""
    props: dict[str, Any] = {
        "job": {"type": "integer"}, "seq": {"type": "integer"},
        "first_period": {"type": "integer"}, "count": {"type": "integer"},
        "payload": {"type": "string", "contentEncoding": "base64",
                    "description": "the frame's bytes as sent (protocol.frames)"}}
    if kind == "frame.steps":
        props["periods"] = {"type": "integer", "description": "control periods it takes"}
        props["steps"] = {"type": "object", "description": "steps per axis in the frame",
                          "properties": {a: {"type": "integer"} for a in AXIS_NAMES}}
    elif kind == "frame.encoders":
        props["period"] = _INTEGERS
        props["counts"] = _per_axis(axes, _INTEGERS)
    else:
        props["period"] = _INTEGERS
        for f in ("reference", "quantized", "measured"):
            props[f] = _per_axis(axes, _NUMBERS)
        props["contour"] = props["tracking"] = _NUMBERS
    return {"title": f"snapcnc.{kind}", "type": "object", "properties": props,
            "required": ["job", "seq", "first_period", "count", "payload"],
            "description": "A binary frame of protocol.frames: its header, its items "
                           "decoded (one array per field and channel), its bytes."}


def frame_object(fr: frames.Frame, payload: bytes, axes: list[str]) -> dict:
    """A frame as JSON: the header, the items decoded per field and channel, the bytes."""
    obj: dict[str, Any] = {"job": fr.job, "seq": fr.seq, "first_period": fr.first_period,
                           "count": len(fr.data),
                           "payload": base64.b64encode(payload).decode()}
    d = fr.data
    if fr.kind == frames.KIND_STEPS:
        motion = d[d["cmd"] == frames.CMD_MOTION]["steps"].astype(np.int64).sum(axis=0)
        obj["periods"] = int(frames.ticks(d).sum())
        obj["steps"] = {a: int(motion[i]) for i, a in enumerate(AXIS_NAMES)}
    elif fr.kind == frames.KIND_ENCODERS:
        obj["period"] = d["period"].tolist()
        obj["counts"] = {a: d["counts"][:, i].tolist() for i, a in enumerate(axes)}
    else:
        obj["period"] = d["period"].tolist()
        for f in ("reference", "quantized", "measured"):
            obj[f] = {a: d[f][:, i].tolist() for i, a in enumerate(axes)}
        obj["contour"], obj["tracking"] = d["contour"].tolist(), d["tracking"].tolist()
    return obj


RAW_SCHEMA = {"title": "snapcnc.raw", "type": "object",
              "description": "a payload on a snapcnc key that is not a snapcnc message",
              "properties": {"payload": {"type": "string", "contentEncoding": "base64"},
                             "bytes": {"type": "integer"}},
              "required": ["payload", "bytes"]}


def schema_of(kind: str, axes: list[str]) -> ChannelSpec:
    """The channel of a bus message type: schema name, encodings, schema data."""
    if kind.startswith("frame."):
        doc = frame_schema(kind, axes)
    elif kind == "raw":
        doc = RAW_SCHEMA
    else:
        doc = messages.json_schema(messages.REGISTRY[kind])
    return ChannelSpec(f"snapcnc.{kind}", JSONSCHEMA, json.dumps(doc).encode(), JSON)


# ---- the machine clock ----------------------------------------------------------------
class MachineClock:
    """Log times on the machine's clock (ns): while a job runs, the start of its machine
    time plus the machine time it reports (its encoder batches' periods, else the
    status's ``machine_time``; the job report's), so a ``--speed max`` run is stretched to the time
    the machine took; between jobs (no new machine time for ``STALL_S`` of wall time) it
    runs with the wall clock.  Never back in time; messages without a machine time of
    their own get the clock's reading."""

    def __init__(self, period_s: float, encoders: bool = True) -> None:
        self.period_s = period_s
        self.now: int | None = None
        self.wall_at = 0  # wall time of the last step forward
        self.idle = True
        self.base: dict[int, int] = {}  # job -> the clock at its machine time 0
        self.encoders = encoders  # the machine's encoder batches give the time (the
        # status's ``machine_time`` runs a little ahead of what the machine measured)

    def reading(self, job: int | None, machine_s: float | None, wall_ns: int) -> int:
        if self.now is None:
            self.now, self.wall_at = wall_ns, wall_ns
        if job is not None and machine_s is not None:
            mt = int(round(machine_s * 1e9))
            if job not in self.base:  # its first: the clock reads this job's time from now
                if self.idle:
                    self.now += max(0, wall_ns - self.wall_at)
                self.base[job] = self.now - mt
            if self.base[job] + mt >= self.now:
                self.now, self.wall_at, self.idle = self.base[job] + mt, wall_ns, False
                return self.now
        if not self.idle and wall_ns - self.wall_at > STALL_S * 1e9:
            self.idle = True
        if self.idle:
            self.now += max(0, wall_ns - self.wall_at)
            self.wall_at = max(self.wall_at, wall_ns)
        return self.now

    def machine_time(self, kind: str, msg) -> tuple[int | None, float | None]:
        """(job, machine time s) a message reports, if it reports one: the machine's own
        encoder batches (their periods); without them (no encoders), the status."""
        if kind == "frame.encoders" and len(msg.data):
            return msg.job, float(msg.data["period"][-1]) * self.period_s
        if kind == "status" and not self.encoders and \
                msg.state in ("auto", "hold", "manual") and msg.job is not None:
            return msg.job, msg.machine_time
        if kind == "job_report" and msg.machine_time > 0:
            return msg.job, msg.machine_time
        return None, None


@dataclass(frozen=True)
class Written:
    """One message to write: its topic and channel, its bytes, its log time."""
    topic: str
    spec: ChannelSpec
    data: bytes
    log_ns: int
    metadata: dict[str, str]


class Transcoder:
    """Bus messages into recorded (and served) channels: the bus message on its own topic
    as JSON, and what the Foxglove view makes of it, all stamped with machine time.  One
    for the recorder and the live Foxglove server (``snapcnc foxglove``)."""

    def __init__(self, cfg: MachineConfig, view: bool = True) -> None:
        self.axes = cfg.encoder_axes
        self.clock = MachineClock(cfg.control_period, bool(cfg.encoder_axes))
        self.view = FoxgloveView(cfg) if view else None
        self.specs: dict[str, ChannelSpec] = {}

    def convert(self, key: str, payload: bytes, wall_ns: int) -> list[Written]:
        kind = payload_type(payload)
        decoded, data = None, payload
        try:
            if kind.startswith("frame."):
                decoded = frames.decode(payload, len(self.axes) if kind != "frame.steps"
                                        else None)
                data = json.dumps(frame_object(decoded, payload, self.axes)).encode()
            elif kind in DECODED:
                decoded = messages.decode(payload)
        except (ProtocolError, ValueError):  # kept, as the bytes it was
            kind, decoded = "raw", None
        if kind == "raw":
            data = json.dumps({"payload": base64.b64encode(payload).decode(),
                               "bytes": len(payload)}).encode()
        job, machine_s = (self.clock.machine_time(kind, decoded) if decoded is not None
                          else (None, None))
        log_ns = self.clock.reading(job, machine_s, wall_ns)
        topic = bus_topic(key, kind)
        spec = self.specs.get(kind) or self.specs.setdefault(kind, schema_of(kind, self.axes))
        out = [Written(topic, spec, data, log_ns, {"key": key, "type": kind})]
        if self.view is not None and decoded is not None:
            out += [Written(t, CHANNELS[t], d, ln, {"source": VIEW})
                    for t, d, ln in self.view.feed(kind, decoded, log_ns)]
        return out


class RecordingWriter:
    """An MCAP file being written: channels made as topics appear."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]],
                 cfg: MachineConfig, view: bool = True) -> None:
        self.path = Path(path)
        self.file = open(self.path, "wb")
        self.writer = Writer(self.file, chunk_size=CHUNK_BYTES,
                             compression=CompressionType.ZSTD)
        self.writer.start(profile="snapcnc", library="snapcnc recorder")
        self.transcoder = Transcoder(cfg, view)
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.sequence: dict[int, int] = {}
        self.messages = self.bytes = 0
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)

    def _channel(self, w: Written) -> int:
        s = w.spec
        if s.schema not in self.schemas:
            self.schemas[s.schema] = self.writer.register_schema(s.schema, s.schema_encoding,
                                                                 s.schema_data)
        cid = self.writer.register_channel(w.topic, s.message_encoding,
                                           self.schemas[s.schema], w.metadata)
        self.channels[w.topic] = cid
        self.sequence[cid] = 0
        return cid

    def add(self, key: str, payload: bytes, wall_ns: int) -> None:
        for w in self.transcoder.convert(key, payload, wall_ns):
            cid = self.channels.get(w.topic) or self._channel(w)
            self.writer.add_message(cid, log_time=w.log_ns, data=w.data,
                                    publish_time=wall_ns, sequence=self.sequence[cid])
            self.sequence[cid] += 1
        self.messages += 1
        self.bytes += len(payload)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.writer.add_metadata(name, data)

    def flush(self) -> None:
        self.writer.flush()

    def finish(self) -> None:
        self.writer.finish()
        self.file.close()


class RecordingError(ValueError):
    """A file that is not a readable recording; the message names it."""


MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Recorded:
    key: str
    type: str
    log_time: int  # ns, machine time (the earlier layout: wall time)
    payload: bytes  # as it was on the bus
    wall_time: int = 0  # ns, when the recorder received it (the MCAP publish time)


def bus_payload(channel: Channel, data: bytes) -> bytes:
    """The bytes a recorded bus message had on the bus."""
    kind = channel.metadata.get("type", "")
    if channel.message_encoding == JSON and (kind.startswith("frame.") or kind == "raw"):
        return base64.b64decode(json.loads(data)["payload"])
    return data  # JSON messages as sent; the earlier layout's frames and raw bytes


def read(path: str | Path) -> tuple[dict[str, dict[str, str]], list[Recorded]]:
    """Metadata and every bus message, in the order recorded (not the Foxglove view)."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            out = [Recorded(ch.metadata.get("key", ch.topic), ch.metadata.get("type", ""),
                            msg.log_time, bus_payload(ch, msg.data), msg.publish_time)
                   for _, ch, msg in reader.iter_messages(log_time_order=False)
                   if ch.metadata.get("source") != VIEW]
    except (McapError, EOFError, ValueError, KeyError) as exc:
        raise RecordingError(f"{path}: not a readable MCAP recording ({exc}); if its "
                             "recorder was killed, `snapcnc recover` it first") from None
    return meta, out


def recover(src: str | Path, dst: str | Path | None = None) -> dict:
    """Rewrite ``src`` (a writer killed mid-file) as a valid MCAP at ``dst`` (default: in
    place) with every record that was complete: read top-level record by record (a chunk
    is one), a damaged one — its CRC or its contents — skipped and counted, until the end
    or a record whose length cannot be right (nothing after it can be found)."""
    src = Path(src)
    dst = Path(dst) if dst is not None else src
    with open(src, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise RecordingError(f"{src}: not an MCAP file (no MCAP magic at its start)")
    tmp = dst.with_name(dst.name + ".recovering")
    schemas: dict[int, int] = {}
    chans: dict[int, int] = {}
    kept, reason = 0, "the file was complete"
    with open(src, "rb") as f, open(tmp, "wb") as out:
        w = Writer(out, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        w.start(profile="snapcnc", library="snapcnc recover")
        damaged, ending = 0, []
        for raw in _top_level_records(f, ending):
            recs = []
            try:
                for rec in StreamReader(io.BytesIO(raw), skip_magic=True,
                                        validate_crcs=True).records:
                    recs.append(rec)
            except EndOfFile:  # the record's end: it was whole
                pass
            except Exception:  # a damaged record: skip it, keep what follows
                damaged += 1
                continue
            for rec in recs:
                if isinstance(rec, Schema):
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    chans[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                       schemas.get(rec.schema_id, 0),
                                                       dict(rec.metadata))
                elif isinstance(rec, Message) and rec.channel_id in chans:
                    w.add_message(chans[rec.channel_id], rec.log_time, rec.data,
                                  rec.publish_time, rec.sequence)
                    kept += 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
        said = [f"{damaged} damaged record(s) skipped"] if damaged else []
        if ending:
            said.append(ending[0])
        if said:
            reason = "; ".join(said)
        w.finish()
    os.replace(tmp, dst)
    return {"messages": kept, "channels": len(chans), "schemas": len(schemas),
            "reason": reason, "file": str(dst)}


def _top_level_records(f, ending: list[str]) -> Iterator[bytes]:
    """The file's top-level records as bytes (opcode, 8-byte length, body), from after
    the magic; ends at the footer, or — said in ``ending`` — at a truncated record or a
    length beyond the file (a damaged length: the records after it cannot be found)."""
    f.seek(0, os.SEEK_END)
    size = f.tell()
    f.seek(len(MAGIC))
    while True:
        head = f.read(9)
        if len(head) < 9:
            ending.append("stopped at the end of what was written (no footer: cut short)")
            return
        length = int.from_bytes(head[1:], "little")
        if length > size - f.tell():
            ending.append(f"stopped at a record of {length} bytes with {size - f.tell()} "
                          "left (cut short, or its length damaged)")
            return
        body = f.read(length)
        yield head + body
        if head[0] == FOOTER_OPCODE:
            return


def messages_of(records: list[Recorded], kind: str) -> Iterator[tuple[Recorded, object]]:
    """The decoded JSON messages of one type, with their records."""
    for r in records:
        if r.type == kind:
            yield r, messages.decode(r.payload)


def frames_of(records: list[Recorded], kind: str, channels: int | None = None
              ) -> Iterator[frames.Frame]:
    for r in records:
        if r.type == kind:
            yield frames.decode(r.payload, channels)
