"""Recordings: MCAP written by the recorder process, its schemas, recovery after SIGKILL,
replay to a live subscriber, and the report's round trip against the live summary."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import jsonschema
import pytest
from mcap.reader import make_reader

from protocol import frames, keys, messages
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import Event
from protocol.recording import item_dtype, read
from tests.conftest import EXAMPLES, ROOT, processes_using, snapcnc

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
    assert all(f is None or 1 < f < 100 for f in job["spectrum_threshold_hz"].values())
    assert rep["programs"] == {str(live["job"]): str(EXAMPLES / "pocket.ngc")}


def test_every_channel_has_a_schema_and_every_message_matches_it(recorded):
    path, _ = recorded
    seen: dict[str, int] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None, channel.topic
            doc = json.loads(schema.data)
            kind = channel.metadata["type"]
            seen[kind] = seen.get(kind, 0) + 1
            if schema.encoding == "jsonschema":
                assert doc["type"] == "object" and channel.message_encoding == "json"
                jsonschema.validate(json.loads(message.data), doc)
            else:  # the documented binary layout: header and item dtypes
                assert schema.encoding == "snapcnc-numpy"
                assert channel.message_encoding == "snapcnc-frame"
                fr = frames.decode(message.data, doc["channels"])
                assert fr.data.dtype == item_dtype(doc)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    for kind in ("job_start", "block", "move", "piece", "credit", "end", "job_report",
                 "frame.steps", "frame.encoders", "frame.trace", "event"):
        assert seen.get(kind, 0) > 0, kind
    assert json.loads(meta["machine_config"]["data"]) == CFG.data
    assert meta["snapcnc"]["protocol"] == "v1"
    assert any(k.startswith("program/") and "G0" in v["text"] for k, v in meta.items())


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
