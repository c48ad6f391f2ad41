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
    for i in range(1, 2 * 720 + 1)) + "\nM30\n"  # two laps: four look-ahead parts under snap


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


def test_a_programs_motion_starts_once_the_trajectory_outruns_the_link():
    """The circle's first part under jerk ends 1.27 s in (0.93 s when the look-ahead
    planned every kernel): started then, production fills the link (0.58 s) and the job
    held on the path at once for a late trajectory, a stop in the middle of the cut.  The
    start waits until the trajectory known reaches a second past what the link holds —
    or the stream ends, or a non-motion block waits, or ``START_WAIT_S`` have passed."""
    plan = plan_program(CHORDS, CFG, "jerk")
    parts = [m for m in plan.moves if hasattr(m.move, "kernel")]
    events: list = []
    retimer = Retimer.__new__(Retimer)
    retimer.tx = SimpleNamespace(window=CFG.frame_window(1.0))
    retimer.node = SimpleNamespace(emit=lambda kind, text, **kw: events.append((kind, kw)))
    job = Job(JobStart(1, 0, "chords", "snap", 1.0, [0.0, 0.0, 0.0]),
              SimpleNamespace(cfg=CFG), True)
    in_flight = retimer.tx.window * job.frame_entries * CFG.control_period
    need = in_flight + 1.0
    assert 0.3 < in_flight < 1.0 and need < 2.0
    for n, piece in enumerate(parts):
        job.stepper.add(piece)
        job.horizon = piece.t0 + piece.move.span  # (as committed: the part's end)
        ready = retimer.may_start(job)
        assert ready == (job.horizon >= need), (job.horizon, need)
        if ready:
            break
    assert n >= 1 and job.under_way and events[-1][0] == "under_way"  # (it waited)
    assert events[-1][1]["data"]["known"] >= need
    assert retimer.may_start(job)  # once under way, it stays so
    late = Job(JobStart(2, 0, "chords", "snap", 1.0, [0.0, 0.0, 0.0]),
               SimpleNamespace(cfg=CFG), True)
    late.stepper.add(parts[0])
    late.horizon = 0.5
    assert not retimer.may_start(late)
    late.waiting_since -= 2.0  # the wait is bounded: the starved hold guards after it
    assert retimer.may_start(late)
    ended = Job(JobStart(3, 0, "x", "snap", 1.0, [0.0, 0.0, 0.0]), SimpleNamespace(cfg=CFG),
                True)
    ended.end = object()
    assert retimer.may_start(ended)
