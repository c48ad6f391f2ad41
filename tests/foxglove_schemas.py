"""Reading messages the way Foxglove reads them: protobuf decoded with the schema (the
FileDescriptorSet) the message was written with, then checked against Foxglove's own
published definitions (the ``@foxglove/schemas`` npm package's JSON Schemas)."""
from __future__ import annotations

import base64
import json
import shutil
import subprocess
from functools import lru_cache
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "@foxglove/schemas@2.1.0"
CACHE = Path.home() / ".cache" / "snapcnc-tests" / "foxglove-schemas"
TIME_TYPES = ("google.protobuf.Timestamp", "google.protobuf.Duration")


@lru_cache(maxsize=None)
def message_class(name: str, data: bytes):
    """The protobuf class of ``name`` built from its FileDescriptorSet alone."""
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def _value(fd, v):
    if fd.message_type is not None:
        if fd.message_type.full_name in TIME_TYPES:  # Foxglove's JSON: {sec, nsec}
            return {"sec": v.seconds, "nsec": v.nanos}
        return as_foxglove_json(v)
    if fd.type == fd.TYPE_BYTES:
        return base64.b64encode(v).decode()
    return v


def as_foxglove_json(msg) -> dict:
    """A decoded protobuf message as Foxglove's JSON Schemas describe it (every field,
    enums as numbers, times as {sec, nsec}, bytes in base64)."""
    out = {}
    for fd in msg.DESCRIPTOR.fields:
        v = getattr(msg, fd.name)
        repeated = fd.is_repeated if hasattr(fd, "is_repeated") else \
            fd.label == fd.LABEL_REPEATED
        out[fd.name] = [_value(fd, x) for x in v] if repeated else _value(fd, v)
    return out


def decode(schema_name: str, schema_data: bytes, data: bytes) -> dict:
    cls = message_class(schema_name, bytes(schema_data))
    return as_foxglove_json(cls.FromString(data))


def published_schemas() -> dict[str, dict]:
    """Foxglove's JSON Schemas by title (``foxglove.SceneUpdate`` …), from the npm
    package; the test is skipped where node and npm (or the registry) are not there."""
    npm, node = shutil.which("npm"), shutil.which("node")
    if not npm or not node:
        pytest.skip("node and npm are needed to read Foxglove's published schemas")
    if not (CACHE / "node_modules" / "@foxglove" / "schemas").is_dir():
        CACHE.mkdir(parents=True, exist_ok=True)
        res = subprocess.run([npm, "install", "--prefix", str(CACHE), "--no-audit",
                              "--no-fund", "--silent", PACKAGE], capture_output=True,
                             text=True, timeout=300)
        if res.returncode != 0:
            pytest.skip(f"npm install {PACKAGE} failed: {res.stderr[-300:]}")
    res = subprocess.run([node, "-e", 'process.stdout.write(JSON.stringify('
                          'require("@foxglove/schemas/jsonschema")))'], cwd=CACHE,
                         capture_output=True, text=True, timeout=60, check=True)
    return {v["title"]: v for v in json.loads(res.stdout).values()
            if isinstance(v, dict) and "title" in v}
