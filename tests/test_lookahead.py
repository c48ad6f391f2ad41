"""The look-ahead (motion.fir, motion.lookahead, planning.blend_lookahead): exact
filtered moves, and on random chains of short lines, arcs and helices the limits and the
tolerance held on the motion sampled at the control period, and the exact end.  (How its
cycle time compares with the superposition blend's and across tolerances is measured by
``python -m benchmarks.lookahead``: a measurement, not a pass/fail property yet.)"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from benchmarks.lookahead import random_chain
from motion import lookahead
from motion.fir import FilteredMove, difference_peaks, kernel_for
from motion.lookahead import stair
from motion.profiles import Limits, plan_profile
from protocol.config import parse_machine
from planning.stream import plan_program
from planning.pathcheck import SPACING, path_deviation, programmed_points

CFG = parse_machine()
PATH = Limits(*CFG.path_limits)
T_S = CFG.control_period
ORDERS = {"trapezoid": 2, "jerk": 3, "snap": 4}


def _executed(plan, rate: float = 1.0 / T_S) -> tuple[np.ndarray, np.ndarray]:
    """The exact motion at every control period: times and (5, 3, N) states."""
    return plan.samples(rate)


def _limits_held(state: np.ndarray, order: int) -> list[str]:
    out = []
    path = np.array(CFG.path_limits)
    axes = np.array([a.limits for a in CFG.axes]).T
    for r in range(1, order + 1):
        mag = float(np.linalg.norm(state[r], axis=0).max())
        if mag > path[r - 1] * (1 + 1e-6):
            out.append(f"path derivative {r}: {mag:.6g} > {path[r - 1]:g}")
        comp = np.abs(state[r]).max(axis=1)
        for i in range(3):
            if comp[i] > axes[r - 1, i] * (1 + 1e-6):
                out.append(f"axis {i} derivative {r}: {comp[i]:.6g} > {axes[r - 1, i]:g}")
    return out


# ---- the filter itself -----------------------------------------------------------------

@pytest.mark.parametrize("order", [2, 3, 4])
def test_one_pulse_is_the_time_optimal_rest_to_rest_move(order):
    """A long line filtered by the kernel of its speed is the 15-/7-/3-segment profile:
    same duration, same end, same peak derivatives."""
    k = kernel_for(order, 50.0, PATH)
    move = FilteredMove(np.zeros(3), k, np.array([2.0]), np.array([[50.0, 0, 0]]),
                        np.array([1]), PATH)
    ref = plan_profile(order, 100.0, PATH)
    assert move.duration == pytest.approx(ref.duration, rel=1e-12)
    t = np.linspace(0.0, move.duration, 20001)
    got = move.displacement(t)
    want = ref.evaluate(t)
    for r in range(order + 1):
        assert np.abs(got[r, 0] - want[r]).max() <= 1e-9 * max(1.0, np.abs(want[r]).max())
    assert np.array_equal(move.displacement(np.array([move.duration + 1]))[0, :, 0],
                          [100.0, 0.0, 0.0])


def test_filtered_derivatives_are_consistent_and_bounded_by_the_differences():
    """Each derivative integrates to the one below (finite differences), and the top one
    never exceeds what the pulse train's differences promise."""
    rng = np.random.default_rng(7)
    d = rng.uniform(0.001, 0.05, 60)
    ang = np.cumsum(rng.uniform(-0.3, 0.3, 60))
    speed = rng.uniform(5, 40, 60)
    v = np.c_[speed * np.cos(ang), speed * np.sin(ang), np.zeros(60)]
    k = kernel_for(4, 50.0, PATH)
    move = FilteredMove(np.array([1.0, 2.0, 3.0]), k, d, v, np.arange(60), PATH)
    t = np.sort(rng.uniform(0, move.duration, 400))
    h = 1e-7
    a, b = move.displacement(t), move.displacement(t + h)
    for r in range(4):
        scale = max(1.0, float(np.abs(a[r + 1]).max()))
        assert np.abs((b[r] - a[r]) / h - a[r + 1]).max() < 1e-3 * scale
    peaks = difference_peaks(d, v, k)
    dense = move.displacement(np.linspace(0, move.duration, 50001))
    for r, (_, val) in enumerate(peaks, start=2):
        assert np.linalg.norm(dense[r], axis=0).max() <= \
            np.linalg.norm(val, axis=1).max() * (1 + 1e-9)
    end = move.start + (v * d[:, None]).sum(axis=0)
    assert np.abs(move.end - end).max() < 1e-12


# ---- programs ---------------------------------------------------------------------------

@st.composite
def programs(draw) -> tuple[str, float]:
    """A chain of short lines, arcs and helices (random lengths 0.005–5 mm, random turns,
    a random tolerance and feed: benchmarks.lookahead.random_chain) and its tolerance."""
    text = random_chain(np.random.default_rng(draw(st.integers(0, 2**32 - 1))))
    return text, float(text.split(" P", 1)[1].split()[0])


def _check(text: str, tol: float, profile: str) -> dict:
    plan = plan_program(text, CFG, profile)
    assert plan.moves, "the program moves"
    t, state = _executed(plan)
    assert t.size > 10
    problems = _limits_held(state, ORDERS[profile])
    assert not problems, problems
    dev = path_deviation(programmed_points(text), state[0].T)
    assert dev.max() <= tol + SPACING, f"deviation {dev.max():.6g} > tolerance {tol}"
    end = plan.trajectory().position_at(plan.cycle_time)
    assert np.abs(end - plan.moves[-1].move.end).max() < 1e-9  # at rest on the end point
    return {"cycle": plan.cycle_time, "deviation": float(dev.max())}


FAST = dict(deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
            suppress_health_check=[HealthCheck.too_slow])


@settings(max_examples=30, **FAST)
@given(programs(), st.sampled_from(["trapezoid", "jerk", "snap"]))
def test_random_chains_hold_every_limit_and_the_tolerance(prog, profile):
    """... and are never slower (beyond 1 %) than the superposition blend of the same
    program (a short group is compared whole with it, exact arcs included)."""
    text, tol = prog
    look = _check(text, tol, profile)["cycle"]
    sup = plan_program(text, CFG, profile, blend="superposition").cycle_time
    assert look <= 1.01 * sup, f"look-ahead {look:.4f} s, superposition {sup:.4f} s"


def test_exact_path_stops_at_corners_and_runs_through_collinear_moves():
    """G61: the path is exact; a collinear junction keeps its speed, a corner stops."""
    text = "G21 G90 G61 F3000\nG1 X10\nG1 X20\nG1 X20 Y10\nM2\n"
    plan = plan_program(text, CFG, "snap")
    t, state = _executed(plan)
    dev = path_deviation(programmed_points(text), state[0].T)
    assert dev.max() <= SPACING
    speed = np.linalg.norm(state[1], axis=0)
    at_joint = np.argmin(np.abs(state[0][0] - 10.0) + np.abs(state[0][1]))
    assert speed[at_joint] > 40.0  # X10 is only a point on a straight line
    corner = (np.abs(state[0][0] - 20.0) < 1e-6) & (np.abs(state[0][1]) < 1e-6)
    assert corner.any() and speed[corner].min() == pytest.approx(0.0, abs=1e-9)


def test_naive_cam_merges_nearly_collinear_feeds_within_q():
    """G64 P Q: chords within Q of a line become one piece; Q0 keeps them all."""
    pts = [f"G1 X{x * 0.05:.4f} Y{0.001 * math.sin(x):.4f}" for x in range(1, 401)]
    body = "\n".join(pts) + "\nM2\n"
    merged = plan_program("G21 G90 G64 P0.1 Q0.01 F3000\n" + body, CFG, "snap")
    kept = plan_program("G21 G90 G64 P0.1 Q0 F3000\n" + body, CFG, "snap")
    pulses = lambda p: sum(m.move.durations.size for m in p.moves)  # noqa: E731
    assert pulses(merged) * 20 <= pulses(kept)
    for plan, text in ((merged, "G21 G90 G64 P0.1 Q0.01 F3000\n" + body),):
        _, state = _executed(plan)
        dev = path_deviation(programmed_points(text), state[0].T)
        assert dev.max() <= 0.1 + SPACING


@pytest.mark.parametrize("profile", ["jerk", "snap"])
def test_g64_without_q_merges_without_starving_the_corners(profile):
    """G64 P0.1 with no Q (the merge takes a twentieth of P) on a turn of 0.05 mm chords of a
    20 mm circle at F6000: as soon as with nothing merged (Q0), within 2 % — when the
    merge took half of P, its lines' corners had too little left: 1.6-2.3x slower — and
    within the tolerance on the executed motion."""
    chords = [f"G1 X{20 * math.cos(0.0025 * i):.4f} Y{20 * math.sin(0.0025 * i):.4f}"
              for i in range(1, 2514)]
    body = "G0 X20 Y0\n" + "\n".join(chords) + "\nM2\n"
    text = "G21 G90 G17 G64 P0.1 F6000\n" + body
    merged = plan_program(text, CFG, profile)
    kept = plan_program("G21 G90 G17 G64 P0.1 Q0 F6000\n" + body, CFG, profile)
    assert merged.cycle_time <= 1.02 * kept.cycle_time
    _, state = _executed(merged)
    assert path_deviation(programmed_points(text), state[0].T).max() <= 0.1 + SPACING


def test_a_program_of_short_moves_runs_near_its_feed():
    """The 720-chord circle (r 20 mm, F3000) under the trapezoid profile runs within
    5 % of its length at the feed plus one kernel (LinuxCNC: 2.99 s)."""
    lines = ["G21 G90 G17 G0 X20 Y0 F3000"]
    for i in range(1, 721):
        a = 2 * math.pi * i / 720
        lines.append(f"G1 X{20 * math.cos(a):.4f} Y{20 * math.sin(a):.4f}")
    text = "\n".join(lines) + "\nM2\n"
    plan = plan_program(text, CFG, "trapezoid")
    single = plan_profile(2, plan.path_length, Limits(50.0, PATH.a)).duration
    assert plan.cycle_time <= single * 1.05
    _check(text, 0.1, "trapezoid")


# ---- staircases: a kernel sized for a share of the top speed ---------------------------

@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.floats(0.001, 50.0), st.floats(0.1, 50.0), st.floats(0.5, 30.0),
       st.floats(0.01, 0.3))
def test_a_stair_covers_its_piece_in_steps_a_kernel_apart(length, speed, step, hold):
    durations, speeds = stair(length, speed, step, hold)
    d, v = np.array(durations), np.array(speeds)
    assert float(np.sum(d * v)) == pytest.approx(length, rel=1e-9)
    assert v.max() <= speed * (1 + 1e-12) and v.min() > 0
    jumps = np.abs(np.diff(np.concatenate(([0.0], v, [0.0]))))
    assert jumps.max() <= step * (1 + 1e-12)
    # every step a kernel (``hold``) after the one before it, but the top level's rise
    # and fall, which may come sooner only when each is at most half a step
    starts = np.concatenate(([0.0], np.cumsum(d)))
    times = starts[np.flatnonzero(jumps > 0)]
    close = np.flatnonzero(np.diff(times) < hold * (1 - 1e-12))
    assert close.size <= 1
    if close.size:
        assert jumps[jumps > 0][close[0]] <= 0.5 * step * (1 + 1e-12)


def _circle_720() -> str:
    lines = ["G21 G90 G17 G0 X20 Y0 F3000"]
    for i in range(1, 721):
        a = 2 * math.pi * i / 720
        lines.append(f"G1 X{20 * math.cos(a):.4f} Y{20 * math.sin(a):.4f}")
    return "\n".join(lines) + "\nM2\n"


def test_a_staircase_kernel_holds_every_limit_and_the_sooner_kernel_is_chosen(monkeypatch):
    """The 720-chord circle under snap, made to take the kernel of half the top speed's
    step: its starts and stops are staircases, and every limit and the tolerance hold on
    the executed motion; left to choose, the planner takes the sooner kernel (with the
    curve's offset the one step's, which averages the circle too much without it)."""
    text = _circle_720()
    chosen = plan_program(text, CFG, "snap")
    monkeypatch.setattr(lookahead, "STEP_SHARES", (0.5,))
    plan = plan_program(text, CFG, "snap")
    one_step = kernel_for(4, 1.1 * 50.0, PATH).length
    kernels = {m.move.kernel.length for m in plan.moves if hasattr(m.move, "kernel")}
    assert kernels and max(kernels) < 0.9 * one_step  # a staircase's kernel
    stairs = _check(text, 0.1, "snap")["cycle"]
    assert chosen.cycle_time <= stairs
    monkeypatch.setattr(lookahead, "STEP_SHARES", (1.0,))
    assert chosen.cycle_time <= plan_program(text, CFG, "snap").cycle_time * (1 + 1e-9)


def test_a_short_program_with_exact_arcs_is_compared_whole_with_superposition():
    """Arcs too tight for the kernel run exactly, from rest to rest; the short program
    around them is still compared whole with its superposition blend, which overlaps an
    arc's stop with its neighbours' (a random chain of benchmarks.lookahead, seed 11: the
    look-ahead was 8 % slower, in parts)."""
    text = """G21 G90 G17 G64 P0.005 F600
G1 X0.085664 Y0.051592
G1 X1.652958 Y-4.696417
G1 X1.487344 Y-5.682608
G2 X1.387356 Y-5.683032 Z0.100000 I-0.058464 J1.999145
G1 X1.287362 Y-5.684182
G1 X1.704003 Y-6.593253
G1 X1.587914 Y-7.079590
G2 X2.269393 Y-6.890948 I0.246419 J0.435061
G1 X1.964564 Y-6.494616
G1 X2.425957 Y-4.548565
G1 X0.458958 Y-4.910387
G1 X2.053680 Y-0.171520
G1 X2.037728 Y-0.183585
G1 X1.047524 Y-0.043962
M2
"""
    look = _check(text, 0.005, "snap")["cycle"]
    sup = plan_program(text, CFG, "snap", blend="superposition").cycle_time
    assert look <= 1.01 * sup, f"look-ahead {look:.4f} s, superposition {sup:.4f} s"


@settings(max_examples=30, **FAST)
@given(programs(), st.sampled_from(["trapezoid", "jerk", "snap"]))
def test_blending_is_never_slower_than_exact_stop(prog, profile):
    """A machinist's floor: the default blend never takes longer than stopping at every
    move at full limits (``--blend none``; a blend plans its moves with half the top
    derivative, and the look-ahead stops at sharp corners for a kernel)."""
    text, _ = prog
    look = plan_program(text, CFG, profile).cycle_time
    exact = plan_program(text, CFG, profile, blend="none").cycle_time
    assert look <= exact * (1 + 1e-9), f"look-ahead {look:.4f} s, exact stop {exact:.4f} s"


@pytest.mark.parametrize("profile", ["trapezoid", "jerk", "snap"])
def test_a_rapid_after_a_long_stretch_of_slow_feeds_runs_at_the_rapid_speed(profile):
    """200 zigzag feeds at F600 (more than a short group: the stretch streams), then a
    200 mm G0: the kernel, sized for the feeds' 10 mm/s, capped the rapid there (30.5 s
    against 15.9 s of exact stops, trapezoid).  The rapid starts a stretch of its own."""
    lines = ["G21 G90 G64 P0.1", "F600"] + [
        f"G1 X{0.5 * i:.3f} Y{0.05 * (i % 2):.3f}" for i in range(1, 201)]
    text = "\n".join(lines + ["G0 X300 Y0", "G1 X300 Y5", "M2"]) + "\n"
    plan = plan_program(text, CFG, profile)
    exact = plan_program(text, CFG, profile, blend="none").cycle_time
    assert plan.cycle_time < exact, (plan.cycle_time, exact)
    t, state = _executed(plan)
    speed = np.linalg.norm(state[1], axis=0)
    rapid = state[0][0] > 110.0  # well inside the G0
    assert speed[rapid].max() > 0.99 * CFG.path_limits[0]  # 50 mm/s, not the feed's 10
    assert not _limits_held(state, ORDERS[profile])


def test_the_trapezoids_box_is_sized_for_the_feed_where_a_short_rapid_leads():
    """The butterfly: a 3.6 mm G0 at 50 mm/s, then arcs at F2400.  A box sized for the
    rapid (1.1 · 50 / 1500 s) slows every sharp corner of the feeds; one for the feed
    (1.1 · 40 / 1500 s) slows the rapid a little, and the estimate finds it sooner."""
    from tests.conftest import ROOT
    lines = (ROOT / "examples" / "butterfly.ngc").read_text().splitlines()
    text = "\n".join(lines[:40] + ["G0 X0 Y0", "M30"]) + "\n"  # (36 arcs of it)
    plan = plan_program(text, CFG, "trapezoid")
    boxes = {m.move.kernel.boxes for m in plan.moves if isinstance(m.move, FilteredMove)}
    assert len(boxes) == 1
    assert boxes.pop() == (pytest.approx(lookahead.STEP_ROOM * 40.0 / 1500.0),)
    _, state = _executed(plan)
    assert not _limits_held(state, 2)
