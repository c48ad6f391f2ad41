"""The jog re-plan (motion.jog) on its own: from any state of a jog under way to a new
target or to rest — limits held at every control period (per axis and on the path), the
motion continuous through the re-plan, the end exact, the travel kept, and a re-targeted
jog that keeps moving where it can."""
from __future__ import annotations

import math

import numpy as np
import pytest

from motion.jog import (JogLimits, Warped, clip_to_travel, evaluate_pieces, redirect,
                        travel_end)
from motion.moves import plan_line
from motion.profiles import Limits
from motion.timescale import excess
from motion.trajectory import TimedMove, Trajectory

PERIOD = 125e-6
AX = Limits(50.0, 1500.0, 5000.0, 60000.0)
TRAVEL = [(-150.0, 150.0), (-150.0, 150.0), (-50.0, 50.0)]
LIM = JogLimits("snap", Limits(50.0, 1500.0, 5000.0, 60000.0), [AX] * 3, PERIOD, TRAVEL)


def _run(first, t_c, target, speed=50.0, lim=LIM):
    """Jog to ``first``, re-plan at ``t_c`` to ``target``: the motion sampled at every
    period through a Trajectory, as the executor does (replace, evaluate forward)."""
    line = plan_line(np.zeros(3), np.asarray(first, float), lim.order, lim.path, lim.axes,
                     speed)
    traj = Trajectory(np.zeros(3))
    traj.append(TimedMove(0.0, line))
    k_c = int(round(t_c / PERIOD))
    while (new := redirect(list(traj.active), traj.position_at(k_c * PERIOD), k_c * PERIOD,
                           target, speed, lim)) is None:
        k_c += 1  # no stop fits from there (a limit fully used): a period later
    before = traj.evaluate(np.arange(k_c) * PERIOD) if k_c else np.zeros((5, 3, 0))
    here = traj.position_at(k_c * PERIOD)
    traj.replace(k_c * PERIOD, here, new)
    end = max([k_c * PERIOD] + [p.t1 for p in new])
    after = traj.evaluate(np.arange(k_c, int(np.ceil(end / PERIOD)) + 2) * PERIOD)
    return np.concatenate((before, after), axis=2), new


def _check(X, end, lim=LIM):
    assert excess(X, lim.axis_array, lim.path_array, 4) <= 1 + 1e-5
    np.testing.assert_allclose(X[0][:, -1], end, rtol=0, atol=1e-9)
    assert np.abs(X[1:, :, -1]).max() < 1e-9  # at rest at the end
    # continuous through the re-plan: x, v, a, j change per period by no more than the
    # next derivative's limit allows (snap itself is piecewise constant)
    for k, q in enumerate((AX.v, AX.a, AX.j, AX.d)):
        assert np.abs(np.diff(X[k], axis=1)).max() <= q * PERIOD * (1 + 1e-6)
    lo, hi = np.array(TRAVEL).T
    assert (X[0] >= lo[:, None] - 1e-9).all() and (X[0] <= hi[:, None] + 1e-9).all()


@pytest.mark.parametrize("t_c", [0.0, 0.1, 0.25, 1.0, 2.1])
@pytest.mark.parametrize("target", [[140, 0, 0], [20, 0, 0], [60, 40, 0], [0, 30, 10],
                                    [100, 0, 0], None])
def test_any_replan_keeps_the_limits_and_ends_exactly(t_c, target):
    X, new = _run([100, 0, 0], t_c, None if target is None else np.array(target, float))
    if target is None:  # to rest along the line, before its end
        assert X[0][1:, -1].tolist() == [0.0, 0.0] and X[0][0, -1] <= 100 + 1e-9
        end = X[0][:, -1]
    else:
        end = target
    _check(X, end)


def test_a_jog_further_on_takes_over_the_deceleration_at_full_speed():
    X, new = _run([100, 0, 0], 1.0, np.array([140.0, 0, 0]))
    speed = np.linalg.norm(X[1], axis=0)
    t = np.arange(X.shape[2]) * PERIOD
    cruise = (t > 0.3) & (t < new[-1].t1 - 0.3)
    np.testing.assert_allclose(speed[cruise], 50.0, rtol=1e-9)  # never slowed down
    _check(X, [140, 0, 0])


def test_a_turn_keeps_moving_and_a_reversal_passes_zero_once():
    X, _ = _run([100, 0, 0], 1.0, np.array([60.0, 40, 0]))
    speed = np.linalg.norm(X[1], axis=0)
    t = np.arange(X.shape[2]) * PERIOD
    mid = (t > 0.3) & (t < t[-1] - 0.3)
    assert speed[mid].min() > 0.25 * 50
    X, _ = _run([100, 0, 0], 1.0, np.array([20.0, 0, 0]))
    vx = X[1][0]
    assert np.count_nonzero(np.diff(np.sign(vx[np.abs(vx) > 1e-6])) != 0) == 1


def test_a_replan_ahead_of_production_leaves_the_periods_before_it_unchanged():
    line = plan_line(np.zeros(3), np.array([100.0, 0, 0]), "snap", LIM.path, LIM.axes, 50)
    old = [TimedMove(0.0, line)]
    t = 1.0
    new = redirect(old, evaluate_pieces(old, np.array([t]), 1)[0, :, 0], t, None, 50, LIM)
    assert isinstance(new[0].move, Warped)
    grid = np.arange(0.5, t, PERIOD)
    here = evaluate_pieces(old, np.array([t]), 1)[0, :, 0]
    a = evaluate_pieces(old, grid)
    b = evaluate_pieces(new, grid)
    b[0] += (here - evaluate_pieces(new, np.array([t]), 1)[0, :, 0])[:, None]
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-9)


def test_where_a_jog_goes():
    np.testing.assert_allclose(travel_end(np.array([10.0, 0, 0]), np.array([1.0, 1, 0]),
                                          TRAVEL), [150, 140, 0])
    np.testing.assert_allclose(travel_end(np.zeros(3), np.array([0, 0, -1.0]), TRAVEL),
                               [0, 0, -50])
    p, clipped = clip_to_travel(np.array([10.0, 200, -60]), TRAVEL)
    assert p.tolist() == [10, 150, -50] and clipped == "y, z"
    assert clip_to_travel(np.array([1.0, 2, 3]), None) == (pytest.approx([1, 2, 3]), None)


def test_a_jog_rewound_into_its_replans_produces_what_it_produced():
    """The executor's jog cut: production rewound to a period before and after a re-plan
    (the JogPath's versions, swapped in at their times) re-makes the same step counts,
    and the motion after the re-plan's time is the new plan's."""
    from services.executor.jogging import Jogger
    from services.executor.jogpath import JogPath, JogState
    from execution.stepper import Stepper

    class Job:  # the fields Jogger.swap uses
        def __init__(self, stepper):
            self.stepper, self.jog = stepper, JogState(path)

    line = plan_line(np.zeros(3), np.array([60.0, 0.0, 0.0]), LIM.order, LIM.path,
                     LIM.axes, 50.0)
    first = TimedMove(0.0, line)
    path = JogPath(np.zeros(3), first)
    t_r = 4000 * PERIOD
    here = path.trajectory_from(t_r).position_at(t_r)
    new = redirect([first], here, t_r, np.array([20.0, 30.0, 0.0]), 50.0, LIM)
    path.add(t_r, here, new)
    assert path.last_time == t_r and len(path.after(0.0, 1.0)) == 1

    def produce(rewind_to=None, total=12000):
        st = Stepper(np.zeros(3), np.array([160.0] * 3), PERIOD, chunk=1000)
        st.add(first)
        job = Job(st)
        job.jog.swaps = path.after(0.0, math.inf)
        out = []
        while st.next_period < total:
            Jogger.swap(job)
            limit = job.jog.swaps[0][0] if job.jog.swaps else math.inf
            n = min(st.count_until(limit, 700) if job.jog.swaps else 700,
                    total - st.next_period)
            out.append(st.produce(n)[1])
            if rewind_to is not None and st.next_period > rewind_to + 2000:
                st.rewind(rewind_to, path.trajectory_from)
                job.jog.swaps = path.after(rewind_to * PERIOD, math.inf)
                del out[:]
                out.append(np.zeros((3, 0), dtype=np.int16))
                rewind_to = None
        return np.concatenate(out, axis=1)

    whole = produce()
    assert whole.shape[1] == 12000
    for k in (2500, 4000, 6000):  # before, at and after the re-plan's time
        again = produce(rewind_to=k)
        assert np.array_equal(again, whole[:, k:]), k
    # past the re-plan's time the motion turned towards the new target
    assert np.abs(whole[1, 4000:]).sum() > 0 and not whole[1, :4000].any()


def test_a_stop_at_the_time_a_jog_began_from_rest_stops_it():
    """A 1 mm step, then a continuous jog re-planned from rest at t, then a stop re-planned
    at that same t (the executor plans a re-plan no earlier than the last one): no ramp
    fits from t (the new line's snap is at its limit there), and the stop kept the line —
    the axis ran on to the end of its travel (the UI's jog that followed the key, 2 runs
    in 20).  The line not begun by t is dropped: at rest from t on."""
    step = plan_line(np.zeros(3), np.array([1.0, 0, 0]), "snap", LIM.path, LIM.axes, 20.0)
    t = 0.684
    here = np.array([1.0, 0.0, 0.0])
    run = redirect([TimedMove(0.0, step)], here, t, np.array([150.0, 0, 0]), 20.0, LIM)
    assert max(p.t1 for p in run) > 5.0  # the continuous jog, to the travel's end
    stop = redirect(run, here, t, None, 20.0, LIM)
    assert [p.t0 for p in stop] == [0.0]  # the step alone: it ended at 0.30 s, at rest
    later = evaluate_pieces(stop, np.array([t, t + 0.5, t + 5.0]), 2)
    assert np.allclose(later[0], here[:, None], atol=1e-12) and not later[1].any()


def test_a_stop_that_no_ramp_fits_mid_move_is_none_to_be_planned_later():
    """Under way at t where no ramp to rest fits: no stop from t (None), never the move
    left to run out to its end."""
    line = plan_line(np.zeros(3), np.array([100.0, 0, 0]), "snap", LIM.path, LIM.axes, 50)
    old = [TimedMove(0.0, line)]
    seen = set()
    for t in np.linspace(0.001, 0.5, 40):  # the acceleration (none fits), then cruise
        here = evaluate_pieces(old, np.array([t]), 1)[0, :, 0]
        new = redirect(old, here, float(t), None, 50, LIM)
        assert new is None or isinstance(new[0].move, Warped)
        seen.add(new is None)
        if new is not None:
            v = evaluate_pieces(new, np.array([max(p.t1 for p in new) - 1e-9]), 2)[1]
            assert np.abs(v).max() < 1e-6  # at rest at its end, on the path
    assert seen == {True, False}  # both happen
