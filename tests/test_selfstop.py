"""The coprocessor's own stop (hardware_sim.selfstop): what it holds, slowed to rest on
the same path, within the limits the machine checks every frame against."""
from __future__ import annotations

import numpy as np
import pytest

from hardware_sim.guard import frame_violation
from hardware_sim.selfstop import motion_held, ramp_to_rest
from protocol import frames
from protocol.config import parse_machine

CFG = parse_machine()
SPM = np.array([a.steps_per_mm for a in CFG.axes])
V = np.array([a.velocity for a in CFG.axes])
A = np.array([a.acceleration for a in CFG.axes])
T = CFG.control_period


def _path(v_mm_s: np.ndarray, n: int) -> np.ndarray:
    """Steps per period (n, 3) of a line at v (mm/s per axis), rounded as the executor
    rounds positions."""
    pos = np.rint(np.outer(np.arange(n + 1) * T, v_mm_s) * SPM)
    return np.diff(pos, axis=0).astype(np.int64)


@pytest.mark.parametrize("held_ms", [576, 300, 120])
@pytest.mark.parametrize("v", [[50.0, 0.0, 0.0], [30.0, -40.0, 0.0], [20.0, 20.0, 10.0]])
def test_the_ramp_covers_what_is_held_ends_at_rest_and_keeps_to_the_path(held_ms, v):
    steps = _path(np.array(v), int(held_ms * 1e-3 / T))
    out = ramp_to_rest(steps)
    assert len(out) == 2 * len(steps)
    assert (out.sum(axis=0) == steps.sum(axis=0)).all()  # the whole of it, no further
    assert (np.abs(out[-20:]) <= 1).all() and (out[-5:] == 0).all()  # at rest
    assert (np.abs(out) <= np.abs(steps).max(axis=0) + 1).all()  # never faster
    # on the path: every position reached lies on the held line (within a step)
    pos = np.cumsum(out, axis=0) / SPM
    direction = np.array(v) / np.linalg.norm(v)
    off = pos - np.outer(pos @ direction, direction)
    assert np.abs(off).max() <= 1.5 / SPM.min()
    assert frame_violation(frames.motion_entries(out.T), SPM, V, A, T) is None


def test_motion_before_a_command_runs_as_it_is():
    steps = _path(np.array([10.0, 0.0, 0.0]), 40)
    entries = np.concatenate([frames.motion_entries(steps.T),
                              frames.command_entry(frames.CMD_DWELL, periods=100),
                              frames.motion_entries(steps.T)])
    motion, at_rest = motion_held(entries)
    assert at_rest and len(motion) == 40
    motion, at_rest = motion_held(frames.motion_entries(steps.T))
    assert not at_rest and len(motion) == 40
    assert len(ramp_to_rest(steps[:0])) == 0
