"""3-D lines with per-axis limits, the trajectory evaluator and drift-free quantization."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.moves import line_limits, plan_line
from motion.profiles import DERIVATIVES, Limits
from motion.steps import StepOverflow, absolute_steps, step_increments
from motion.trajectory import TimedMove
from execution.stepper import Stepper

PATH = Limits(50, 1500, 5000, 60000)
AXES = [Limits(50, 1500, 5000, 60000), Limits(30, 800, 4000, 50000), Limits(10, 300, 900, 9000)]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-200, 200), min_size=6, max_size=6), st.sampled_from([2, 3, 4]),
       st.floats(0.5, 100))
def test_property_line_holds_path_and_axis_limits(coords, order, feed):
    start, end = np.array(coords[:3]), np.array(coords[3:])
    move = plan_line(start, end, order, PATH, AXES, feed)
    if move.length == 0:
        assert move.duration == 0
        return
    t = np.concatenate((move.profile.knots, np.linspace(0, move.duration, 2001)))
    d = move.displacement(t)  # (5, 3, N)
    assert np.allclose(move.start + d[0, :, -1], end, rtol=0, atol=1e-9 * (1 + move.length))
    for r, name in enumerate(DERIVATIVES[:order], start=1):
        path_limit = min(getattr(PATH, name), feed if name == "v" else np.inf)
        assert np.linalg.norm(d[r], axis=0).max() <= path_limit * (1 + 1e-6)
        for i, ax in enumerate(AXES):
            assert np.abs(d[r, i]).max() <= getattr(ax, name) * (1 + 1e-6)


def test_eq_4_1_takes_the_tightest_axis():
    u = np.array([0.6, 0.0, 0.8])
    lim = line_limits(u, PATH, AXES)
    assert lim.v == pytest.approx(min(50, 50 / 0.6, 10 / 0.8))
    assert lim.a == pytest.approx(min(1500, 300 / 0.8))


def _stepper(moves, period=125e-6):
    st_ = Stepper(np.zeros(3), np.array([160.0, 160.0, 160.0]), period, chunk=1000)
    t = 0.0
    for m in moves:
        st_.add(TimedMove(t, m, 0))
        t += m.duration
    return st_


def test_steps_sum_to_the_rounded_end_without_drift():
    pts = [np.zeros(3), np.array([10.00314, -3.3333, 1.0]), np.array([-7.77777, 5.55555, 0.3])]
    moves = [plan_line(a, b, 4, PATH, AXES, 40.0) for a, b in zip(pts, pts[1:])]
    st_ = _stepper(moves)
    total = np.zeros(3, dtype=np.int64)
    while st_.remaining():  # in uneven pieces, as the executor produces them
        _, steps = st_.produce(min(777, st_.remaining()))
        total += steps.sum(axis=1)
    assert total.tolist() == np.rint(pts[-1] * 160).astype(int).tolist()
    assert st_.max_abs[0, 0] <= 50 and st_.path_max[0] <= 40 * (1 + 1e-9)
    assert st_.violations(np.array([a.as_tuple() for a in AXES]).T,
                          np.array(PATH.as_tuple())) == []


def test_quantization_rounds_the_absolute_position():
    pos = np.array([[0.0, 0.004, 0.008, 0.012, 0.0161]] * 3)  # < one step per period
    abs_ = absolute_steps(pos, np.array([160.0] * 3))
    inc = step_increments(abs_, abs_[:, 0])
    assert inc.sum(axis=1).tolist() == (abs_[:, -1] - abs_[:, 0]).tolist()
    assert inc[0].tolist() == [0, 1, 0, 1, 1]


def test_step_overflow_is_an_error_not_a_wrap():
    with pytest.raises(StepOverflow):
        step_increments(np.array([[0, 40000]] * 3), np.zeros(3, dtype=np.int64))


def test_violations_are_reported():
    move = plan_line(np.zeros(3), np.array([30.0, 0, 0]), 4, PATH, AXES, 50.0)
    st_ = _stepper([move])
    st_.produce(st_.remaining())
    tight = np.array([[10.0] * 3, [1500.0] * 3, [5000.0] * 3, [60000.0] * 3])
    v = st_.violations(tight, np.array(PATH.as_tuple()))
    assert v and v[0].startswith("x |v| 50")
