"""Recordings of the bus as MCAP files: write, read, recover.

Layout: one MCAP channel per (key expression, message type) — a key can carry several
types (a motion stream carries ``job_start``, its items and ``end``), and a channel has
one schema.  JSON messages: message encoding ``json``, schema encoding ``jsonschema``,
the schema exported from ``protocol.messages`` (every one an ``"type": "object"``).
Binary frames (``protocol.frames``): message encoding ``snapcnc-frame``, schema encoding
``snapcnc-numpy``; the schema is a JSON document giving the 32-byte header and the item
layout as numpy dtype descriptions (little-endian), with a text describing them.  A
payload that is neither (a foreign or garbled message on a snapcnc key) goes to a
``snapcnc-raw`` channel whose schema says it is opaque bytes.  Metadata records: ``snapcnc``
(versions, machine), ``machine_config`` (the validated TOML tree as JSON) and
``program/<job>`` (name, text) for each program the interpreter accepted.  Chunks are
ZSTD-compressed and at most 64 KiB; ``flush`` closes the chunk in progress, so a writer
killed mid-run loses at most what arrived since its last flush.
"""
from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from protocol import frames, messages

JSON, JSONSCHEMA = "json", "jsonschema"
FRAME, FRAME_SCHEMA = "snapcnc-frame", "snapcnc-numpy"
RAW = "snapcnc-raw"
CHUNK_BYTES = 64 * 1024
FOOTER_OPCODE = 0x02
FRAME_TYPES = {frames.KIND_STEPS: "frame.steps", frames.KIND_ENCODERS: "frame.encoders",
               frames.KIND_TRACE: "frame.trace"}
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


def _frame_schema(kind: str, channels: int) -> dict:
    item = {"frame.steps": frames.ENTRY, "frame.encoders": frames.encoder_sample(channels),
            "frame.trace": frames.trace_sample(channels)}[kind]
    return {"title": kind, "header": frames.HEADER.descr, "item": item.descr,
            "channels": channels,
            "doc": "A 32-byte header (magic SNCF, version, kind, job, count, seq, "
                   "first_period) followed by `count` items of the `item` layout; for "
                   "encoders and traces `channels` follows from the payload size: "
                   "(len - 32) / count = 8 + 4·channels (encoders), 24 + 24·channels "
                   "(traces). Step entries: see protocol/README.md (16-byte entry)."}


def item_dtype(schema_doc: dict) -> np.dtype:
    """The numpy dtype a binary schema document describes (its ``item``)."""
    return np.dtype([(f[0], f[1], tuple(f[2])) if len(f) == 3 else (f[0], f[1])
                     for f in schema_doc["item"]])


def schema_of(kind: str, channels: int = 2) -> tuple[str, str, bytes]:
    """(name, schema encoding, schema data) for a payload type."""
    if kind.startswith("frame."):
        return (f"snapcnc.{kind}", FRAME_SCHEMA,
                json.dumps(_frame_schema(kind, channels)).encode())
    if kind == "raw":
        return ("snapcnc.raw", RAW, b'{"title": "raw", "doc": "opaque bytes: a payload '
                b'that is not a snapcnc message"}')
    return (f"snapcnc.{kind}", JSONSCHEMA,
            json.dumps(messages.json_schema(messages.REGISTRY[kind])).encode())


class RecordingWriter:
    """An MCAP file being written: channels made as keys and types appear."""

    def __init__(self, path: str | Path, metadata: dict[str, dict[str, str]],
                 channels: int = 2) -> None:
        self.path = Path(path)
        self.file = open(self.path, "wb")
        self.writer = Writer(self.file, chunk_size=CHUNK_BYTES,
                             compression=CompressionType.ZSTD)
        self.writer.start(profile="snapcnc", library="snapcnc recorder")
        self.channels: dict[tuple[str, str], int] = {}
        self.schemas: dict[str, int] = {}
        self.sequence: dict[int, int] = {}
        self.enc_channels = channels
        self.messages = self.bytes = 0
        self.last_time = 0
        for name, data in metadata.items():
            self.writer.add_metadata(name, data)

    def _channel(self, key: str, kind: str) -> int:
        if kind not in self.schemas:
            name, enc, data = schema_of(kind, self.enc_channels)
            self.schemas[kind] = self.writer.register_schema(name, enc, data)
        enc = FRAME if kind.startswith("frame.") else (RAW if kind == "raw" else JSON)
        cid = self.writer.register_channel(key, enc, self.schemas[kind],
                                           {"type": kind})
        self.channels[(key, kind)] = cid
        self.sequence[cid] = 0
        return cid

    def add(self, key: str, payload: bytes, log_time_ns: int) -> None:
        kind = payload_type(payload)
        cid = self.channels.get((key, kind)) or self._channel(key, kind)
        self.last_time = max(self.last_time, log_time_ns)  # never back in time
        self.writer.add_message(cid, log_time=self.last_time, data=payload,
                                publish_time=self.last_time, sequence=self.sequence[cid])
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
    log_time: int  # ns
    payload: bytes


def read(path: str | Path) -> tuple[dict[str, dict[str, str]], list[Recorded]]:
    """Metadata and every message, in the order recorded."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            out = [Recorded(ch.topic, ch.metadata.get("type", ""), msg.log_time, msg.data)
                   for _, ch, msg in reader.iter_messages(log_time_order=False)]
    except (McapError, EOFError, ValueError) as exc:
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
