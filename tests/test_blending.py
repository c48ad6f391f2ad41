"""Corner blending by superposition: tolerance, limits on the summed motion, exact end,
cycle time monotone in the tolerance — on random polylines and line/arc chains."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.arcs import plan_arc
from motion.moves import plan_line
from motion.profiles import DERIVATIVES, Limits
from motion.profiles import top_share
from planning.blend_superposition import SEARCH_RESOLUTION, SuperpositionBlender
from planning.blend_superposition import blend

TABLE2 = Limits(50, 1500, 5000, 60000)


def _rotate(v, angle, axis):
    axis = axis / np.linalg.norm(axis)
    return (v * math.cos(angle) + np.cross(axis, v) * math.sin(angle)
            + axis * (axis @ v) * (1 - math.cos(angle)))


def _chain(spec, order, path, axes, feed):
    """Moves from (length, turn angle, arc?) tuples; each corner turns by the angle."""
    pos, d = np.zeros(3), np.array([1.0, 0.0, 0.0])
    half_path, half_axes = top_share(path, order, 0.5), [top_share(a, order, 0.5) for a in axes]
    moves, corners = [], []
    for i, (length, turn, arc) in enumerate(spec):
        if i:
            d = _rotate(d, math.radians(turn), np.array([0.3, -0.2, 1.0]))
            corners.append(pos.copy())
        if arc:
            n = np.cross(d, [0.1, 0.7, 0.2])
            n /= np.linalg.norm(n)
            r = length / 2
            center = pos + r * np.cross(n, d)
            sweep = 1.5
            u = (pos - center) / r
            w = np.cross(n, u)
            end = center + r * (math.cos(sweep) * u + math.sin(sweep) * w)
            m = plan_arc(pos, center, n, sweep, end, order, half_path, half_axes, feed)
            d = -math.sin(sweep) * u + math.cos(sweep) * w
        else:
            end = pos + d * length
            m = plan_line(pos, end, order, half_path, half_axes, feed)
        moves.append(m)
        pos = end
    return moves, corners, pos


def _place(moves, tolerance, path, axes):
    b = SuperpositionBlender(path, axes)
    placed = []
    for m in moves:
        placed += b.add(m, m.profile.order, tolerance)
    placed += b.flush()
    return placed, b


def _evaluate(placed, t, nderiv=5):
    out = np.zeros((nderiv, 3, len(t)))
    out[0] += placed[0].move.start[:, None]
    for p in placed:
        out += p.move.displacement(t - p.t0, nderiv)
    return out


def _closest(placed, point, t0, t1):
    """The blended path's closest approach to ``point`` over [t0, t1]: dense samples, then
    a fine window around the nearest (near a 1° corner the distance is V-shaped in time)."""
    t = np.linspace(t0, t1, 4000)
    d = np.linalg.norm(_evaluate(placed, t, 1)[0] - point[:, None], axis=0)
    i = int(np.argmin(d))
    fine = np.linspace(t[max(i - 1, 0)], t[min(i + 1, len(t) - 1)], 4001)
    return float(np.linalg.norm(_evaluate(placed, fine, 1)[0] - point[:, None], axis=0).min())


def assert_within_limits_and_ends(s, order, path, axes, final, end) -> None:
    """Sampled motion ``s`` (5, 3, N) within 1e-6 of every path and axis limit up to the
    profiles' order, and the program's ``final`` point exactly at its ``end``."""
    for k, name in enumerate(DERIVATIVES[:order], start=1):
        assert np.linalg.norm(s[k], axis=0).max() <= getattr(path, name) * (1 + 1e-6), name
        for i in range(3):
            assert np.abs(s[k, i]).max() <= getattr(axes[i], name) * (1 + 1e-6), (name, i)
    assert np.abs(final - end).max() <= 1e-9 * max(1.0, np.abs(end).max())


spec = st.lists(st.tuples(st.floats(-2, 2).map(lambda e: 10.0 ** e), st.floats(1, 179),
                          st.booleans()), min_size=2, max_size=5)
scale = st.floats(-0.5, 0.5).map(lambda e: 10.0 ** e)


@settings(max_examples=120, deadline=None)
@given(spec=spec, order=st.sampled_from([2, 3, 4]), tol=st.floats(-3, 0).map(lambda e: 10 ** e),
       scales=st.tuples(scale, scale, scale, scale), axis_f=st.tuples(scale, scale, scale),
       feed=st.floats(1, 60), arcs=st.booleans())
def test_property_blends_hold_tolerance_and_limits(spec, order, tol, scales, axis_f, feed, arcs):
    spec = [(length, turn, arc and arcs) for length, turn, arc in spec]
    path = Limits(*(q * s for q, s in zip(TABLE2.as_tuple(), scales)))
    axes = [Limits(*(q * f for q in path.as_tuple())) for f in axis_f]
    moves, corners, end = _chain(spec, order, path, axes, feed)
    placed, blender = _place(moves, tol, path, axes)
    total = blender.clock
    t = np.sort(np.concatenate([np.linspace(0, total, 20000)] +
                               [p.t0 + p.move.profile.knots for p in placed]))
    s = _evaluate(placed, t)
    assert_within_limits_and_ends(s, order, path, axes,
                                  _evaluate(placed, np.array([total]), 1)[0, :, 0], end)
    for c, corner, nxt in zip(blender.corners, corners, placed[1:]):
        if c.overlap == 0:
            continue
        dev = _closest(placed, corner, nxt.t0, nxt.t0 + c.overlap)
        assert dev <= tol * (1 + 1e-6)
        if c.bound == "tolerance":
            assert dev >= 0.9 * tol
    # a larger tolerance never makes the program slower, to within the overlap search's
    # resolution at each corner (where a limit, not ε, sets the overlap)
    _, wider = _place(moves, tol * 2, path, axes)
    resolution = sum(c.window for c in wider.corners) * SEARCH_RESOLUTION
    assert wider.clock <= total * (1 + 1e-12) + resolution


def test_exact_stop_when_the_tolerance_is_zero():
    a = plan_line(np.zeros(3), np.array([10.0, 0, 0]), 4, TABLE2, [TABLE2] * 3, 30)
    b = plan_line(np.array([10.0, 0, 0]), np.array([10.0, 10, 0]), 4, TABLE2, [TABLE2] * 3, 30)
    r = blend(a, b, 0.0, TABLE2, [TABLE2] * 3, 4)
    assert r.overlap == 0 and r.bound == "exact stop"


def test_f10_search_reduces_by_deviation_then_limits():
    """F10's behaviour: the deviation sets the first overlap, the limits then reduce it in
    turn, each reduction meeting its constraint (ε 0.5, v̄ 30, ā 100, j̄ 1200)."""
    lim = Limits(30, 100, 1200, 60000)
    half = top_share(lim, 4, 0.5)
    a = plan_line(np.zeros(3), np.array([20.0, 0, 0]), 4, half, [half] * 3, 30)
    b = plan_line(np.array([20.0, 0, 0]), np.array([20.0, 20, 0]), 4, half, [half] * 3, 30)
    r = blend(a, b, 0.5, lim, [lim] * 3, 4)
    names = [name for name, _ in r.trace]
    taus = [tau for _, tau in r.trace]
    assert names[0] == "deviation" and len(names) >= 3
    assert all(x > y for x, y in zip(taus, taus[1:]))  # successive reductions
    assert taus[-1] == r.overlap > 0 and r.deviation <= 0.5


def test_t1_behaviour_on_the_example_program():
    """T1's trends on examples/blend.ngc (v̄ 10, ā 50, j̄ 1000, d̄ 5000): the lowest
    corner speed rises and the cycle time falls with ε; no corner deviates beyond ε."""
    from benchmarks.blending import table1
    rows = table1()["rows"]
    assert rows[0]["min_corner_speed"] == 0 and rows[0]["max_deviation"] == 0
    for prev, row in zip(rows, rows[1:]):
        assert row["cycle_time"] < prev["cycle_time"]
        assert row["min_corner_speed"] >= prev["min_corner_speed"]
        assert row["max_deviation"] <= row["tolerance"] * (1 + 1e-6)
        assert row["max_deviation"] >= 0.9 * row["tolerance"]
