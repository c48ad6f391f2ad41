"""Polynomial corner blends: the paper's laws and proximity condition, profiles between
speeds, and random polylines blended within the tolerance and every limit."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from motion.moves import plan_line
from motion.polyblend import blend_polynomial, corner_blend, derivative, min_distance
from motion.profiles import (InfeasibleProfile, Limits, change_distance, plan_profile,
                             plan_profile_between)
from numpy.polynomial import polynomial as P
from planning.blend_polynomial import PolyBlender
from motion.trajectory import TimedMove, Trajectory
from tests.test_blending import TABLE2, _rotate, assert_within_limits_and_ends

LIMITS = Limits(40, 1500, 5000, 60000)


@pytest.mark.parametrize("order", [2, 3, 4])
@pytest.mark.parametrize("v0, v1, dx", [(0, 0, 10), (20, 5, 10), (5, 30, 10), (40, 40, 3),
                                         (30, 0, 4), (0, 12, 1.5), (17, 17, 0.5)])
def test_profiles_between_speeds(order, v0, v1, dx):
    p = plan_profile_between(order, dx, LIMITS, v0, v1)
    t = np.sort(np.concatenate((np.linspace(0, p.duration, 20001), p.knots)))
    s = p.evaluate(t)
    inside = p.evaluate(np.array([0.0, p.duration * (1 - 1e-13)]))
    assert inside[1, 0] == pytest.approx(v0, abs=1e-9)
    assert inside[1, 1] == pytest.approx(v1, rel=1e-9, abs=1e-9)
    assert s[0, -1] == pytest.approx(dx, rel=1e-12)
    for k, lim in enumerate(LIMITS.as_tuple()[:order], start=1):
        assert np.abs(s[k]).max() <= lim * (1 + 1e-9)
    assert np.all(np.diff(s[0]) >= -1e-12)  # never backwards
    out = p.evaluate(np.array([-1.0, p.duration, p.duration + 1.0]))
    assert np.all(out[1:] == 0) and out[0, 2] == pytest.approx(dx, rel=1e-12)


def test_rest_to_rest_between_speeds_is_the_planned_profile():
    for order in (2, 3, 4):
        a, b = plan_profile(order, 10.0, LIMITS), plan_profile_between(order, 10.0, LIMITS, 0, 0)
        assert b.duration == pytest.approx(a.duration, rel=1e-12)


def test_a_speed_change_that_does_not_fit_is_refused():
    need = change_distance(4, LIMITS, 30.0, 0.0)
    with pytest.raises(InfeasibleProfile, match="needs"):
        plan_profile_between(4, 0.9 * need, LIMITS, 30.0, 0.0)


def test_blend_polynomial_meets_its_end_conditions():
    u1, u2 = np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    for through in (None, np.array([0.9, 0.1, 0.0])):
        p = blend_polynomial(1.0, u1, u2, through)
        at = lambda k, s: np.array([P.polyval(s, r) for r in derivative(p, k)])  # noqa: E731
        assert np.allclose(at(0, 0.0), 0, atol=1e-14) and np.allclose(at(0, 1.0), u1 + u2)
        assert np.allclose(at(1, 0.0), 2 * u1) and np.allclose(at(1, 1.0), 2 * u2)
        for k in (2, 3):
            assert np.allclose(at(k, 0.0), 0, atol=1e-12)
            assert np.allclose(at(k, 1.0), 0, atol=1e-11)
        if through is not None:
            assert np.allclose(at(0, 0.5), through, atol=1e-13)


def test_paper_p3_proximity_condition():
    """P3: P1 (0, 420, 425), P2 (0, 600, 1000), P3 (0, 800, 630).  With the blend from P1
    to P3 (the paper's end points), the 8th-order curve with d = 50 mm passes at 50 mm
    from P2; the 7th passes farther.  The paper's 75.1 mm for the 7th depends on the end
    speeds it gave the polynomial, which it does not state (docs/results.md)."""
    p1, p2, p3 = (np.array(v, float) for v in ((0, 420, 425), (0, 600, 1000), (0, 800, 630)))
    u1 = (p2 - p1) / np.linalg.norm(p2 - p1)
    u2 = (p3 - p2) / np.linalg.norm(p3 - p2)
    la, lb = np.linalg.norm(p2 - p1), np.linalg.norm(p3 - p2)
    # the symmetric construction with L = the shorter side, the other side trimmed
    L = min(la, lb)
    start = p2 - L * u1
    seven = blend_polynomial(L, u1, u2)
    d7 = min_distance(seven, p2 - start)[0]
    w = (u2 - u1) / np.linalg.norm(u2 - u1)
    eight = blend_polynomial(L, u1, u2, p2 - start + 50.0 * w)
    d8, sigma = min_distance(eight, p2 - start)
    assert d8 == pytest.approx(50.0, rel=1e-9) and sigma == pytest.approx(0.5, abs=1e-6)
    assert d7 > d8


@pytest.mark.parametrize("turn", [1.0, 30.0, 90.0, 150.0])
def test_corner_blend_uses_the_tolerance(turn):
    u1 = np.array([1.0, 0, 0])
    u2 = np.array([math.cos(math.radians(turn)), math.sin(math.radians(turn)), 0])
    free = corner_blend(u1, u2, 0.1, 100.0)
    assert free.degree == 7 and free.deviation == pytest.approx(0.1, rel=1e-6)
    capped = corner_blend(u1, u2, 0.1, 0.5 * free.L)  # the lines cap L: proximity
    assert capped.degree == 8 and capped.deviation == pytest.approx(0.1, rel=1e-6)


def _evaluate(placed, t, nderiv=5):
    """The placed moves as the executor evaluates them (forward, in chunks)."""
    traj = Trajectory(placed[0].move.start)
    for p in placed:
        traj.append(TimedMove(p.t0, p.move))
    return np.concatenate([traj.evaluate(t[lo:lo + 8192], nderiv)
                           for lo in range(0, len(t), 8192)], axis=2)


def _polyline(spec, order, path, axes, feed):
    pos, d = np.zeros(3), np.array([1.0, 0.0, 0.0])
    moves, corners = [], []
    for i, (length, turn) in enumerate(spec):
        if i:
            d = _rotate(d, math.radians(turn), np.array([0.3, -0.2, 1.0]))
            corners.append(pos.copy())
        end = pos + d * length
        moves.append(plan_line(pos, end, order, path, axes, feed))
        pos = end
    return moves, corners, pos


scale = st.floats(-0.5, 0.5).map(lambda e: 10.0 ** e)


@example(spec=[(10.0, 0.0), (10.0, 6.710172382777586e-07)], order=2, tol=1.0,
         scales=(1.0, 1.0, 1.0, 1.0), axis_f=(1.0, 1.0, 1.0), feed=1.0)  # nearly straight
@settings(max_examples=60, deadline=None)
@given(spec=st.lists(st.tuples(st.floats(-2, 2).map(lambda e: 10.0 ** e), st.floats(0, 175)),
                     min_size=2, max_size=6),
       order=st.sampled_from([2, 3, 4]), tol=st.floats(-3, 0).map(lambda e: 10 ** e),
       scales=st.tuples(scale, scale, scale, scale), axis_f=st.tuples(scale, scale, scale),
       feed=st.floats(1, 60))
def test_property_polynomial_blends_hold_tolerance_and_limits(spec, order, tol, scales,
                                                              axis_f, feed):
    path = Limits(*(q * s for q, s in zip(TABLE2.as_tuple(), scales)))
    axes = [Limits(*(q * f for q in path.as_tuple())) for f in axis_f]
    moves, corners, end = _polyline(spec, order, path, axes, feed)
    b = PolyBlender(path, axes)
    placed = []
    for m in moves:
        placed += b.add(m, order, tol)
    placed += b.flush()
    for x, y in zip(placed, placed[1:]):  # one after another, no gap, no overlap
        assert y.t0 == pytest.approx(x.t0 + x.move.duration, rel=1e-12, abs=1e-12)
    total = b.clock
    knots = [p.t0 + np.linspace(0, p.move.duration, 100) for p in placed]
    t = np.sort(np.concatenate([np.linspace(0, total, 8000)] + knots))
    s = _evaluate(placed, t)
    assert_within_limits_and_ends(s, order, path, axes,
                                  _evaluate(placed, np.array([total]), 1)[0, :, 0], end)
    for c in b.corners:  # each blend's closest approach to its corner: within ε
        assert c.deviation <= tol * (1 + 1e-6)
        blend = next(p for p in placed if p.t0 == c.t0)
        near = np.linspace(c.t0, c.t0 + blend.move.duration, 4001)
        pts = _evaluate(placed, near, 1)[0]
        dist = np.linalg.norm(pts - blend.move.corner[:, None], axis=0).min()
        # (a nearly straight corner passes within rounding of it: nanometres)
        assert dist == pytest.approx(c.deviation, rel=1e-3, abs=1e-8 * max(1.0, c.L))
    # the speed is continuous: no jump at any junction
    v = np.linalg.norm(s[1], axis=0)
    assert np.abs(np.diff(v)).max() <= path.a * (t[1:] - t[:-1]).max() * 1.01 + 1e-9


@pytest.mark.integration
@pytest.mark.parametrize("profile", ["trapezoid", "jerk", "snap"])
def test_polynomial_blends_through_the_processes_match_the_offline_plan(endpoint, profile):
    import json

    from tests.conftest import EXAMPLES, processes_using, snapcnc
    from tests.test_processes import _programmed_end
    # (square.ngc: its blends are sooner than exact stops under every profile, so the
    # floor keeps them; move3d.ngc's under jerk are not, and run as exact stops)
    res = snapcnc("run", str(EXAMPLES / "square.ngc"), "--json", "--speed", "max",
                  "--blend", "polynomial", "--profile", profile,
                  env={"SNAPCNC_ENDPOINT": endpoint})
    assert res.returncode == 0, res.stderr
    run = json.loads(res.stdout)
    plan = json.loads(snapcnc("plan", str(EXAMPLES / "square.ngc"), "--json", "--blend",
                              "polynomial", "--profile", profile).stdout)
    assert run["cycle_time"] == pytest.approx(plan["cycle_time"], rel=1e-12)
    assert any(b["kind"] == "blend" for b in plan["blocks"])
    end = np.rint(_programmed_end(EXAMPLES / "square.ngc") * 160).astype(int)
    assert [run["final_position"]["steps"][a] for a in "xyz"] == end.tolist()
    assert run["completed"] and run["violations"] == []
    assert processes_using(endpoint) == []
