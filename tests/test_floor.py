"""Blending is never slower than exact stops (planning.blend_floor), whatever blend runs:
on random programs, short and long, under every profile order; where a chunk runs as
exact stops instead, the executed motion still holds every limit and the path."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.lookahead import circle_720, random_chain
from planning.pathcheck import SPACING, path_deviation, programmed_points
from planning.stream import PlanStream, plan_program
from protocol.config import parse_machine
from tests.conftest import EXAMPLES
from tests.test_lookahead import ORDERS, _executed, _limits_held

CFG = parse_machine()
BLENDS = ("lookahead", "superposition", "polynomial")


def _planned(text: str, profile: str, blend: str) -> PlanStream:
    stream = PlanStream(text, CFG, profile=profile, blend=blend)
    for _ in stream:
        pass
    return stream


def _programs() -> list[str]:
    rng = np.random.default_rng(20261224)
    return [random_chain(rng) for _ in range(10)] + \
        [random_chain(rng, (60, 160)) for _ in range(4)]


@pytest.mark.parametrize("profile", list(ORDERS))
def test_no_blend_is_slower_than_exact_stops_on_random_programs(profile):
    switched = 0
    for text in _programs():
        exact = _planned(text, profile, "none").cycle_time
        for blend in BLENDS:
            stream = _planned(text, profile, blend)
            assert stream.cycle_time <= exact * (1 + 1e-9), (blend, profile, text)
            switched += getattr(stream.blender, "chunks_exact", 0)
    # the floor did run some chunks as exact stops (this test checks that path too)
    assert switched > 0


def _sharp_long_program() -> str:
    rng = np.random.default_rng(5)
    return next(t for t in (random_chain(rng, (60, 160)) for _ in range(20)) if "P0.005" in t)


@pytest.mark.parametrize("blend, program, tolerance", [
    ("lookahead", "sharp", 0.005), ("superposition", "sharp", 0.005),
    ("polynomial", "move3d.ngc", 0.1)])
def test_a_chunk_run_as_exact_stops_holds_the_limits_and_the_path(blend, program, tolerance):
    """Programs where the floor runs chunks as exact stops between blended ones (a long
    one of sharp corners at P0.005, for the look-ahead past its short groups; move3d.ngc,
    whose polynomial blends under jerk are slower than its exact stops): the executed motion, sampled at the control period,
    within every limit and the tolerance, at rest on the end."""
    text = _sharp_long_program() if program == "sharp" else (EXAMPLES / program).read_text()
    switched = 0
    for profile, order in ORDERS.items():
        stream = _planned(text, profile, blend)
        if not stream.blender.chunks_exact:
            continue
        switched += 1
        plan = plan_program(text, CFG, profile, blend=blend)
        assert plan.cycle_time == pytest.approx(stream.cycle_time, rel=1e-12)
        t, state = _executed(plan)
        assert not _limits_held(state, order), (profile, _limits_held(state, order))
        dev = path_deviation(programmed_points(text), state[0].T).max()
        assert dev <= tolerance + SPACING, (profile, dev)
        end = plan.trajectory().position_at(plan.cycle_time)
        assert np.abs(end - plan.moves[-1].move.end).max() < 1e-9  # at rest on the end
    assert switched, "no chunk ran as exact stops: the program does not test the floor"


@pytest.mark.parametrize("blend", ["lookahead", "superposition"])
def test_where_blending_pays_nothing_runs_as_exact_stops(blend):
    stream = _planned(circle_720(), "trapezoid", blend)
    assert stream.blender.chunks_exact == 0
    assert stream.cycle_time < _planned(circle_720(), "trapezoid", "none").cycle_time
