"""Three-piece Hermite trajectories (Hermite thesis ch. 4): H44 and H62, existence."""
from __future__ import annotations

import numpy as np
import pytest

from motion.hermite import H44, H62, HermiteError, extremes, sample, three_piece

# The two maxima that differ from the published last digit, and why: the exact maximum
# of |a| on the travel piece (found to 1e-12 in s) is 213.288 and 90.486; the thesis read
# them off sampled curves (a 10 ms grid gives 213.25 and 90.482).
SAMPLED = {("H44", 5): 0.025, ("H62", 8): 0.01}


@pytest.mark.parametrize("K", list(H44))
def test_h44_three_pieces_against_k(K):
    pieces = three_piece(-200.0, -350.0, (1.0, 1.0, 1.0), K)
    e = extremes(pieces)
    v, a = H44[K]
    assert round(e["v_min"], 2) == v
    assert e["a_max"] == pytest.approx(a, abs=SAMPLED.get(("H44", K), 0.005))
    t, x, vel, acc = sample(pieces)
    assert x[0] == -200.0 and x[-1] == pytest.approx(-350.0, abs=1e-12) and t[-1] == 3.0
    assert abs(vel[0]) < 1e-12 and abs(vel[-1]) < 1e-12  # at rest at both ends
    assert np.all(np.diff(t) >= 0)  # t(s) increases


@pytest.mark.parametrize("K", list(H62))
def test_h62_k_sweep(K):
    e = extremes(three_piece(-100.0, 100.0, (1.0, 2.5, 1.0), K))
    v, a = H62[K]
    assert round(e["v_max"], 2) == pytest.approx(v, abs=1e-9)
    assert e["a_max"] == pytest.approx(a, abs=SAMPLED.get(("H62", K), 0.005))


def test_velocity_and_acceleration_are_continuous_at_the_junctions():
    pieces = three_piece(0.0, 10.0, (0.7, 1.3, 0.9), 4.2)
    for p, q in zip(pieces, pieces[1:]):
        _, x0, v0, a0 = p.state(np.array([1.0]))
        _, x1, v1, a1 = q.state(np.array([0.0]))
        assert x0[0] == pytest.approx(x1[0]) and v0[0] == pytest.approx(v1[0], rel=1e-12)
        assert a0[0] == pytest.approx(a1[0], rel=1e-9)


@pytest.mark.parametrize("K", [2.9, 12.01])
def test_k_outside_its_range_is_refused(K):
    with pytest.raises(HermiteError, match="outside"):
        three_piece(-200.0, -350.0, (1.0, 1.0, 1.0), K)  # K in [3, 12] for equal pieces


def test_the_baselines_4_3_4_and_3_5_3():
    """H61 and H62's 4-3-4 and 3-5-3 rows: read off a 20 ms grid (as the thesis evidently
    did) they match the published values to within one unit of their last digit (H61 to
    the digit); the exact extremes differ from them by at most 0.16 %."""
    from motion.hermite import baseline_rows
    for r in baseline_rows():
        v, a = r["published"]
        assert r["v_20ms"] == pytest.approx(v, abs=0.0101), r
        assert r["a_max_20ms"] == pytest.approx(a, abs=0.0121), r
        assert r["v"] == pytest.approx(v, rel=2e-3) and r["a_max"] == pytest.approx(a, rel=2e-3)


def test_baseline_segments_meet_their_conditions():
    from numpy.polynomial import polynomial as P

    from motion.baselines import segments
    points, times = [-200.0, -250.0, -300.0, -350.0], [1.0, 1.0, 1.0]
    for degrees in ((4, 3, 4), (3, 5, 3)):
        segs = segments(points, times, degrees)
        assert [len(s) - 1 for s in segs] == list(degrees)
        assert P.polyval(0.0, segs[0]) == pytest.approx(-200.0)
        assert P.polyval(1.0, segs[2]) == pytest.approx(-350.0)
        for k in (1, 2):  # at rest at both ends
            assert P.polyval(0.0, P.polyder(segs[0], k)) == pytest.approx(0.0, abs=1e-9)
            assert P.polyval(1.0, P.polyder(segs[2], k)) == pytest.approx(0.0, abs=1e-9)
        for i in (0, 1):  # through the inner points, v and a continuous
            assert P.polyval(1.0, segs[i]) == pytest.approx(points[i + 1])
            assert P.polyval(0.0, segs[i + 1]) == pytest.approx(points[i + 1])
            for k in (1, 2):
                assert P.polyval(1.0, P.polyder(segs[i], k)) == pytest.approx(
                    P.polyval(0.0, P.polyder(segs[i + 1], k)), abs=1e-9)


def test_four_pieces_h62_and_the_h61_timing():
    """PCH-4: H62's row (−100, −90, 0, 90, 100 in 4.5 s: 1.35 s middle pieces) exactly;
    H61's timing (five points evenly over −200…−350, 0.329 s middle pieces: 3.0015 s)
    exactly, its extremes not (docs/results.md: −122.97 / 163.87 against −121.37 / 159.64)."""
    from motion.hermite import four_piece
    pieces = four_piece([-100.0, -90.0, 0.0, 90.0, 100.0], 1.35)
    e = extremes(pieces)
    assert pieces[-1].t1 == pytest.approx(4.5, rel=1e-12)
    assert round(e["v_max"], 2) == 83.33 and round(e["a_max"], 2) == 74.07
    h61 = four_piece([-200.0, -237.5, -275.0, -312.5, -350.0], 0.329)
    assert round(h61[-1].t1, 4) == 3.0015
    for p, q in zip(h61, h61[1:]):  # ẋ and ẍ continuous at every junction
        _, x0, v0, a0 = p.state(np.array([1.0]))
        _, x1, v1, a1 = q.state(np.array([0.0]))
        assert x0[0] == pytest.approx(x1[0]) and v0[0] == pytest.approx(v1[0], rel=1e-12)
        assert a0[0] == pytest.approx(a1[0], rel=1e-9)
    with pytest.raises(HermiteError, match="must be positive"):
        four_piece([0.0, 10.0, 100.0, 110.0, 111.0], 1.0)  # r₁ < 0: no solution
