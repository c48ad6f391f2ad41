"""Recordings: MCAP written by the recorder process, its schemas, recovery after SIGKILL,
replay to a live subscriber, and the report's round trip against the live summary."""
from __future__ import annotations

import base64
import json
import signal
import subprocess
import sys
import threading
import time

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from protocol import frames, keys, messages
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import Event
from protocol.recording import messages_of, read
from tests.conftest import EXAMPLES, ROOT, processes_using, snapcnc
from tests.foxglove_schemas import decode, published_schemas

pytestmark = pytest.mark.integration
CFG = parse_machine()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded run of the pocket at --speed max: (file, live summary)."""
    path = tmp_path_factory.mktemp("rec") / "pocket.mcap"
    from protocol.bus import free_endpoint
    endpoint = free_endpoint()
    res = snapcnc("run", str(EXAMPLES / "pocket.ngc"), "--speed", "max", "--json",
                  "--record", str(path), env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    assert processes_using(endpoint) == []
    return path, json.loads(res.stdout)


def test_report_of_a_recording_equals_the_live_summary(recorded):
    path, live = recorded
    res = snapcnc("report", str(path), "--json")
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout)
    (job,) = rep["jobs"]
    assert job["job"] == live["job"] and job["completed"]
    assert job["cycle_time"] == pytest.approx(live["cycle_time"], rel=1e-12)
    for k in ("contour", "tracking"):
        for s in ("rms", "max"):
            assert job["contour"][k][s] == pytest.approx(live["contour"][k][s], rel=1e-9)
    assert job["contour"]["corner_area_mean"] == pytest.approx(
        live["contour"]["corner_area_mean"], rel=1e-9)
    assert job["contour"]["samples"] == live["contour"]["samples"]
    for d, axes in live["max_abs"].items():
        for a, v in axes.items():
            assert job["max_abs"][d][a] == pytest.approx(v, rel=1e-12, abs=1e-12)
    assert job["path_length"] == pytest.approx(568.9, rel=1e-3)
    assert all(1 < f < 100 for f in job["spectrum_threshold_hz"].values())  # every axis moved
    assert rep["programs"] == {str(live["job"]): str(EXAMPLES / "pocket.ngc")}


def test_every_topic_has_one_schema_and_every_message_decodes_as_foxglove_reads_it(
        recorded):
    """JSON messages validate against the JSON Schema they were written with; Foxglove's
    own (protobuf) decode with their FileDescriptorSet; frames carry their exact bytes
    beside the decoded items."""
    path, _ = recorded
    seen: dict[str, int] = {}
    topics: dict[str, str] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None, channel.topic
            assert topics.setdefault(channel.topic, schema.name) == schema.name
            kind = channel.metadata.get("type", schema.name)
            seen[kind] = seen.get(kind, 0) + 1
            if schema.encoding == "jsonschema":
                doc = json.loads(schema.data)
                assert doc["type"] == "object" and channel.message_encoding == "json"
                obj = json.loads(message.data)
                jsonschema.validate(obj, doc)
                if kind.startswith("frame."):  # the bytes as sent, and the items shown
                    fr = frames.decode(base64.b64decode(obj["payload"]), 2)
                    assert obj["count"] == len(fr.data) and obj["seq"] == fr.seq
                    if kind == "frame.encoders":
                        assert obj["counts"]["x"] == fr.data["counts"][:, 0].tolist()
                        assert obj["period"] == fr.data["period"].tolist()
            else:  # decoded with nothing but the FileDescriptorSet the channel carries
                assert schema.encoding == "protobuf" == channel.message_encoding
                assert schema.name.startswith("foxglove.")
                decode(schema.name, schema.data, message.data)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    for kind in ("job_start", "block", "move", "piece", "credit", "end", "job_report",
                 "frame.steps", "frame.encoders", "frame.trace", "event",
                 "foxglove.SceneUpdate", "foxglove.FrameTransform", "foxglove.PosesInFrame",
                 "foxglove.Log", "snapcnc.measured"):
        assert seen.get(kind, 0) > 0, kind
    assert json.loads(meta["machine_config"]["data"]) == CFG.data
    assert meta["snapcnc"]["protocol"] == "v1"
    assert any(k.startswith("program/") and "G0" in v["text"] for k, v in meta.items())


def _messages(path, topic):
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[topic]):
            yield message, schema


def test_the_foxglove_messages_match_foxgloves_published_definitions(recorded):
    """Every protobuf message, decoded, against the JSON Schema of its type in the npm
    package ``@foxglove/schemas`` (needs node and npm: skipped without them)."""
    path, _ = recorded
    published = published_schemas()
    checked: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if schema.encoding == "protobuf":
                jsonschema.validate(decode(schema.name, schema.data, message.data),
                                    published[schema.name])
                checked[schema.name] = checked.get(schema.name, 0) + 1
    assert set(checked) == {"foxglove.SceneUpdate", "foxglove.FrameTransform",
                            "foxglove.PosesInFrame", "foxglove.Log"}


def _foxglove(path, topic):
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[topic]):
            yield message, decode(schema.name, schema.data, message.data)


def _to_polyline(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest of the segments a[i]→b[i]."""
    ab = b - a
    u = np.clip(np.einsum("pij,ij->pi", points[:, None, :] - a[None], ab)
                / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
    near = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - near, axis=2).min(axis=1)


def test_the_3d_scene_shows_the_program_the_machine_and_the_tool(recorded):
    """Foxglove's 3D panel: the programmed path (every block's end on it), the executed
    path (on the programmed one within the tolerance and the contour error), the travel
    and the tool, the work and tool frames; the log has the job's events."""
    path, live = recorded
    meta, records = read(path)
    blocks = [m for _, m in messages_of(records, "block") if m.kind in ("feed", "rapid", "arc")]
    program, executed, ids = [], [], set()
    for _, scene in _foxglove(path, "/scene"):
        for e in scene["entities"]:
            ids.add(e["id"].split("/")[0])
            pts = [np.array([[p["x"], p["y"], p["z"]] for p in ln["points"]])
                   for ln in e["lines"]]
            if e["id"].startswith("program/"):
                assert e["frame_id"] == "machine"
                program += pts
            elif e["id"].startswith("executed/"):
                executed += pts
    assert {"travel", "tool", "program", "executed"} <= ids
    drawn = np.vstack(program)
    for b in blocks:
        assert np.linalg.norm(drawn - np.array(b.end), axis=1).min() < 1e-9, b.line
    segs = [(p[:-1], p[1:]) for p in program if len(p) > 1]
    a, b = np.vstack([s[0] for s in segs]), np.vstack([s[1] for s in segs])
    ran = np.vstack(executed)
    assert len(ran) > 1000
    far = _to_polyline(ran, a, b).max()  # the blend's tolerance, the lag of the encoders
    assert far < 0.1 + live["contour"]["tracking"]["max"]
    # each batch's piece of path and its measured point at the batch's own log time
    batches = {json.loads(m.data)["seq"]: m.log_time for m, _ in
               _messages(path, "/sim/hardware_sim/encoders/frame_encoders")}
    shown = {int(e["id"].rsplit("/", 1)[1]): e["timestamp"] for _, s in
             _foxglove(path, "/scene") for e in s["entities"] if e["id"].startswith("executed/")}
    assert set(shown) == set(batches)
    assert all(t["sec"] * 10**9 + t["nsec"] == batches[seq] for seq, t in shown.items())
    measured = [m.log_time for m, _ in _messages(path, "/measured")]
    assert sorted(measured) == sorted(batches.values())
    children = {}
    for _, tf in _foxglove(path, "/tf"):
        assert tf["parent_frame_id"] == "machine"
        children[tf["child_frame_id"]] = tf["translation"]
    assert set(children) == {"work", "tool"}
    end = live["final_position"]["from_steps_mm"]
    assert [children["tool"][k] for k in "xyz"] == pytest.approx([end[k] for k in "xyz"],
                                                                  abs=1e-3)
    logs = [m["message"] for _, m in _foxglove(path, "/log")]
    assert any("accepted as job" in m for m in logs)
    assert any(m.startswith("work_offset: G54") for m in logs)


def test_log_time_is_machine_time_and_publish_time_the_wall(recorded):
    """At --speed max the machine ran faster than the wall: the encoder batches' log
    times follow their periods exactly (T_s each), the publish times are compressed."""
    path, live = recorded
    period_ns = round(CFG.control_period * 1e9)
    rows = []
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.metadata.get("type") == "frame.encoders":
                rows.append((m.log_time, m.publish_time, json.loads(m.data)["period"][-1]))
    log, wall, period = (np.array(c, dtype=np.int64) for c in zip(*rows))
    assert np.all(np.diff(log) == np.diff(period) * period_ns)
    machine_s = (log[-1] - log[0]) / 1e9
    assert machine_s == pytest.approx((period[-1] - period[0]) * CFG.control_period)
    assert (wall[-1] - wall[0]) / 1e9 < 0.6 * machine_s  # (the run was --speed max)


def test_the_picture_has_the_parts_a_machinist_reads(recorded, tmp_path):
    """The sheet: the toolpath coloured by contour error with its histogram, the
    programmed feed against the actual speed along the path, and each derivative of
    each axis as a share of its limit; `report --plot` writes it."""
    from matplotlib.collections import LineCollection
    from snapcnc.plot import figure
    from snapcnc.report import analyse
    path, live = recorded
    cfg, _, (a,) = analyse(path)
    fig = figure(cfg, a)
    by_title = {ax.get_title(): ax for ax in fig.axes}
    tp = by_title["toolpath (mm), coloured by contour error"]
    (colored,) = [c for c in tp.collections if isinstance(c, LineCollection)]
    samples = live["contour"]["samples"]
    assert len(colored.get_array()) == samples - 1
    assert colored.get_array().max() == pytest.approx(live["contour"]["contour"]["max"] * 1e3)
    assert any(ax.get_ylabel() == "contour error, µm" for ax in fig.axes)  # the colour bar
    hist = by_title[f"contour error: {samples} samples"]
    assert sum(p.get_height() for p in hist.patches) == samples
    feed = by_title["programmed feed against actual speed along the path"]
    programmed, actual = feed.get_lines()
    assert set(np.round(programmed.get_ydata(), 6)) == {50.0, 10.0, 40.0}  # G0, F600, F2400
    assert programmed.get_xdata()[-1] == pytest.approx(568.9, rel=1e-3)
    assert 39.9 < actual.get_ydata().max() <= 50 + 1e-9
    for d, name in (("v", "|v|"), ("a", "|a|"), ("j", "|jerk|"), ("d", "|snap|")):
        p = by_title[f"{name} per axis / its limit"]
        *axes, limit = p.get_lines()
        assert len(axes) == 3 and list(limit.get_ydata()) == [1.0, 1.0]
        for i, line in enumerate(axes):
            top = live["max_abs"][d]["xyz"[i]] / live["limits"][d]["xyz"[i]]
            assert line.get_ydata().max() <= top * (1 + 1e-9)
            assert line.get_ydata().max() >= 0.5 * top  # (sampled at 1 kHz)
    out = tmp_path / "sheet.png"
    res = snapcnc("report", str(path), "--plot", str(out))
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _recorder(endpoint, out):
    return subprocess.Popen([sys.executable, "-m", "services.recorder", "--endpoint",
                             endpoint, "--listen", "--out", str(out)], cwd=ROOT,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def test_recover_keeps_every_complete_message_after_sigkill(endpoint, tmp_path):
    out = tmp_path / "killed.mcap"
    rec = _recorder(endpoint, out)
    sent = 0
    try:
        with Node("probe", CFG, endpoint) as node:
            node.wait_alive([keys.RECORDER], 20)
            time.sleep(0.5)
            pub = node.declare_publisher(keys.events(CFG.name, "probe"))
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.5:
                pub.put(messages.encode(Event("probe", "tick", f"tick {sent}",
                                              data={"i": sent})))
                sent += 1
                time.sleep(0.0005)
            at_kill = sent
            deadline = time.monotonic() + 20
            while node.request(keys.RECORDER, "info").stats.get("messages", 0) < at_kill:
                assert time.monotonic() < deadline, "the recorder did not get every tick"
                time.sleep(0.05)
            time.sleep(0.6)  # every tick written, and a flush (each 0.25 s) since
            rec.send_signal(signal.SIGKILL)
            rec.wait(10)
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
    res = snapcnc("recover", str(out))
    assert res.returncode == 0, res.stderr
    _, records = read(out)  # a valid file now, with its summary
    ticks = [messages.decode(r.payload).data["i"] for r in records if r.type == "event"]
    assert ticks == list(range(len(ticks)))  # a prefix, in order, nothing garbled
    assert len(ticks) == at_kill  # all of them: the last flush came after the last tick
    assert processes_using(endpoint) == []


def test_replay_sends_the_recorded_messages_in_order(recorded, endpoint):
    path, _ = recorded
    _, records = read(path)
    got: list[tuple[str, bytes]] = []
    done = threading.Event()
    rp = subprocess.Popen([sys.executable, "-m", "snapcnc", "replay", str(path),
                           "--speed", "max", "--endpoint", endpoint], cwd=ROOT,
                          stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while True:  # the replay listens: connect once it is up
            try:
                node = Node("script", CFG, endpoint).__enter__()
                break
            except Exception:
                assert time.monotonic() < deadline and rp.poll() is None
                time.sleep(0.2)
        try:
            def on(sample):
                key = str(sample.key_expr)
                if key == keys.events(CFG.name, keys.REPLAY):
                    done.set()
                else:
                    got.append((key, sample.payload.to_bytes()))
            node.subscribe(keys.everything(CFG.name), on)
            assert done.wait(60), "no replay_end"
        finally:
            node.__exit__(None, None, None)
        out, err = rp.communicate(timeout=30)
    finally:
        if rp.poll() is None:
            rp.kill()
            rp.wait()
    assert rp.returncode == 0, err
    assert got == [(r.key, r.payload) for r in records]
    assert f"replayed {len(records)} messages" in out
    assert processes_using(endpoint) == []


def test_bad_recording_files_are_named(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    res = snapcnc("report", str(junk))
    assert res.returncode == 2 and "junk.mcap: not a readable MCAP recording" in res.stderr
    res = snapcnc("recover", str(junk))
    assert res.returncode == 2 and "junk.mcap: not an MCAP file" in res.stderr
    res = snapcnc("recover", str(tmp_path / "missing.mcap"))
    assert res.returncode == 2 and "missing.mcap: no such recording" in res.stderr


def test_up_records_the_jobs_scripts_run(endpoint, tmp_path):
    out = tmp_path / "up.mcap"
    up = subprocess.Popen([sys.executable, "-m", "snapcnc", "up", "--record",
                           str(out), "--endpoint", endpoint], cwd=ROOT,
                          stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
    try:
        with Node("script", CFG, endpoint) as node:
            reports = []
            node.subscribe(keys.events(CFG.name, "executor"),
                           lambda s: reports.append(messages.decode(s.payload.to_bytes())))
            node.wait_alive(keys.PROCESSES + (keys.RECORDER,), 30)
            time.sleep(0.5)
            for job in (5, 6):
                node.request("interpreter", "load", messages.LoadProgram(
                    job, f"j{job}.ngc", f"G1 X{job} F3000\nG0 X0\n", speed=0.0))
            deadline = time.monotonic() + 30
            while sum(isinstance(r, messages.JobReport) for r in reports) < 2:
                assert time.monotonic() < deadline and up.poll() is None
                time.sleep(0.05)
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=30)
    res = snapcnc("report", str(out), "--json")
    assert res.returncode == 0, res.stderr
    jobs = json.loads(res.stdout)["jobs"]
    assert [j["job"] for j in jobs] == [5, 6] and all(j["completed"] for j in jobs)
    assert [j["path_length"] for j in jobs] == pytest.approx([10.0, 12.0])
    assert processes_using(endpoint) == []


@pytest.mark.parametrize("name", ["butterfly", "pocket"])
def test_the_sample_recordings_report_what_their_runs_said(name):
    """The committed samples stay readable, and their reports match the live summaries
    printed beside them."""
    path = ROOT / "recordings" / f"{name}.mcap"
    rep = json.loads(snapcnc("report", str(path), "--json").stdout)
    (job,) = rep["jobs"]
    run = (ROOT / "recordings" / f"{name}.run.txt").read_text()
    assert f"cycle time {job['cycle_time']:.4f} s planned" in run
    c = job["contour"]
    assert f"contour error RMS {c['contour']['rms'] * 1e3:.2f} µm" in run
    assert f"corner error area {c['corner_area_mean']:.5f} mm²" in run


def test_recover_skips_a_damaged_chunk_and_keeps_the_rest(tmp_path):
    """One flipped byte in the middle of a recording: that chunk is lost, not everything
    after it (before: every later chunk was dropped)."""
    from protocol.recording import recover
    whole = recover(ROOT / "recordings" / "pocket.mcap", tmp_path / "whole.mcap")
    data = bytearray((ROOT / "recordings" / "pocket.mcap").read_bytes())
    data[len(data) // 3] ^= 0xFF
    (tmp_path / "hurt.mcap").write_bytes(bytes(data))
    hurt = recover(tmp_path / "hurt.mcap", tmp_path / "fixed.mcap")
    assert hurt["reason"] == "1 damaged record(s) skipped"
    assert 0.9 * whole["messages"] < hurt["messages"] < whole["messages"]
    assert hurt["channels"] == whole["channels"]
    (tmp_path / "cut.mcap").write_bytes(bytes(data[:len(data) // 2]))
    assert "cut short" in recover(tmp_path / "cut.mcap", tmp_path / "c2.mcap")["reason"]


def test_run_record_exits_non_zero_when_the_recording_cannot_be_written(endpoint):
    """A full disk (/dev/full) is not silent: `run --record` names the recorder and the
    reason and exits 1."""
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--speed", "max", "--record",
                  "/dev/full", env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 1
    assert "recorder" in res.stderr and "No space left on device" in res.stderr
    assert processes_using(endpoint) == []


def test_the_foxglove_picture_is_drawn_from_a_recording(tmp_path):
    """examples/scripts/foxglove_scene.py: the docs' picture, from the Foxglove channels."""
    out = tmp_path / "scene.png"
    res = subprocess.run([sys.executable, "examples/scripts/foxglove_scene.py",
                          str(ROOT / "recordings" / "pocket.mcap"), str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG" and "path pieces" in res.stdout
