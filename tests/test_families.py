"""Point-to-point laws as planner options (motion.families): per machine, per run, per
program, rapids separately; lines and arcs; exact stops; the limits on the real motion."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.fir import FilteredMove
from motion.families import NAMES, order_of, parse, plan_1d, point_to_point
from motion.hermite import HermiteProfile
from motion.laws import LawProfile
from motion.moves import plan_line
from motion.profiles import Limits, Profile
from protocol import messages
from protocol.config import PROFILES, ConfigError, load_machine as load_config
from protocol.errors import ProtocolError
from services.codec import move_from_message, move_to_message
from gcode.errors import GCodeError
from planning.stream import plan_program
from tests.conftest import EXAMPLES, processes_using, snapcnc

LAW_NAMES = ["poly5", "poly7", "poly9", "hermite3", "hermite3:6.5"]
PATH = Limits(50.0, 1500.0, 5000.0, 60000.0)
AXES = [Limits(50.0, 1500.0, 5000.0, 60000.0)] * 3
PROGRAM = """G21 G90 G64 P0.05
G0 X5 Y5 Z2
G1 X30 Y5 Z0 F1500
G1 X30 Y25
G3 X10 Y25 I-10 J0
G2 X10 Y5 Z-1 R10
G0 X0 Y0 Z0
M2
"""


def test_the_protocol_and_the_core_name_the_same_profiles():
    assert set(PROFILES) == set(NAMES)
    assert parse("hermite3") == ("hermite3", 4.3) and parse("hermite3:5") == ("hermite3", 5.0)
    assert [order_of(n) for n in ("trapezoid", "jerk", "snap", "poly5", "poly7", "poly9",
                                  "hermite3", "hermite3:3")] == [2, 3, 4, 3, 4, 4, 3, 2]
    with pytest.raises(ValueError, match="unknown profile 'poly11'"):
        parse("poly11")


@pytest.mark.parametrize("name", LAW_NAMES)
def test_a_program_under_each_law_keeps_every_limit_and_ends_exactly(name):
    """Lines, helical arcs and rapids under a law: every move an exact stop (at rest
    between moves), the program's end reached exactly, and the exact motion sampled at
    8 kHz within each axis's and the path's limits the law bounds."""
    from snapcnc.samples import LimitCheck
    cfg = load_config(None)
    plan = plan_program(PROGRAM, cfg, name)
    assert all(isinstance(m.move.profile, (LawProfile, HermiteProfile)) for m in plan.moves)
    for a, b in zip(plan.moves, plan.moves[1:]):
        assert b.t0 == pytest.approx(a.t1, abs=1e-12)  # one after the other: exact stop
    t, s = plan.samples(8000.0)
    end = plan.trajectory().evaluate(np.array([plan.cycle_time]))[:, :, 0]
    assert end[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) and not end[1:].any()
    check = LimitCheck(cfg, 8000.0)  # what plan --verify does
    for m in plan.moves:
        check.move(m.move)
    check.chunk(t, s)
    v = check.result()
    assert v["violations"] == [] and v["limited"] == list("vajd"[:order_of(name)])
    speeds = np.linalg.norm(s[1], axis=0)
    for m in plan.moves:  # at rest at every move's end
        i = int(round(m.t1 * 8000.0))
        if i < len(t):
            assert speeds[i] < 1e-6 * PATH.v + 1e-3 * abs(t[i] - m.t1) * PATH.a


@settings(max_examples=120, deadline=None)
@given(name=st.sampled_from(LAW_NAMES + ["snap"]),
       delta=st.tuples(*[st.one_of(st.just(0.0), st.floats(1e-3, 80),
                                   st.floats(-80, -1e-3))] * 3).filter(any),
       feed=st.floats(1.0, 60.0))
def test_property_axes_start_and_end_together(name, delta, feed):
    """A multi-axis line under any law: every moving axis starts at t = 0 and ends at
    the move's end, exactly at its target, and each keeps its own limits."""
    move = plan_line(np.zeros(3), np.array(delta), name, PATH, AXES, feed)
    T = move.duration
    t = np.linspace(0.0, T, 4001)
    d = move.displacement(t, order_of(name) + 1)
    moving = np.abs(np.array(delta)) > 0
    scale = np.abs(delta).max()
    assert d[0, :, -1] == pytest.approx(move.end - move.start, abs=1e-12 * scale)
    assert move.end - move.start == pytest.approx(np.array(delta), abs=1e-12 * scale)
    inner = d[1, moving][:, 1:-1]
    assert np.all(inner * np.sign(np.array(delta)[moving])[:, None] > 0)  # all move, all along
    for k in range(1, order_of(name) + 1):
        lim = np.array([ax.as_tuple()[k - 1] for ax in AXES])
        assert np.all(np.abs(d[k]).max(axis=1) <= lim * (1 + 1e-9))
        assert np.linalg.norm(d[k], axis=0).max() <= PATH.as_tuple()[k - 1] * (1 + 1e-9)


def test_rapids_can_have_their_own_profile():
    cfg = load_config(None)
    plan = plan_program(PROGRAM, cfg, "snap", rapid_profile="poly7", blend="superposition")
    kinds = {b.kind: type(m.move.profile) for b, m in zip(plan.blocks, plan.moves)}
    assert kinds["rapid"] is LawProfile and kinds["feed"] is Profile
    default = plan_program(PROGRAM, cfg, "snap", blend="superposition")
    assert all(isinstance(m.move.profile, Profile) for m in default.moves)
    # under the look-ahead a rapid's law stays its own move, the feeds blend
    look = plan_program(PROGRAM, cfg, "snap", rapid_profile="poly7")
    kinds = {b.kind: b.bound for b in look.blocks}
    assert kinds["feed"] in ("lookahead", "superposition")
    laws = [m.move for m in look.moves if isinstance(getattr(m.move, "profile", None),
                                                     LawProfile)]
    assert laws and all(not isinstance(m, FilteredMove) for m in laws)


def test_the_program_chooses_a_law_with_a_profile_comment():
    cfg = load_config(None)
    plan = plan_program("G1 X10 F600\n(PROFILE,hermite3:5)\nG1 X20\n(PROFILE,jerk)\nG1 X30\n",
                        cfg, "snap", blend="superposition")
    profiles = [m.move.profile for m in plan.moves]
    assert isinstance(profiles[0], Profile) and profiles[0].order == 4
    assert isinstance(profiles[1], HermiteProfile) and profiles[1].K == 5.0
    assert isinstance(profiles[2], Profile) and profiles[2].order == 3
    with pytest.raises(GCodeError, match="Unknown profile 'poly4'"):
        plan_program("G1 X10 F600\n(PROFILE,poly4)\n", cfg)


def test_bad_profile_names_are_refused_everywhere(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[machine]\nprofile = "hermite3:2"\n')
    with pytest.raises(ConfigError, match=r"machine.profile: profile 'hermite3:2': K must"):
        load_config(str(bad))
    bad.write_text('[machine]\nrapid_profile = "fast"\n')
    with pytest.raises(ConfigError, match="machine.rapid_profile: unknown profile 'fast'"):
        load_config(str(bad))
    payload = messages.encode(messages.LoadProgram(1, "p", "G0 X1", "poly9"))
    assert messages.decode(payload).profile == "poly9"
    bad_payload = payload.replace(b'"poly9"', b'"poly11"')
    with pytest.raises(ProtocolError, match="profile: unknown profile 'poly11'"):
        messages.decode(bad_payload)
    schema = messages.json_schema(messages.LoadProgram)
    assert "pattern" in schema["properties"]["profile"]["anyOf"][0]
    res = snapcnc("plan", str(EXAMPLES / "square.ngc"), "--profile", "poly6")
    assert res.returncode == 2 and "unknown profile 'poly6'" in res.stderr


@pytest.mark.parametrize("name", LAW_NAMES)
def test_law_moves_travel_as_messages_exactly(name):
    cfg = load_config(None)
    plan = plan_program(PROGRAM, cfg, name)
    for m, b in zip(plan.moves, plan.blocks):
        msg = move_to_message(m.move, 1, b.line, b.kind)
        assert point_to_point(msg.law)
        back = move_from_message(messages.decode(messages.encode(msg)))
        t = np.linspace(-0.1, m.move.duration + 0.1, 1001)
        assert np.array_equal(back.displacement(t), m.move.displacement(t))


def test_unit_law_durations_scale_as_the_bounding_limit_says():
    """v-bound: T ∝ Δx; a-bound: T ∝ √Δx; j-bound: T ∝ ∛Δx (and so on) for every law."""
    for name in LAW_NAMES:
        for lim, k in ((Limits(1.0, 1e9, 1e12), 1), (Limits(1e9, 1.0, 1e12), 2),
                       (Limits(1e9, 1e9, 1.0), 3)):
            p1, p8 = plan_1d(name, 1.0, lim), plan_1d(name, 8.0, lim)
            assert p1.bound == "vaj"[k - 1]
            assert p8.duration / p1.duration == pytest.approx(8.0 ** (1 / k), rel=1e-12)


@pytest.mark.integration
@pytest.mark.parametrize("profile,rapid", [("poly9", "hermite3"), ("hermite3:5", "poly5")])
def test_a_run_under_laws_through_the_processes(endpoint, profile, rapid, tmp_path):
    """The real chain plans, places and steps law moves: the cycle time of the offline
    plan, the programmed end in steps, no limit violated on the stepped motion."""
    from tests.test_processes import _programmed_end
    prog = tmp_path / "laws.ngc"
    prog.write_text(PROGRAM)
    res = snapcnc("run", str(prog), "--json", "--speed", "max", "--profile", profile,
                  "--rapid-profile", rapid, env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    run = json.loads(res.stdout)
    plan = json.loads(snapcnc("plan", str(prog), "--json", "--profile", profile,
                              "--rapid-profile", rapid).stdout)
    assert run["cycle_time"] == pytest.approx(plan["cycle_time"], rel=1e-12)
    end = np.rint(_programmed_end(prog) * 160).astype(int)
    assert [run["final_position"]["steps"][a] for a in "xyz"] == end.tolist()
    assert run["completed"] and run["violations"] == []
    assert run["limited"] == ["v", "a", "j"]  # the lowest order of the two: hermite3's
    assert processes_using(endpoint) == []
