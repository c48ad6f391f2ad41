"""The simulated coprocessor's ``cut``: it keeps the oldest ``keep`` entries it holds — the
ring's first, then the link FIFO's — drops the rest and returns the period the next entry
written runs in; frames dropped whole give their credit back (a real bus node, loopback)."""
from __future__ import annotations

import numpy as np
import pytest

from protocol import frames
from protocol.bus import Node
from protocol.config import parse_machine
from protocol.messages import JobStart
from services.hardware_sim.service import Coprocessor

FRAME = 128


@pytest.fixture
def coprocessor(endpoint):
    cfg = parse_machine()
    with Node("hardware_sim", cfg, endpoint, listen=True) as node:
        cop = Coprocessor(node)
        cop.start(JobStart(7, 0, "cut.ngc", "snap", 1.0, [0.0, 0.0, 0.0]))
        for seq in range(1, 7):  # 6 frames of 128 still entries: 768 entries
            data = frames.motion_entries(np.zeros((3, FRAME), dtype=np.int16))
            cop.receive(frames.Frame(frames.KIND_STEPS, 7, seq, (seq - 1) * FRAME, data))
        cop.fill_ring()
        yield cop


def test_a_cut_keeps_the_ring_then_the_oldest_of_the_link(coprocessor):
    cop = coprocessor
    ring = len(cop.machine.ring.slots)
    assert cop.machine.ring.ready == ring and cop.unwritten() == 6 * FRAME - ring
    keep = ring + 88
    out = cop.cut(6, keep)
    assert out["period"] == keep and out["ring_ready"] == ring and out["link_kept"] == 88
    assert cop.unwritten() == 88 and cop.dropped == 6 * FRAME - keep
    assert [len(f.data) - done for f, done in cop.writing] == [88]  # the 5th frame, cut
    assert [left for _, left in cop.running][-1] == 88  # ... and what of it runs
    assert cop.rx.credited == 7  # the 6th frame, dropped whole, is credited (seq 6 + 1)
    cop.fill_ring()  # what is kept is written in order once the ring frees room
    assert cop.machine.ring.ready == ring


def test_a_cut_inside_the_ring_drops_the_whole_link(coprocessor):
    cop = coprocessor
    out = cop.cut(6, 100)
    assert out["period"] == 100 and out["ring_ready"] == 100 and out["link_kept"] == 0
    assert cop.unwritten() == 0 and cop.dropped == 6 * FRAME - 100
    assert sum(left for _, left in cop.running) == 100


def test_a_cut_keeping_more_than_is_there_drops_nothing(coprocessor):
    cop = coprocessor
    out = cop.cut(6, 1 << 30)
    assert out["period"] == 6 * FRAME and cop.dropped == 0 and cop.unwritten() == 256
