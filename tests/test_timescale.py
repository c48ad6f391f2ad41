"""The path clock (motion.timescale) and the state table (execution.states),
directly: exact composition, continuity, ramps fitted to the limits, refusals."""
from __future__ import annotations

import numpy as np
import pytest

from motion.moves import plan_line
from motion.profiles import Limits
from motion.timescale import PathClock, Segment, allowed_rate, compose, excess, fit_ramp
from motion.trajectory import TimedMove, Trajectory
from protocol.errors import ProtocolError
from execution import states

L = Limits(50.0, 1500.0, 5000.0, 60000.0)
AX = np.array([L.as_tuple()] * 3).T
PATH = np.array(L.as_tuple())
T_S = 125e-6


def _line(length=100.0, feed=50.0):
    m = plan_line(np.zeros(3), np.array([length, 0.3 * length, 0.0]), 4, L, [L] * 3, feed)
    return m, (lambda tau: _traj(m).evaluate(tau))


def _traj(m):
    tr = Trajectory(np.zeros(3))
    tr.append(TimedMove(0.0, m))
    return tr


def test_composed_derivatives_are_the_time_derivatives():
    """Each composed derivative against central differences of the one below it, along a
    hold ramp over a move's cruise and deceleration."""
    m, ev = _line()
    seg = Segment(1.2, 1.2, 1.0, 0.0, 0.6)
    t = np.linspace(1.2, 2.0, 16001)
    d = seg.at(t)
    s = compose(ev(d[0]), d)
    h = t[1] - t[0]
    for k in range(1, 5):
        num = np.gradient(s[k - 1], h, axis=1)[:, 4:-4]
        assert np.abs(num - s[k][:, 4:-4]).max() <= 1e-6 * np.abs(s[k]).max() + 1e-9


def test_a_ramp_is_smooth_and_reaches_its_rate_and_path_time():
    seg = Segment(0.5, 2.0, 1.0, 0.25, 0.4)
    d = seg.at(np.array([0.5, 0.9, 1.5]))
    assert d[1].tolist() == [1.0, 0.25, 0.25] and not d[2:, [0, 2]].any()
    assert seg.tau_end() == pytest.approx(2.0 + 0.4 * (1.0 + 0.25) / 2, rel=1e-15)
    assert d[0, 2] == pytest.approx(seg.tau_end() + 0.25 * 0.6, rel=1e-15)
    clock = PathClock()
    clock.change(1.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="a ramp is running"):
        clock.change(1.2, 1.0, 0.5)
    clock.change(2.0, 1.0, 0.5)
    t = np.linspace(0, 3, 30001)
    d = clock.at(t)
    assert np.diff(d[0]).min() >= -1e-14 and np.abs(np.diff(d[1])).max() < 1e-3
    clock.freeze(2.2)
    assert clock.at(np.array([2.2, 5.0]))[0].tolist() == [d[0][22000]] * 2


@pytest.mark.parametrize("start,r0,r1", [(1.0, 1.0, 0.0), (1.0, 1.0, 0.5), (1.5, 0.5, 1.0)])
def test_fitted_ramps_keep_every_limit_when_sampled_densely(start, r0, r1):
    """The fitted ramp (checked at every T_s) holds at 1 µs samples too (1e-6 slack)."""
    m, ev = _line()
    T = fit_ramp(ev, start, start, r0, r1, T_S, AX, PATH, 4)
    assert T is not None and 0.02 <= T < 2
    t = np.linspace(start, start + T, 400001)
    d = Segment(start, start, r0, r1, T).at(t)
    assert excess(compose(ev(d[0]), d), AX, PATH, 4) <= 1 + 1e-6
    shorter = 0.8 * T  # the ladder's previous rung does not
    if shorter >= 0.02:
        t = start + T_S * np.arange(int(shorter / T_S) + 1)
        d = Segment(start, start, r0, r1, shorter).at(t)
        assert excess(compose(ev(d[0]), d), AX, PATH, 4) > 1


def test_a_ramp_needing_path_beyond_what_is_known_is_not_taken():
    m, ev = _line()
    assert fit_ramp(ev, 1.0, 1.0, 1.0, 0.0, T_S, AX, PATH, 4, known_until=1.01) is None


def test_the_allowed_rate_scales_each_derivative_by_its_power():
    m, ev = _line(100.0, 10.0)  # cruising at 10 mm/s: v allows 5×
    t = np.linspace(3.0, 5.0, 2001)
    d = np.zeros((5, t.size))
    d[0], d[1] = t, 1.0
    assert allowed_rate(compose(ev(t), d), AX, PATH, 4) == pytest.approx(5.0, rel=1e-9)


def test_every_command_in_every_state_is_allowed_or_refused_naming_the_state():
    for command, allowed in states.ALLOWED.items():
        for state in states.STATES:
            if state in allowed:
                states.check(command, state)
            else:
                with pytest.raises(ProtocolError) as exc:
                    states.check(command, state)
                assert exc.value.code == "refused" and exc.value.where["state"] == state
                assert state.upper() in exc.value.message
    assert {r["command"] for r in states.table()} == set(states.ALLOWED)


def test_a_rewound_stepper_produces_exactly_what_it_produced_before():
    """The executor's cut: production rewound to a period re-makes the same step counts
    (from its log of absolute steps, the rebuilt trajectory and the clock)."""
    from execution.stepper import Stepper
    from motion.trajectory import TimedMove, Trajectory
    a = plan_line(np.zeros(3), np.array([30.0, 10.0, 0.0]), 4, L, [L] * 3, 50.0)
    b = plan_line(a.end, np.array([0.0, 25.0, 0.0]), 4, L, [L] * 3, 50.0)
    pieces = [TimedMove(0.0, a), TimedMove(a.duration, b)]
    st = Stepper(np.zeros(3), np.array([160.0] * 3), T_S, chunk=1000)
    for p in pieces:
        st.add(p)
    st.clock.change(0.3, 0.5, 0.2)
    _, first = st.produce(9000)

    def rebuild(tau: float) -> Trajectory:
        return Trajectory.from_pieces(np.zeros(3), pieces, tau)

    st.rewind(6123, rebuild)
    assert st.next_period == 6123
    _, again = st.produce(2877)
    assert np.array_equal(again, first[:, 6123:])
    st.rewind(9000 - 1, rebuild)  # and the ramp is applied after a rewind
    st.clock.change(st.next_period * T_S, 0.0, 0.3)
    _, rest = st.produce(int(0.4 / T_S))
    assert not rest[:, -100:].any()  # stands still at the end of the ramp


def test_the_ring_truncates_its_newest_entries_only():
    from hardware_sim.ring import StepRing
    from protocol import frames
    ring = StepRing(16)
    ring.write(frames.motion_entries(np.ones((3, 10), dtype=np.int16)))
    ring.take(2)
    ring.release(2)
    ring.take(1)  # one executing
    assert ring.truncate(3) == 5 and ring.ready == 3
    assert ring.truncate(0) == 2 and ring.ready == 1  # never the executing entry
    ring.write(frames.motion_entries(np.ones((3, 15), dtype=np.int16)))
    assert ring.ready == 16 and ring.free == 0
