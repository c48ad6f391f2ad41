"""Arcs and helices: every limit on the true 3-D motion, on the circle, exact ends, speed."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.arcs import CAP_FRACTION, peak_values, plan_arc
from motion.profiles import DERIVATIVES, InfeasibleProfile, Limits, plan_profile

TABLE2 = Limits(50, 1500, 5000, 60000)


def _frame(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(n, a)
    return n, u / np.linalg.norm(u)


def _arc(r, sweep, rise, normal, order=4, path=TABLE2, axes=None, feed=30.0, phase=0.3):
    n, u0 = _frame(normal)
    w0 = np.cross(n, u0)
    center = np.array([1.0, -2.0, 3.0])
    start = center + r * (math.cos(phase) * u0 + math.sin(phase) * w0)
    ang = phase + sweep
    end = center + r * (math.cos(ang) * u0 + math.sin(ang) * w0) + n * rise
    return plan_arc(start, center, n, sweep, end, order, path, axes or [path] * 3,
                    feed), start, end, center, n


def _dense(move, n=6000):
    t = np.concatenate((move.profile.knots, np.linspace(0, move.duration, n)))
    return np.sort(t), move.displacement(np.sort(t), 5)


def test_frame_derivatives_match_finite_differences():
    move, start, *_ = _arc(3.0, 4.0, 1.5, (0.2, -0.3, 1.0), feed=40)
    t = np.linspace(0.05, move.duration - 0.05, 50)
    h = 1e-4
    for r in range(1, 5):
        num = (move.displacement(t + h, r)[r - 1] - move.displacement(t - h, r)[r - 1]) / (2 * h)
        exact = move.displacement(t, r + 1)[r]
        scale = np.abs(exact).max() + 1e-12
        assert np.abs(num - exact).max() <= 2e-5 * scale, r


radii = st.floats(math.log10(0.05), 3.0).map(lambda e: 10.0 ** e)
sweeps = st.floats(math.radians(1), 3.5 * 2 * math.pi)
unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 0.1)
decade = st.floats(-0.5, 1.0).map(lambda e: 10.0 ** e)  # limits from 0.3x to 10x Table 2


@settings(max_examples=250, deadline=None)
@given(r=radii, sweep=sweeps, rise_f=st.floats(-2, 2), normal=unit,
       order=st.sampled_from([2, 3, 4]), scales=st.tuples(decade, decade, decade, decade),
       axis_f=st.tuples(decade, decade, decade), feed=st.floats(0.5, 200))
def test_property_arcs_hold_every_limit_on_the_circle_to_the_end(r, sweep, rise_f, normal,
                                                                  order, scales, axis_f, feed):
    path = Limits(*(q * s for q, s in zip(TABLE2.as_tuple(), scales)))
    axes = [Limits(*(q * f for q in path.as_tuple())) for f in axis_f]
    rise = rise_f * r
    move, start, end, center, n = _arc(r, sweep, rise, normal, order, path, axes, feed)
    t, d = _dense(move)
    # on the helix: distance from the axis through the centre
    p = start + d[0].T
    rel = p - center
    radial = rel - np.outer(rel @ n, n)
    assert np.abs(np.linalg.norm(radial, axis=1) - r).max() <= 1e-9 * r
    assert np.abs(move.start + move.displacement(np.array([move.duration]), 1)[0, :, 0]
                  - end).max() <= 1e-9 * max(r, abs(rise), 1.0)
    for k, name in enumerate(DERIVATIVES[:order], start=1):
        assert np.linalg.norm(d[k], axis=0).max() <= getattr(path, name) * (1 + 1e-6), name
        for i in range(3):
            assert np.abs(d[k, i]).max() <= getattr(axes[i], name) * (1 + 1e-6), (name, i)
    # the speed reaches the feed when the caps allow it and the arc is long enough: as
    # long as the same helix needs to reach the feed (made 1000 times longer, it cruises)
    allowed = feed <= min(path.v, min(a.v for a in axes)) * (1 - 1e-6) and \
        feed <= CAP_FRACTION * move.cruise_cap
    if allowed:
        long, *_ = _arc(r, sweep * 1000, rise * 1000, normal, order, path, axes, feed)
        needed = plan_profile(order, 1e12, long.limits)
        accel = needed.evaluate(np.array([needed.knots[len(needed.durations) // 2]]))[0, 0]
        if move.length >= 2.0 * accel * (1 + 1e-9):
            assert abs(move.profile.peak_velocity) == pytest.approx(feed, rel=1e-9)


@pytest.mark.parametrize("plane", [(0, 0, 1), (0, 1, 0), (1, 0, 0)])
def test_long_arcs_reach_the_feed_in_every_plane(plane):
    move, *_ = _arc(100.0, 2 * math.pi, 0.0, plane, feed=30.0)
    assert abs(move.profile.peak_velocity) == pytest.approx(30.0, rel=1e-12)
    assert move.profile.periods["t_v"] > 0


def test_multi_turn_helix_is_exact():
    move, start, end, center, n = _arc(5.0, 3 * 2 * math.pi, 12.0, (0, 0, 1), feed=20)
    assert move.length == pytest.approx(math.hypot(5 * 6 * math.pi, 12), rel=1e-12)
    t, d = _dense(move, 20000)
    z = (start + d[0].T)[:, 2]
    assert np.all(np.diff(z) >= -1e-12)  # climbs steadily


def test_small_radius_at_high_feed_is_slowed_by_the_caps_not_rejected():
    move, *_ = _arc(0.1, math.pi, 0.0, (0, 0, 1), feed=3000 / 60)
    caps = [math.sqrt(1500 * 0.1), (5000 * 0.01) ** (1 / 3), (60000 * 1e-3) ** 0.25]
    assert move.cruise_cap == pytest.approx(min(caps), rel=1e-12)
    assert abs(move.profile.peak_velocity) <= CAP_FRACTION * min(caps) * (1 + 1e-12)
    peaks = peak_values(move, 4, list(TABLE2.as_tuple()))
    assert np.all(peaks <= np.array(TABLE2.as_tuple()) * (1 + 1e-6))


@pytest.mark.parametrize("path", [Limits(50, 0.0, 5000, 60000), Limits(50, 1500, 0.0, 60000)])
def test_impossible_limits_are_a_clear_error(path):
    with pytest.raises(InfeasibleProfile, match="must be positive"):
        _arc(1.0, 1.0, 0.0, (0, 0, 1), path=path)


def test_zero_radius_is_an_error():
    with pytest.raises(InfeasibleProfile, match="radius"):
        plan_arc([0, 0, 0], [0, 0, 0], [0, 0, 1], 1.0, [0, 0, 0], 4, TABLE2, [TABLE2] * 3)


def test_programmed_end_off_the_circle_is_reached_exactly():
    """Centre-format arcs within LinuxCNC's radius tolerance: the end is the programmed one."""
    start, center, end = np.array([0.0, 0, 0]), np.array([24.9857, 0, 0]), np.array([50, 0, 0.0])
    move = plan_arc(start, center, [0, 0, -1], math.pi, end, 4, TABLE2, [TABLE2] * 3, 30)
    got = move.start + move.displacement(np.array([move.duration]), 1)[0, :, 0]
    assert np.abs(got - end).max() <= 1e-12 * 50
    t, d = _dense(move)
    for k, name in enumerate(DERIVATIVES, start=1):
        assert np.linalg.norm(d[k], axis=0).max() <= getattr(TABLE2, name) * (1 + 1e-6)
