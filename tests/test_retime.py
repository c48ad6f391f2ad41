"""The executor's holds on a trajectory that comes late (services/executor/retime.py)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from planning.stream import plan_program
from protocol.config import parse_machine
from protocol.messages import JobStart
from services.executor.job import Job
from services.executor.retime import Retimer

CFG = parse_machine()
CHORDS = "G21 G90 G17\nG0 X20 Y0\nF3000\n" + "\n".join(
    f"G1 X{20 * np.cos(2 * np.pi * i / 720):.4f} Y{20 * np.sin(2 * np.pi * i / 720):.4f}"
    for i in range(1, 721)) + "\nM30\n"


def test_a_hold_is_not_placed_where_only_the_parts_known_so_far_rest():
    """With the look-ahead's first parts of a circle known, the last one ends at rest —
    but only until the next part, which overlaps it, arrives: a starved hold may stop
    the clock at once only at a rest within the committed horizon (it stopped the clock
    there while the motion went on: a jump the machine refused)."""
    plan = plan_program(CHORDS, CFG, "snap")
    parts = [m for m in plan.moves if hasattr(m.move, "kernel")]
    assert len(parts) >= 4
    job = Job(JobStart(1, 0, "chords", "snap", 1.0, [0.0, 0.0, 0.0]),
              SimpleNamespace(cfg=CFG), True)
    for piece in parts[:3]:  # as the executor's add_piece takes them
        job.stepper.add(piece)
        job.pieces.append(piece)
        job.t0s.append(piece.t0)
        job.horizon = max(job.horizon, piece.t0 + piece.move.span)
    last = parts[2]
    end = last.t0 + last.move.duration  # the known parts rest here
    assert end > job.horizon
    known = job.program_from(0.0).evaluate(np.array([end]))[1:4]
    assert np.abs(known).max() < 1e-9  # at rest, as far as the known parts go ...
    whole = plan.trajectory().evaluate(np.array([end]))[1]
    assert np.linalg.norm(whole) > 10.0  # ... while the program moves on there
    retimer = Retimer.__new__(Retimer)
    retimer.path_limits = np.array(CFG.path_limits)
    rest = retimer.next_rest(job, job.horizon - 0.2, end + 0.5)
    assert rest is None or rest <= job.horizon
