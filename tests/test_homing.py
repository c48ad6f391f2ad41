"""Homing and work offsets: the simulated home switches (hysteresis, the latch), the
machine's own frame against the controller's counter, the homing keys, the parameter
file, and on the real process chain a machine that must home — refused before, homed by
``home`` as its keys say, soft limits only once homed, a stop mid-way, touch-off kept
across a restart."""
from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from gcode.interpreter import Interpreter, Options
from gcode.parameters import PERSISTENT, ParameterFileError, format_file, kept, parse
from hardware_sim.machine import Machine
from protocol import frames, keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import ConfigError, parse_machine
from protocol.messages import Event, Home, JobReport, Jog, LoadProgram, Status, TouchOff
from services.hardware_sim.service import machine_spec
from services.interpreter.parameters import parameter_store
from tests.conftest import processes_using
from tests.test_processes import _start
from tui.dialogs import touch_off_words

# a machine that must home, switched on a few mm from its switches (quick to home)
FAST = """
[machine]
name = "homer"
parameter_file = "{var}"
[homing]
required = true
[axes.x]
travel_min = 100.0
[homing.x]
latch_velocity = 2.0
home = 140.0
[homing.y]
latch_velocity = -2.0
home = 141.0
[homing.z]
search_velocity = 0.0
[plant.x]
power_on = 141.5
[plant.y]
power_on = 143.0
[plant.z]
power_on = 7.25
"""


def _machine(text: str) -> Machine:
    return Machine(machine_spec(parse_machine(text)))


def _run_z(m: Machine, steps_per_period: int, periods: int):
    """Z at a constant step rate for ``periods``, through the ring 256 at a time; every
    home switch change on the way."""
    edges = []
    for n in [256] * (periods // 256) + [periods % 256]:
        steps = np.zeros((3, n), dtype=np.int64)
        steps[2] = steps_per_period
        m.write(frames.motion_entries(steps))
        edges += m.run(n).edges
    return edges


# ---- the simulated switch ------------------------------------------------------------------
def test_a_home_switch_latches_the_step_counter_and_opens_only_past_its_hysteresis():
    m = _machine("[homing]\nrequired = true\n[plant.z]\npower_on = 40.0\n"
                 "home_hysteresis = 0.5\n")
    assert not m.switches[2].closed  # 40 mm: below the switch at 45
    edges = _run_z(m, 1, 1200)  # 1 step (6.25 µm) a period: 50 mm/s for 7.5 mm
    assert [e["closed"] for e in edges] == [True]
    at = edges[0]["at"]  # the counter when the carriage (lagging it) reached 45
    assert 5.0 < at < 5.0 + 50 * 0.0015  # (counter 0 at 40 mm; lag < 1.5 ms at 50 mm/s)
    assert m.switches[2].closed and m.switches[2].closed_at == at
    back = _run_z(m, -1, 1200)  # back 7.5 mm: through 45 and 0.5 mm below it
    assert [e["closed"] for e in back] == [False]
    assert 5.0 - 0.5 - 50 * 0.0015 < back[0]["at"] < 5.0 - 0.5  # opened only 0.5 mm back
    assert m.switches[2].openings == 1 and m.switches[2].opened_at == back[0]["at"]


def test_a_machine_that_homes_keeps_its_carriage_where_a_job_origin_sets_the_counter():
    m = _machine("[homing]\nrequired = true\n[plant.x]\npower_on = 12.5\n")
    assert m.machine_position()[0] == 12.5
    m.reset_job(np.array([160 * 100, 0, 0]))  # the counter set to 100 mm: nothing moves
    assert m.machine_position()[0] == pytest.approx(12.5)
    assert m.bounds[0].tolist() == pytest.approx([-151 - 12.5 + 100, 151 - 12.5 + 100])
    placing = _machine("[plant.x]\npower_on = 12.5\n")  # the thesis machine: it is placed
    placing.reset_job(np.array([160 * 100, 0, 0]))
    assert placing.machine_position()[0] == pytest.approx(112.5)


def test_the_homing_keys_default_to_the_switch_and_bad_ones_are_named():
    h = parse_machine("").data["homing"]
    assert (h["x"]["offset"], h["z"]["offset"], h["z"]["home"]) == (145.0, 45.0, 45.0)
    assert h["required"] is False
    assert parse_machine("[plant.x]\nhome_switch_side = 'min'\n").data["homing"]["x"][
        "offset"] == -145.0
    for text, word in [("[homing.x]\nsequence = -1", "homing.x.sequence"),
                       ("[homing.x]\nsearch_velocity = 90.0", "homing.x.search_velocity"),
                       ("[homing.x]\nlatch_velocity = 0.0", "homing.x.latch_velocity"),
                       ("[homing.y]\nhome = 200.0", "homing.y.home"),
                       ("[plant.z]\npower_on = 60.0", "plant.z.power_on"),
                       ("[plant.x]\nhome_switch_side = 'up'", "plant.x.home_switch_side"),
                       ("[homing]\nrequired = 'yes'", "homing.required")]:
        with pytest.raises(ConfigError, match=word.replace(".", r"\.")):
            parse_machine(text, "m.toml")


# ---- the parameter file ---------------------------------------------------------------------
def test_the_parameter_file_round_trips_and_a_corrupt_one_is_named(tmp_path):
    interp = Interpreter("G10 L2 P2 X5 Y-2\nG92 X1\nG28.1\nM2\n")
    list(interp.blocks())
    values = kept(interp.params)
    assert values[5241] == 5.0 and values[5242] == -2.0 and values[5210] == 1.0
    assert parse(format_file(values), "f") == values
    assert len(format_file(values).splitlines()) == len(PERSISTENT)
    for text, where in [("5221 1.0\nfoo\n", "f.var:2"), ("5221 x\n", "f.var:1"),
                        ("5420 1.0\n", "f.var:1"), ("5221 1\n5221 2\n", "f.var:2"),
                        ("5221 nan\n", "f.var:1")]:
        with pytest.raises(ParameterFileError, match=where):
            parse(text, "f.var")
    path = tmp_path / "p.var"
    store = parameter_store(path)
    assert store.snapshot() == {} and not path.exists()
    assert store.save(values) and parameter_store(path).snapshot() == values
    assert not store.save(values)  # unchanged: not written again
    assert [p.name for p in tmp_path.iterdir()] == ["p.var"]  # (no temporary left)
    # a program starts from them: G55's zero where the file says, and the G92 offset
    # kept (G92 X1 at X0 made it -1)
    again = Interpreter("G55 G0 X0\nM2\n", Options(parameters=values))
    assert values[5211] == -1.0
    assert [b.end for b in again.blocks() if hasattr(b, "end")][0][0] == 5.0 - 1.0


def test_touch_off_words_take_an_axis_a_value_and_a_system():
    assert touch_off_words("x 0") == ("x", 0.0, None)
    assert touch_off_words("Z12.5 g55") == ("z", 12.5, "G55")
    assert touch_off_words("y=-3") == ("y", -3.0, None)
    for bad in ("", "a 1", "x", "x one", "x 1 G55 more"):
        with pytest.raises(ValueError):
            touch_off_words(bad)


# ---- on the process chain ---------------------------------------------------------------------
class Homer:
    """`snapcnc up` on the FAST machine (its parameter file in a folder of the test's)
    and an observer: the events, job reports and status it saw."""

    def __init__(self, endpoint: str, folder) -> None:
        self.endpoint, self.var = endpoint, folder / "homer.var"
        self.machine_file = folder / "homer.toml"
        self.machine_file.write_text(FAST.format(var=self.var))
        self.cfg = parse_machine(self.machine_file.read_text())
        self.up = self.node = None

    def start(self) -> None:
        self.up = _start(["snapcnc", "up", "--machine", str(self.machine_file)], self.endpoint)
        self.node = Node("observer", self.cfg, self.endpoint).__enter__()
        self.got = got = {"events": [], "reports": [], "status": []}

        def on_event(sample):
            msg = messages.decode(sample.payload.to_bytes(), (JobReport, Event))
            got["reports" if isinstance(msg, JobReport) else "events"].append(msg)
        self.node.subscribe(keys.events_any(self.cfg.name), on_event)
        self.node.subscribe(keys.status(self.cfg.name, "executor"), lambda s: got[
            "status"].append(messages.decode(s.payload.to_bytes(), Status)))
        self.node.wait_alive(keys.PROCESSES, 30)
        time.sleep(0.3)

    def stop(self) -> None:
        if self.node is not None:
            self.node.__exit__(None, None, None)
            self.node = None
        if self.up is not None and self.up.poll() is None:
            self.up.send_signal(signal.SIGINT)
            self.up.communicate(timeout=20)
            assert self.up.returncode == 0


@pytest.fixture
def homer(endpoint, tmp_path):
    h = Homer(endpoint, tmp_path)
    h.start()
    try:
        yield h
    finally:
        try:
            h.stop()
        finally:
            if h.up.poll() is None:
                h.up.kill()
                h.up.wait(10)
            assert processes_using(endpoint) == []


def _ask(node, process, name, msg=None):
    return node.request(process, name, msg, timeout=10.0).data


def _home(node, got, axes=None, timeout=90.0) -> dict:
    """Home, wait for the sequence to end; the executor's position reply then."""
    _ask(node, "executor", "home", Home(axes))
    deadline = time.monotonic() + timeout
    while (state := _ask(node, "executor", "motion")["state"]) == "homing":
        assert time.monotonic() < deadline, [e.message for e in got["events"][-5:]]
        time.sleep(0.05)
    # (a sequence that ends in a fault says why: seen once under a loaded suite)
    assert state != "fault", [e.message for e in got["events"][-8:]]
    return _ask(node, "executor", "position")


def _machine_frame(node) -> list[float]:
    return _ask(node, "hardware_sim", "state")["carriage_machine"]


@pytest.mark.integration
def test_a_machine_that_homes_refuses_programs_until_homed_then_homes_as_its_keys_say(homer):
    node, got = homer.node, homer.got
    assert _ask(node, "executor", "position")["homed"] == [False, False, False]
    with pytest.raises(RequestFailed, match=r"not homed \(x, y, z not homed\)"):
        node.request("interpreter", "load", LoadProgram(1, "p.ngc", "G0 X1\nM2\n",
                                                        origin=None))
    with pytest.raises(RequestFailed, match="x is not homed"):
        node.request("interpreter", "touch_off", TouchOff("x", 0.0))
    # no soft limit before homing: x = -5 is outside x's travel [100, 150] as a number,
    # but until homed the numbers are the counter's since switch-on (5 mm below where x
    # was switched on, well inside the machine); once homed it is refused
    _ask(node, "executor", "jog", Jog("to", target=[-5.0, 0.0, 0.0]))
    _wait_idle(node)
    here = _home(node, got)
    assert here["homed"] == [True, True, True]
    # x and y at their home; z (no switch: search_velocity 0) homed where it stood, as
    # its offset, 45 (physically still at its switch-on 7.25 mm: no move)
    assert here["here"] == [140.0, 141.0, 45.0]
    # x's and y's coordinates are the machine's own now (the latch at 2 mm/s: the
    # carriage's lag there, well under a step)
    np.testing.assert_allclose(_machine_frame(node), [140.0, 141.0, 7.25], atol=0.01)
    said = [e.message for e in got["events"] if e.kind == "homing"]
    assert any(m.startswith("x latched at") for m in said), said
    assert [e.data["axes"] for e in got["events"] if e.kind == "homed"] == [["z", "x", "y"]]
    states = [s.state for s in got["status"]]
    assert "homing" in states and "manual" not in states[states.index("homing"):]
    with pytest.raises(RequestFailed, match="outside the travel"):
        node.request("executor", "jog", Jog("to", target=[-5.0, 141.0, 45.0]), timeout=10.0)
    node.request("interpreter", "load", LoadProgram(2, "p.ngc", "G0 X110 Y120 Z44\nM2\n",
                                                    origin=None, speed=0.0))
    rep = _report(got, 2)
    assert rep.completed and rep.final_position == [110.0, 120.0, 44.0]
    np.testing.assert_allclose(_machine_frame(node), [110.0, 120.0, 6.25], atol=0.01)


def _wait_idle(node, timeout=30.0):
    deadline = time.monotonic() + timeout
    while _ask(node, "executor", "motion")["state"] != "idle":
        assert time.monotonic() < deadline
        time.sleep(0.05)


def _report(got, job, timeout=60.0) -> JobReport:
    deadline = time.monotonic() + timeout
    while True:
        for r in got["reports"]:
            if r.job == job:
                return r
        assert time.monotonic() < deadline, f"no report of job {job}"
        time.sleep(0.05)


@pytest.mark.integration
def test_a_stop_while_homing_comes_to_rest_and_leaves_the_axis_unhomed(homer):
    node, got = homer.node, homer.got
    _ask(node, "executor", "jog", Jog("increment", "x", distance=-20.0))  # 23.5 mm from it
    _wait_idle(node)
    _ask(node, "executor", "home", Home(["x"]))
    time.sleep(0.8)  # searching at 10 mm/s
    assert _ask(node, "executor", "motion")["state"] == "homing"
    _ask(node, "executor", "stop")
    _wait_idle(node)
    data = _ask(node, "executor", "position")
    assert data["homed"][0] is False
    assert any("stopped by the operator" in e.message for e in got["events"]
               if e.kind == "warning")
    jogs = [r for r in got["reports"] if r.job >= messages.JOG_JOBS]
    assert jogs and all(r.violations == [] for r in jogs)  # every homing move in limits


@pytest.mark.integration
def test_touch_off_sets_the_work_zero_a_program_uses_and_it_outlives_a_restart(homer):
    node, got = homer.node, homer.got
    _home(node, got)
    reply = _ask(node, "interpreter", "touch_off", TouchOff("x", 10.0))
    assert reply["systems"]["G54"][0] == pytest.approx(130.0)  # x 140 reads 10
    _ask(node, "interpreter", "touch_off", TouchOff("y", -1.0, "G55"))
    node.request("interpreter", "load", LoadProgram(3, "p.ngc", "G0 X0\nG55 G0 Y0\nM2\n",
                                                    origin=None, speed=0.0))
    rep = _report(got, 3)
    assert rep.completed and rep.final_position[:2] == pytest.approx([130.0, 142.0])
    with pytest.raises(RequestFailed, match="leaves the travel"):  # work X-40: machine 90
        node.request("interpreter", "load", LoadProgram(4, "p.ngc", "G0 X-40\nM2\n",
                                                        origin=None, validate=True),
                     timeout=10.0)
    assert "5221\t130.000000" in homer.var.read_text()
    homer.stop()
    homer.start()
    kept_now = _ask(homer.node, "interpreter", "offsets")
    assert kept_now["systems"]["G54"][0] == pytest.approx(130.0)
    assert kept_now["systems"]["G55"][1] == pytest.approx(142.0)
    homer.stop()
    homer.var.write_text("5221 12\nnot a line\n")
    homer.up = _start(["snapcnc", "up", "--machine", str(homer.machine_file)], homer.endpoint)
    _, err = homer.up.communicate(timeout=60)
    assert homer.up.returncode != 0 and "homer.var:2" in err and "not reset silently" in err
