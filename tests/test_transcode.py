"""The recording format without processes: topics, frames and foreign payloads as JSON
that keep their bytes, and the machine clock of the log times."""
from __future__ import annotations

import json

import numpy as np
import pytest

from protocol import frames, keys, messages
from protocol.config import parse_machine
from protocol.messages import Event, JobReport, JobStart
from protocol.recording import MachineClock, RecordingWriter, Transcoder, bus_topic, read

CFG = parse_machine()
S = 1_000_000_000


def test_one_topic_per_key_and_type():
    status = keys.status("sim", "executor")
    assert bus_topic(status, "status") == "/sim/executor/status"
    events = keys.events("sim", "executor")
    assert bus_topic(events, "job_report") == "/sim/executor/events/job_report"
    assert bus_topic(events, "event") == "/sim/executor/events/event"
    assert bus_topic(keys.key("sim", "hardware_sim", "encoders"), "frame.encoders") == \
        "/sim/hardware_sim/encoders/frame_encoders"


def _job_report(job: int, machine_time: float) -> bytes:
    zero = [0.0, 0.0, 0.0]
    return messages.encode(JobReport(job, True, "p", "snap", 1.0, 1, 1, [0, 0, 0], zero, {},
                                     {}, {}, {}, [], machine_time=machine_time))


def test_frames_and_foreign_bytes_are_json_and_read_back_as_sent(tmp_path):
    """A garbled payload and binary frames on snapcnc keys: decodable JSON in the file,
    the exact bytes back from read() (what replay sends)."""
    enc = np.zeros(3, dtype=frames.encoder_sample(2))
    enc["period"], enc["counts"] = [8, 16, 24], [[1, -1], [2, -2], [3, -3]]
    steps = frames.motion_entries(np.array([[1, 0, -1], [0, 2, 0], [0, 0, 0]]))
    sent = [(keys.key("sim", "hardware_sim", "encoders"), frames.encode(
                frames.KIND_ENCODERS, 7, 0, 0, enc)),
            (keys.stream("sim", "frames"), frames.encode(frames.KIND_STEPS, 7, 1, 0, steps)),
            (keys.events("sim", "planner"), b"\xff\x00 not a message"),
            (keys.events("sim", "planner"), b'{"type":"nope"}'),
            (keys.events("sim", "planner"), messages.encode(Event("planner", "x", "hi")))]
    path = tmp_path / "r.mcap"
    w = RecordingWriter(path, {}, CFG, view=False)
    for i, (key, payload) in enumerate(sent):
        w.add(key, payload, (i + 1) * S)
    w.finish()
    _, got = read(path)
    assert [(r.key, r.payload) for r in got] == sent
    assert [r.type for r in got] == ["frame.encoders", "frame.steps", "raw", "raw", "event"]
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        objs = {ch.topic: json.loads(m.data) for _, ch, m in make_reader(f).iter_messages()}
    assert objs["/sim/hardware_sim/encoders/frame_encoders"]["counts"] == {
        "x": [1, 2, 3], "y": [-1, -2, -3]}
    assert objs["/sim/executor/frames/frame_steps"]["steps"]["y"] == 2
    assert objs["/sim/executor/frames/frame_steps"]["periods"] == 3
    assert objs["/sim/planner/events/raw"]["bytes"] == len(b'{"type":"nope"}')


def test_the_clock_runs_with_the_wall_between_jobs_and_with_the_machine_in_one():
    c = MachineClock(CFG.control_period)
    assert c.reading(None, None, 10 * S) == 10 * S
    assert c.reading(None, None, 11 * S) == 11 * S  # idle: the wall
    # a job: its first reading starts its machine time where the clock is
    assert c.reading(1, 0.5, 12 * S) == 12 * S
    assert c.reading(1, 2.5, 12 * S + S // 10) == 14 * S  # 2 s of machine time in 0.1 s
    assert c.reading(None, None, 12 * S + S // 5) == 14 * S  # a message of no time: now
    assert c.reading(1, 1.0, 12 * S + S // 4) == 14 * S  # never back in time
    assert c.reading(1, 4.5, 13 * S) == 16 * S
    # the job over: after STALL_S without machine time the wall runs the clock again
    assert c.reading(None, None, 13 * S + S // 10) == 16 * S
    assert c.reading(None, None, 14 * S) == 17 * S
    assert c.reading(None, None, 15 * S) == 18 * S
    assert c.reading(2, 0.25, 16 * S) == 19 * S  # the next job's time starts here
    assert c.reading(2, 1.25, 16 * S + 1) == 20 * S


def test_a_transcoded_job_is_stamped_with_its_encoder_periods():
    t = Transcoder(CFG, view=False)
    start = messages.encode(JobStart(3, 0, "p", "snap", 0.0, [0.0, 0.0, 0.0]))
    stamps = [t.convert(keys.stream("sim", "blocks"), start, 100 * S)[0].log_ns]
    for i, period in enumerate((800, 1600, 8000)):
        enc = np.zeros(1, dtype=frames.encoder_sample(2))
        enc["period"] = period
        w = t.convert(keys.key("sim", "hardware_sim", "encoders"),
                      frames.encode(frames.KIND_ENCODERS, 3, i, period, enc),
                      100 * S + (i + 1) * 1000)
        stamps.append(w[0].log_ns)
    stamps.append(t.convert(keys.events("sim", "executor"), _job_report(3, 1.0),
                            100 * S + 5000)[0].log_ns)
    period_ns = CFG.control_period * S
    assert np.diff(stamps[1:4]).tolist() == pytest.approx([800 * period_ns, 6400 * period_ns])
    assert stamps[4] == stamps[3]  # the report's machine time: where the batches were


def test_the_work_frame_follows_the_program_zero():
    """G54 offsets and G92 make the program's zero; the view's work frame is there."""
    from gcode.interpreter import Interpreter
    from protocol.foxglove import FoxgloveView, TF
    from tests.foxglove_schemas import decode
    import foxglove.messages as fg
    interp = Interpreter("G10 L2 P1 X5 Y-2\nG54\nG0 X0\nG92 X1\nG0 X3\nM2\n")
    zeros = []
    for _ in interp.blocks():
        zeros.append(interp.work_offset())
    assert zeros[0] == ("G54", [5.0, -2.0, 0.0])
    assert zeros[-1] == ("G54", [4.0, -2.0, 0.0])  # G92 X1 at X5: zero 1 left of here
    view = FoxgloveView(CFG)
    out = view.feed("event", Event("interpreter", "work_offset", "G54 zero", job=1, line=4,
                                   data={"system": "G54", "offset": [4.0, -2.0, 0.0]}), S)
    schema = fg.FrameTransform.get_schema()
    tfs = [decode(schema.name, schema.data, d) for t, d, _ in out if t == TF]
    tf = [x for x in tfs if x["child_frame_id"] == "work"][-1]  # (after the fixtures')
    assert tf["parent_frame_id"] == "machine"
    assert (tf["translation"]["x"], tf["translation"]["y"]) == (4.0, -2.0)


def test_the_committed_layout_is_what_its_script_writes_and_names_recorded_topics():
    import subprocess
    import sys
    from tests.conftest import ROOT
    res = subprocess.run([sys.executable, "examples/scripts/foxglove_layout.py"], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    committed = (ROOT / "docs" / "foxglove-layout.json").read_text()
    assert res.stdout == committed
    topics = set()

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("value", "topicPath", "topicToRender") and isinstance(v, str):
                    topics.add(v.split(".")[0])
                walk(v)
                if k == "topics":
                    topics.update(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    walk(json.loads(committed))
    from mcap.reader import make_reader
    with open(ROOT / "recordings" / "pocket.mcap", "rb") as f:
        recorded = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics and topics <= recorded, topics - recorded


def test_log_levels_follow_what_the_event_says():
    from protocol.foxglove import FoxgloveView, LOG
    from tests.foxglove_schemas import decode
    import foxglove.messages as fg
    schema = fg.Log.get_schema()
    view = FoxgloveView(CFG)
    cases = [(Event("executor", "state", "AUTO -> FAULT", data={"to": "fault"}), 4),
             (Event("hardware_sim", "underrun", "machine FAULT", data={"state": "fault"}), 4),
             (Event("planner", "error", "bad"), 4), (Event("executor", "starved", "late"), 3),
             (Event("interpreter", "program", "accepted"), 2)]
    for ev, level in cases:
        (log,) = [decode(schema.name, schema.data, d) for t, d, _ in view.feed("event", ev, S)
                  if t == LOG]
        assert log["level"] == level, ev
