"""1-D profiles: the thesis's durations, exactness, limits, and 7-segment time-optimality."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from motion.profiles import DERIVATIVES, InfeasibleProfile, Limits, plan_profile
from tests.conftest import snapcnc


def _profile_json(*args: str) -> dict:
    res = snapcnc("profile", *args, "--json")
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


@pytest.mark.parametrize("args, duration", [
    (("--order", "2", "--dx", "15", "--v", "5", "--a", "10"), 3.5),               # F3
    (("--order", "3", "--dx", "15", "--v", "5", "--a", "10", "--j", "100"), 3.6),  # F4
    (("--order", "2", "--dx", "5", "--v", "5", "--a", "10", "--j", "50", "--d", "250"), 1.5),
    (("--order", "3", "--dx", "5", "--v", "5", "--a", "10", "--j", "50", "--d", "250"), 1.7),
    (("--order", "4", "--dx", "5", "--v", "5", "--a", "10", "--j", "50", "--d", "250"), 1.9),
])
def test_cli_profile_durations_match_the_thesis(args, duration):
    out = _profile_json(*args)
    assert out["duration"] == pytest.approx(duration, rel=1e-12)


def test_cli_profile_samples_are_exact_evaluations():
    out = _profile_json("--order", "4", "--dx", "5", "--v", "5", "--a", "10", "--j", "50",
                        "--d", "250", "--samples", "11")
    s = out["samples"]
    assert len(s["t"]) == 11 and s["t"][-1] == pytest.approx(1.9, rel=1e-12)
    p = plan_profile(4, 5, Limits(5, 10, 50, 250))
    ref = p.evaluate(np.array(s["t"]))
    for i, k in enumerate(("x", "v", "a", "j", "snap")):
        assert np.allclose(s[k], ref[i], rtol=0, atol=1e-12 * max(1, np.abs(ref[i]).max()))
    assert s["x"][0] == 0 and s["x"][-1] == pytest.approx(5, rel=1e-12)


def test_cli_profile_rejects_missing_limit():
    res = snapcnc("profile", "--order", "4", "--dx", "5", "--v", "5", "--a", "10")
    assert res.returncode == 2 and "finite j limit" in res.stderr


decades = st.floats(min_value=-3.0, max_value=3.0)  # limits span six decades


def _limits(v, a, j, d) -> Limits:
    return Limits(10.0 ** v, 10.0 ** a, 10.0 ** j, 10.0 ** d)


def _check_profile(order: int, dx: float, lim: Limits) -> None:
    p = plan_profile(order, dx, lim)
    t = np.concatenate((p.knots, np.linspace(0, p.duration, 4001)))
    e = p.evaluate(t)
    end = p.evaluate(np.array([p.duration]))[:, 0]
    scale = [abs(dx), lim.v, lim.a, lim.j, lim.d]
    assert abs(end[0] - dx) <= 1e-9 * abs(dx)
    start = p.evaluate(np.array([0.0]))[:, 0]
    for r in range(1, order):  # at rest at both ends (v, a, j below the top order)
        assert abs(start[r]) <= 1e-12 * scale[r]
        assert abs(end[r]) <= 1e-9 * scale[r]
    for r, name in enumerate(DERIVATIVES[:order], start=1):
        assert np.abs(e[r]).max() <= getattr(lim, name) * (1 + 1e-6), name
    assert np.all(np.diff(e[0][np.argsort(t)]) * math.copysign(1, dx) >= -1e-12 * abs(dx))


@settings(max_examples=300, deadline=None)
@given(order=st.sampled_from([2, 3, 4]), dx=st.floats(-3.0, 3.0), sign=st.sampled_from([1, -1]),
       v=decades, a=decades, j=decades, d=decades)
def test_property_profiles_end_at_dx_at_rest_within_limits(order, dx, sign, v, a, j, d):
    _check_profile(order, sign * 10.0 ** dx, _limits(v, a, j, d))


def _ruckig_duration(dx: float, lim: Limits) -> float:
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    otg, inp, traj = Ruckig(1), InputParameter(1), Trajectory(1)
    inp.current_position, inp.target_position = [0.0], [dx]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim.v], [lim.a], [lim.j]
    assert otg.calculate(inp, traj) == Result.Working
    return traj.duration


@settings(max_examples=300, deadline=None)
@given(dx=st.floats(-3.0, 3.0), v=decades, a=decades, j=decades)
def test_property_seven_segments_are_time_optimal(dx, v, a, j):
    """Against Ruckig, an independent time-optimal generator used only by this test."""
    lim = _limits(v, a, j, 0.0)
    dist = 10.0 ** dx
    try:
        reference = _ruckig_duration(dist, lim)
    except Exception:  # Ruckig's own numerical range; not a verdict on ours
        assume(False)
    assert plan_profile(3, dist, lim).duration == pytest.approx(reference, rel=1e-7)


def test_trapezoid_is_time_optimal_bang_bang():
    """Order 2 is the classic bang-coast-bang: compare with the closed form."""
    for dx, v, a in [(15, 5, 10), (0.1, 5, 10), (1e3, 1e-2, 1e3)]:
        t_a = min(math.sqrt(dx / a), v / a)
        assert plan_profile(2, dx, Limits(v, a)).duration == pytest.approx(
            2 * t_a + (dx - a * t_a**2) / (a * t_a), rel=1e-12)


def test_long_cruise_does_not_drift():
    """Re-anchoring at cruise: a 10 m move at 1 mm/s ends at 10 m to rounding."""
    p = plan_profile(4, 1e4, Limits(1.0, 1500, 5000, 60000))
    end = p.evaluate(np.array([p.duration]))[:, 0]
    assert abs(end[0] - 1e4) <= 1e-9 * 1e4 and abs(end[1]) < 1e-12


def test_negative_and_zero_moves():
    lim = Limits(5, 10, 50, 250)
    p, q = plan_profile(4, 5, lim), plan_profile(4, -5, lim)
    t = np.linspace(0, p.duration, 101)
    assert np.allclose(q.evaluate(t), -p.evaluate(t), rtol=0, atol=1e-12)
    z = plan_profile(4, 0.0, lim)
    assert z.duration == 0 and np.all(z.evaluate(np.array([0.0, 1.0])) == 0)


@pytest.mark.parametrize("order, lim", [(2, Limits(0, 1)), (3, Limits(1, -1, 1)),
                                        (4, Limits(1, 1, 1, math.nan)), (5, Limits(1, 1))])
def test_bad_limits_are_errors(order, lim):
    with pytest.raises(InfeasibleProfile):
        plan_profile(order, 1.0, lim)


def test_snap_profile_uses_the_corrected_equations():
    """Erratum 5 (eq. 3.14) and erratum 6 (eq. 3.15): the printed forms break the limits."""
    lim = Limits(5, 10, 50, 250)
    p = plan_profile(4, 5, lim)
    peak_v = np.abs(p.evaluate(np.linspace(0, p.duration, 20001))[1]).max()
    assert peak_v == pytest.approx(5, rel=1e-9)  # capped at v̄, not overshooting
    # t_j from the cubic (t_j + t_d)(t_j + 2 t_d)^2 = dx/(2 d t_d) when only snap/jerk bind
    q = plan_profile(4, 5.0, Limits(1e3, 1e3, 50, 250))
    t_d, t_j = q.periods["t_d"], q.periods["t_j"]
    assert t_d == pytest.approx(0.2) and t_j > 0
    assert (t_j + t_d) * (t_j + 2 * t_d) ** 2 == pytest.approx(5.0 / (2 * 250 * t_d),
                                                               rel=1e-12)


@pytest.mark.parametrize("order, low, high", [(4, 3.5, 4.5), (3, 8.5, 9.5), (2, 50.0, 1e9)])
def test_f6_acceleration_spectrum_thresholds(order, low, high):
    """F6: the F5 profiles at 1 kHz drop under 0.05 mm/s² beyond ≈4 Hz (snap), 8.9 Hz
    (jerk) and beyond 50 Hz (trapezoid); measured values are in docs/results.md."""
    from motion.spectrum import amplitude_spectrum, threshold_frequency
    p = plan_profile(order, 5, Limits(5, 10, 50, 250))
    t = np.arange(int(np.floor(p.duration * 1000 + 1e-9)) + 1) / 1000
    freqs, amps = amplitude_spectrum(p.evaluate(t)[2], 1000.0)
    f = threshold_frequency(freqs, amps, 0.05)
    assert low <= f["crossing"] <= high
    assert np.all(amps[freqs >= f["first_below"]] < 0.05)
    assert amps[freqs == f["last_above"]][0] >= 0.05


def test_spectrum_command_matches_the_module():
    res = snapcnc("spectrum", "--order", "3", "--dx", "5", "--v", "5", "--a", "10", "--j", "50",
                  "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)["axes"]["x"]
    assert 8.5 <= out["crossing"] <= 9.5 and out["first_below"] > out["last_above"]
