"""Protocol v1: keys, message validation and schemas, the 16-byte frame, configuration."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.config import ConfigError, load_machine, parse_machine
from protocol.errors import ProtocolError
from protocol.messages import Block, JobStart, LoadProgram, PlannedMove, TrajectoryPiece


def test_key_layout():
    assert keys.stream("sim", "blocks") == "snapcnc/@v1/sim/interpreter/blocks"
    assert keys.credit("sim", "frames") == "snapcnc/@v1/sim/hardware_sim/frames/credit"
    assert keys.command("sim", "planner", "info") == "snapcnc/@v1/sim/planner/cmd/info"
    assert keys.everything() == "snapcnc/@v1/**"
    assert keys.process_of("snapcnc/@v1/sim/executor/status") == "executor"
    with pytest.raises(ValueError):
        keys.key("a/b", "planner", "x")


def test_messages_round_trip_exactly():
    move = PlannedMove(1, 3, 7, "feed", [0.1, 0.2, 0.3], [1 / 3, 2 / 3, 1.0], 0.987654321,
                       0.5, 4, [0.1 / 3] * 15, [[1 / 7, 2 / 7, 3 / 7, 4 / 7, 5 / 7]] * 15,
                       {"t_d": 0.1}, "v", [50.0, 1500.0, 5000.0, 60000.0])
    piece = TrajectoryPiece(1, 4, 0.5, 1.25, move)
    assert messages.decode(messages.encode(piece)) == piece


@pytest.mark.parametrize("payload, code, field", [
    (b"\xff\xfe", "malformed", None),
    (b"{nope", "malformed", None),
    (b"[1, 2]", "malformed", None),
    (b'{"type": "teleport", "v": 1}', "unknown_type", "type"),
    (b'{"type": "block", "v": 2}', "unsupported_version", "v"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": 1}',
     "invalid_field", "start"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "dwell", "line": 1}',
     "invalid_field", "seconds"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": 1, '
     b'"start": [0, 0, 0], "end": [1, 2, "x"]}', "invalid_field", "end[2]"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "dwell", "line": 1, '
     b'"seconds": 1, "center": [1, 2]}', "invalid_field", "center"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": true, '
     b'"end": [1, 2, 3]}', "invalid_field", "line"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": 1, '
     b'"end": [1, 2, 3], "colour": "red"}', "invalid_field", "colour"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": 1, '
     b'"end": [1' + b"0" * 400 + b', 2, 3], "feed": 100}', "invalid_field", "end[0]"),
    (b'{"type": "block", "v": 1, "job": 1, "seq": 0, "kind": "feed", "line": 1, '
     b'"end": [1, 2, 3], "feed": 1' + b"0" * 400 + b'}', "invalid_field", "feed"),
])
def test_bad_payloads_are_structured_errors(payload, code, field):
    with pytest.raises(ProtocolError) as err:
        messages.decode(payload)
    assert err.value.code == code
    assert err.value.where.get("field") == field


def test_oversized_payload(monkeypatch):
    monkeypatch.setattr(messages, "MAX_JSON_BYTES", 100)
    with pytest.raises(ProtocolError) as err:
        messages.decode(b"{" + b" " * 200 + b"}")
    assert err.value.code == "oversized"


def test_expected_type_is_enforced():
    with pytest.raises(ProtocolError, match="expected load_program"):
        messages.decode(messages.encode(Block(1, 0, "rapid", 1, [0, 0, 0], start=[0, 0, 0])),
                        LoadProgram)


def test_json_schema_describes_every_type():
    schemas = messages.all_schemas()
    assert {"load_program", "block", "move", "piece", "status", "job_report", "error"} \
        <= set(schemas)
    s = schemas["block"]
    assert s["properties"]["type"] == {"const": "block"}
    assert set(s["required"]) >= {"type", "v", "job", "seq", "kind", "line"}
    assert {"if": {"properties": {"kind": {"const": "arc"}}},
            "then": {"required": ["start", "end", "center", "normal", "sweep", "turns",
                                  "feed"]}} in s["allOf"]
    assert "arc" in s["properties"]["kind"]["enum"]
    assert schemas["piece"]["properties"]["move"]["properties"]["coeffs"]["type"] == "array"
    assert s["properties"]["start"]["anyOf"][0] == {"type": "array", "items": {"type": "number"},
                                                    "minItems": 3, "maxItems": 3}
    json.dumps(schemas)  # serialisable as published


def test_entry_is_sixteen_bytes_and_frames_round_trip():
    assert frames.ENTRY.itemsize == 16
    steps = np.array([[1, -2, 3], [0, 5, -7], [32767, -32768, 0]], dtype=np.int16)
    entries = frames.motion_entries(steps)
    raw = frames.encode(frames.KIND_STEPS, 9, 4, 1000, entries)
    assert len(raw) == 32 + 3 * 16
    f = frames.decode(raw)
    assert (f.kind, f.job, f.seq, f.first_period) == (frames.KIND_STEPS, 9, 4, 1000)
    assert f.data["steps"][:, :3].T.tolist() == steps.tolist()
    assert np.all(f.data["state"] == frames.READY) and np.all(f.data["cmd"] == 0)
    enc = np.zeros(2, dtype=frames.encoder_sample(2))
    enc["counts"] = [[1, 2], [3, -4]]
    g = frames.decode(frames.encode(frames.KIND_ENCODERS, 9, 0, 8, enc))
    assert g.data["counts"].tolist() == [[1, 2], [3, -4]]


@pytest.mark.parametrize("mutate, code", [
    (lambda b: b[:40], "malformed"),
    (lambda b: b"XXXX" + b[4:], "malformed"),
    (lambda b: b[:4] + b"\x07\x00" + b[6:], "unsupported_version"),
    (lambda b: b[:32] + b"\x01" + b[33:], "malformed"),  # entry not 'ready'
])
def test_bad_frames_are_structured_errors(mutate, code):
    raw = frames.encode(frames.KIND_STEPS, 1, 0, 0,
                        frames.motion_entries(np.zeros((3, 2), dtype=np.int16)))
    with pytest.raises(ProtocolError) as err:
        frames.decode(mutate(raw))
    assert err.value.code == code


def test_machine_defaults_are_the_thesis_prototype():
    cfg = parse_machine()
    assert cfg.path_limits == (50.0, 1500.0, 5000.0, 60000.0)
    assert cfg.control_period == 125e-6
    assert cfg.axes[0].steps_per_mm == 160.0 and cfg.counts_per_mm("x") == 160.0
    assert cfg.section("machine")["buffer_entries"] == 512
    assert cfg.section("machine")["tolerance"] == 0.1


def test_machine_file_overrides_and_reports_bad_keys(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text("[limits]\nvelocity = 20\n[axes.z]\njerk = 100\n")
    cfg = load_machine(f)
    assert cfg.path_limits[0] == 20 and cfg.axes[2].jerk == 100 and cfg.axes[0].jerk == 5000
    for text, msg in [("[axes.x]\nvelocty = 3\n", "unknown key 'axes.x.velocty'"),
                      ("[limits]\njerk = 'fast'\n", "limits.jerk must be a positive number"),
                      ("[machine]\nframe_entries = 0\n", "frame_entries must be a positive"),
                      ("[encoders]\naxes = ['x', 'w']\n", "encoders.axes"),
                      ("[axes]\nx = 3\n", "'axes.x' must be a table"),
                      ("[limits\n", "not valid TOML")]:
        f.write_text(text)
        with pytest.raises(ConfigError, match=msg.replace("(", r"\(").replace(".", r"\.")) \
                as err:
            load_machine(f)
        assert str(f) in str(err.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_machine(tmp_path / "missing.toml")


def test_job_start_defaults_validate():
    js = messages.decode(messages.encode(JobStart(1, 0, "p", "snap", 0.0, [0, 0, 0])))
    assert js.lines == 0


def test_the_fast_field_checks_accept_only_what_the_full_check_accepts_and_return_the_same():
    """Decoding checks each field first by a fast path (no paths built), falling back to
    the full check, which names the fault; on random values of every field of every
    message the fast path never accepts what the full check refuses, and returns what it
    returns."""
    import random

    rng = random.Random(1)
    atoms = [0, 1, -3, 2.5, 0.0, math.inf, math.nan, -math.inf, True, False, None, "x",
             "feed", "rapid", "", 1e308, 10 ** 400, [], {}]

    def value(depth=0):
        r = rng.random()
        if depth < 3 and r < 0.25:
            return [value(depth + 1) for _ in range(rng.randint(0, 4))]
        if depth < 3 and r < 0.3:
            return {rng.choice(["a", "b"]): value(depth + 1) for _ in range(rng.randint(0, 3))}
        if r < 0.45:
            return [rng.choice([0.5, 1.0, 2.0, math.inf, 1, True])
                    for _ in range(rng.randint(0, 4))]
        if r < 0.5:
            return [[rng.choice([0.5, 1.0, 2, math.nan]) for _ in range(3)] for _ in range(2)]
        return rng.choice(atoms)

    accepted = refused = 0
    for cls in messages.REGISTRY.values():
        hints, fields, _, fast = messages._fields(cls)
        for name in fields:
            for _ in range(100):
                v = value()
                ok, out = fast[name](v)
                try:
                    full = messages._check(hints[name], v, "x")
                except ProtocolError:
                    assert not ok, (cls.TYPE, name, v)
                    refused += 1
                    continue
                if ok:
                    accepted += 1
                    assert repr(out) == repr(full) and type(out) is type(full), (cls.TYPE, name, v)
    assert accepted > 1000 and refused > 1000  # (both sides were exercised)
