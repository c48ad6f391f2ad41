"""Offline planning (``snapcnc plan``): tables, totals, samples, profile choice, errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from protocol.config import parse_machine
from planning.stream import PlanError, peak_speed, plan_program
from tests.conftest import EXAMPLES, snapcnc

CFG = parse_machine()


def test_plan_table_and_totals():
    res = snapcnc("plan", str(EXAMPLES / "arcs.ngc"), "--json", "--verify")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    kinds = [b["kind"] for b in out["blocks"]]
    assert kinds == ["rapid", "arc", "arc", "arc", "arc", "arc", "feed", "rapid"]
    # one move at a time, exact stop: the moves follow one another
    exact = json.loads(snapcnc("plan", str(EXAMPLES / "arcs.ngc"), "--json",
                               "--tolerance", "0", "--blend", "superposition").stdout)
    assert exact["cycle_time"] == pytest.approx(sum(b["duration"] for b in exact["blocks"]),
                                                rel=1e-12)
    assert out["verify"]["violations"] == []
    # the look-ahead's parts, or — a short program, known whole — the superposition
    # blend or exact stops where that is sooner
    assert {b["bound"] for b in out["blocks"]} <= {"lookahead", "superposition", "exact"}
    assert {b["bound"] for b in exact["blocks"]} <= {"feed", "centripetal", "v", "a", "j",
                                                     "d", "distance"}
    assert out["path_length"] > 0 and out["planning_time"] > 0


@pytest.mark.parametrize("suffix", ["csv", "npz"])
def test_plan_writes_exact_samples(tmp_path, suffix):
    out = tmp_path / f"s.{suffix}"
    res = snapcnc("plan", str(EXAMPLES / "square.ngc"), "--samples", "500", "--out", str(out))
    assert res.returncode == 0, res.stderr
    plan = plan_program((EXAMPLES / "square.ngc").read_text(), CFG)
    t, state = plan.samples(500.0)
    if suffix == "npz":
        data = np.load(out)
        assert np.array_equal(data["t"], t) and np.array_equal(data["v"], state[1].T)
        pos = data["position"]
    else:
        rows = np.loadtxt(out, delimiter=",", skiprows=1)
        assert rows.shape == (len(t), 16)
        pos = rows[:, 1:4]
        assert np.array_equal(rows[:, 13:16], state[4].T)
    assert np.array_equal(pos, state[0].T)
    assert len(t) == int(plan.cycle_time * 500) + 1 and t[-1] <= plan.cycle_time
    end = plan.trajectory().evaluate(np.array([plan.cycle_time]), 1)[0, :, 0]
    assert np.allclose(end, 0, rtol=0, atol=1e-9)  # the square returns to its start


def test_program_profile_choice_overrides_from_there_on():
    text = "G1 X10 F600\n(PROFILE,trapezoid)\nG1 X20\n(PROFILE, JERK)\nG1 X30\n"
    plan = plan_program(text, CFG, profile="snap")
    order = lambda m: getattr(m, "order", None) or m.profile.order  # noqa: E731
    assert [order(m.move) for m in plan.moves] == [4, 2, 3]  # a stretch or a move each
    plan = plan_program(text, CFG, profile="snap", blend="superposition")
    assert [m.move.profile.order for m in plan.moves] == [4, 2, 3]


def test_rapids_use_the_rapid_velocity():
    cfg = parse_machine("[machine]\nrapid_velocity = 20\n")
    plan = plan_program("G0 X200\n", cfg)
    assert peak_speed(plan.moves[0].move) == pytest.approx(20, rel=1e-12)
    plan = plan_program("G0 X200\n", cfg, blend="superposition")
    assert abs(plan.moves[0].move.profile.peak_velocity) == pytest.approx(20, rel=1e-12)


def test_an_infeasible_block_names_its_line():
    cfg = parse_machine()
    cfg.data["axes"]["z"]["acceleration"] = 0.0  # past validation: the planner's own check
    with pytest.raises(PlanError, match=r"p\.ngc:2: "):
        plan_program("G0 X1\nG1 Z1 F60\n", cfg, file="p.ngc")


def test_plan_reports_gcode_errors():
    res = snapcnc("plan", "/nonexistent.ngc")
    assert res.returncode == 1 and "cannot read" in res.stderr


def test_check_summarises_valid_programs_with_a_time_bound_or_the_planned_time():
    res = snapcnc("check", str(EXAMPLES / "arcs.ngc"), "--json")
    assert res.returncode == 0, res.stderr
    (out,) = json.loads(res.stdout)
    assert out["valid"] and out["arcs"] == 5 and out["moves"] == 3 and out["warnings"] == []
    plan = plan_program((EXAMPLES / "arcs.ngc").read_text(), CFG)
    assert out["planned_time"] is None  # no plan unless asked
    # a lower bound: the path at its programmed speeds, no acceleration
    assert 0.5 * plan.cycle_time < out["time_bound"] < plan.cycle_time
    assert out["length"] == pytest.approx(plan.path_length, rel=1e-9)
    (timed,) = json.loads(snapcnc("check", str(EXAMPLES / "arcs.ngc"), "--json",
                                  "--time").stdout)
    assert timed["planned_time"] == pytest.approx(plan.cycle_time, rel=1e-12)
    text = snapcnc("check", str(EXAMPLES / "arcs.ngc")).stdout
    assert f"at least {out['time_bound']:.2f} s" in text


def test_check_reports_every_error_and_fails(tmp_path):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G1 X1\nG0 X1 Q2\nG0 X2\n")
    res = snapcnc("check", str(bad))
    assert res.returncode == 1
    assert res.stderr.splitlines() == [
        f"{bad}:3: warning: {bad} ends without M2, M30 or %: the program ends at its last "
        "line (LinuxCNC refuses such a file)",
        f"{bad}:1:1: Cannot do g1 with zero feed rate",
        f"{bad}:2:7: Q word with no g code that uses it"]


def test_check_reports_an_error_repeated_in_a_loop_once_with_its_count(tmp_path):
    bad = tmp_path / "loop.ngc"
    bad.write_text("G21 F100\n#1=0\no1 while [#1 LT 800]\nG1 X[#1/100] P3\n#1=[#1+1]\n"
                   "o1 endwhile\nG0 X1 Q2\nM2\n")
    res = snapcnc("check", str(bad))
    assert res.returncode == 1
    assert res.stderr.splitlines() == [
        f"{bad}:4:14: P word with no g code that uses it (800 times)",
        f"{bad}:7:7: Q word with no g code that uses it"]
    (out,) = json.loads(snapcnc("check", str(bad), "--json").stdout)
    assert out["error_counts"] == [800, 1] and len(out["errors"]) == 2
