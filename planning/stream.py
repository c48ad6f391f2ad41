"""Interpret and plan a program without processes (``snapcnc plan``, ``check --time``,
``spectrum``).

The same cores as the running chain: the interpreter, :func:`plan_move` and the
blender's core.  :class:`PlanStream` goes block by block in bounded memory (the
offline commands); :func:`plan_program` keeps the whole result as a :class:`Plan` of
table rows and timed moves, which :class:`motion.trajectory.Trajectory` evaluates
exactly at any rate.
"""
from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from motion.families import point_to_point
from motion.profiles import InfeasibleProfile
from motion.trajectory import Sampling, TimedMove, Trajectory
from protocol.config import MachineConfig
from motion.polyblend import PolyMove, max_norm, derivative
from motion.fir import FilteredMove
from motion.lookahead import Unplanned
from planning.blend import PathControl, add_move, make_blender
from planning.placed import Replanned
from gcode import blocks as b
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.partial import operator_retract
from gcode.text import ProgramText
from planning.planner import bound_of, machine_limits, plan_move, profile_for


@dataclass
class PlannedBlock:
    line: int
    kind: str
    length: float
    duration: float
    peak_speed: float
    bound: str
    t0: float


@dataclass
class Plan:
    blocks: list[PlannedBlock] = field(default_factory=list)
    moves: list[TimedMove] = field(default_factory=list)
    corners: list = field(default_factory=list)  # (line, t0 of the move after, BlendResult)
    poly_corners: list = field(default_factory=list)  # PolyCorner, with --blend polynomial
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cycle_time: float = 0.0
    path_length: float = 0.0
    planning_time: float = 0.0
    low_speed: float = math.nan  # look-ahead: the lowest speed inside a stretch
    max_deviation: float = math.nan  # look-ahead: the largest deviation it measured

    def trajectory(self) -> Trajectory:
        traj = Trajectory(np.asarray(self.origin, dtype=float))
        for m in self.moves:
            traj.append(m)
        traj.hold_until(self.cycle_time)
        return traj

    def corner_speeds(self, samples: int = 400) -> list[float]:
        """The lowest speed through each corner (0 at an exact stop)."""
        traj, out = self.trajectory(), []
        for _, t0, corner in self.corners:
            if corner.overlap <= 0:
                out.append(0.0)
                continue
            t = np.linspace(t0, t0 + corner.overlap, samples)
            out.append(float(np.linalg.norm(traj.evaluate(t, 2)[1], axis=0).min()))
        return out

    def samples(self, rate: float) -> tuple[np.ndarray, np.ndarray]:
        """Times 0, 1/rate, … up to the cycle time, and exact (5, 3, N) states there
        (the same numbers ``snapcnc plan --out`` streams: :class:`Sampling`)."""
        sampling = Sampling(np.asarray(self.origin, dtype=float), rate)
        chunks = [c for m in self.moves for c in sampling.add(m)]
        chunks += sampling.finish(self.cycle_time)
        return (np.concatenate([t for t, _ in chunks]),
                np.concatenate([x for _, x in chunks], axis=2))


def peak_speed(move) -> float:
    """The highest path speed of a planned move."""
    if isinstance(move, FilteredMove):
        return move.peak_speed
    if isinstance(move, PolyMove):
        return max_norm(derivative(move.poly, 1)) / move.T
    p = move.profile
    return abs(p.periods.get("v_cruise", p.peak_velocity))


class PlanError(ValueError):
    """A block that cannot be planned: names its file and line."""


@dataclass
class Placement:
    """What one program block placed on the clock: the moves, their table rows (a look-ahead
    row is held back until its line is complete, since a line may span two parts) and the
    superposition's corners (line, t0 of the move after, BlendResult)."""

    moves: list[TimedMove]
    rows: list[PlannedBlock]
    corners: list


class PlanStream:
    """Interpret (raising GCodeError), plan and blend ``text`` block by block as it is
    iterated, through the same steps as the planner and blender processes
    (:func:`plan_move`, :func:`make_blender`, :func:`add_move`): memory is the
    blender's window, not the program.  The totals (``cycle_time``, ``path_length``,
    ``planning_time``, ``low_speed``, ``max_deviation``) are final once iteration ends;
    ``line`` and ``fraction`` (of the text read) say how far it has come."""

    KINDS_KEPT = 100_000  # at most: program lines whose kind a look-ahead row may need

    def __init__(self, text: str | ProgramText, cfg: MachineConfig, profile: str | None = None,
                 file: str = "<program>", origin=(0.0, 0.0, 0.0),
                 tolerance: float | None = None, blend: str | None = None,
                 rapid_profile: str | None = None,
                 interpreter_options: dict | None = None) -> None:
        m = cfg.section("machine")
        self.cfg, self.file = cfg, file
        self.order_name = profile or m["profile"]
        self.rapid_name = m["rapid_profile"] if rapid_profile is None else rapid_profile
        self.default_tol = m["tolerance"] if tolerance is None else tolerance
        self.path_state = PathControl(self.default_tol, blend or m["blend"])
        path, axes = machine_limits(cfg)
        self.blender = make_blender(self.path_state.mode, path, axes)
        self.origin = tuple(origin)
        self.interp = Interpreter(text, Options(file=file, origin=self.origin, **(
            interpreter_options or {})))  # (the machine's tool table, subroutine files)
        self.cycle_time = self.path_length = self.planning_time = 0.0
        self.low_speed = self.max_deviation = math.nan
        self.move_costs: list[float] | None = None  # a list: each move's seconds in the
        # blender (benchmarks.lookahead: the blender's cost per move)
        self.poly_corners: list = []  # drained from the polynomial blender (when kept)
        self.keep_poly_corners = False
        # the kind of each line in flight, in program order: a row is made in program
        # order, so when a line's row is final every line before it is done
        self._kinds: OrderedDict[int, str] = OrderedDict()
        self._row: PlannedBlock | None = None  # the look-ahead row still growing

    @property
    def line(self) -> int:
        return self.interp.line_start[1]

    @property
    def fraction(self) -> float:
        return self.interp.read_fraction

    def __iter__(self) -> Iterator[Placement]:
        pos = np.asarray(self.origin, dtype=float)
        state, blender = self.path_state, self.blender
        for block in self.interp.blocks():
            if isinstance(block, b.ProfileChoice):
                self.order_name = block.profile
            elif isinstance(block, b.PathMode):
                state.update(block.mode, block.tolerance, self.default_tol, block.merge)
            elif isinstance(block, (b.Line, b.Arc)) or (isinstance(block, b.Pause) and
                                                         block.retract is not None):
                if isinstance(block, b.Pause):  # (G88's stop: no operator here, so the
                    # retract one would make by hand, at rest: straight out, a rapid)
                    out = self._placement(blender.flush())
                    if out.moves or out.rows:
                        yield out
                    block = operator_retract(block, pos)
                t0 = time.perf_counter()
                placed, pos = self._move(block, pos)
                out = self._placement(placed)
                self.planning_time += time.perf_counter() - t0
                if out.moves or out.rows:
                    yield out
            elif not isinstance(block, (b.End, b.Message)):
                out = self._placement(blender.flush())  # anything else happens at rest
                if isinstance(block, b.Dwell):
                    blender.wait(block.seconds)
                if out.moves or out.rows:
                    yield out
        t0 = time.perf_counter()
        out = self._placement(blender.flush())
        self.planning_time += time.perf_counter() - t0
        if self._row is not None:
            self._final(self._row, out)
            self._row = None
        self.cycle_time = blender.clock
        if hasattr(blender, "low_speed"):  # (the look-ahead's)
            self.low_speed = blender.low_speed
            self.max_deviation = blender.max_deviation
        if out.moves or out.rows:
            yield out

    def _move(self, block, pos: np.ndarray) -> tuple[list, np.ndarray]:
        """One line or arc planned and handed to the blender: what it placed."""
        state = self.path_state
        kind = "arc" if isinstance(block, b.Arc) else block.kind
        arc = ({"center": block.center, "normal": block.normal, "sweep": block.sweep}
               if kind == "arc" else None)
        end = np.asarray(block.end, dtype=float)
        name = profile_for(kind, self.order_name, self.rapid_name)
        try:
            move = plan_move(self.cfg, name, kind, pos, end, block.feed, arc, state)
        except InfeasibleProfile as exc:
            raise PlanError(f"{block.src.file}:{block.src.line}: {exc}") from None
        if move.length <= 0:
            return [], end
        tol = state.tolerance if state.blending and not point_to_point(name) else 0.0
        order = move.order if isinstance(move, Unplanned) else move.profile.order
        self._kinds[block.src.line] = kind
        self._kinds.move_to_end(block.src.line)
        if len(self._kinds) > self.KINDS_KEPT:
            self._kinds.popitem(last=False)
        self.path_length += move.length
        t0 = time.perf_counter()
        placed = add_move(self.blender, state, move, order, tol, block.src.line,
                          (kind, bound_of(move, block.feed)))
        if self.move_costs is not None:
            self.move_costs.append(time.perf_counter() - t0)
        return placed, end

    def _placement(self, placed) -> Placement:
        out = Placement([], [], [])
        for p in placed:
            if isinstance(p.payload, Replanned):  # made by the polynomial blender
                p.payload = p.payload.original or ("blend", "blend")
            out.moves.append(TimedMove(p.t0, p.move, p.line))
            if isinstance(p.move, FilteredMove):
                for row in filtered_blocks(p.t0, p.move, self._kinds):
                    last = self._row
                    if last is not None and last.line == row.line and last.bound == row.bound:
                        last.length += row.length  # a block split between two parts
                        last.duration += row.duration
                        last.peak_speed = max(last.peak_speed, row.peak_speed)
                        continue
                    if last is not None:
                        self._final(last, out)
                    self._row = row
                continue
            if self._row is not None:
                self._final(self._row, out)
                self._row = None
            kind, bound = p.payload
            self._final(PlannedBlock(p.line, kind, p.move.length, p.move.duration,
                                     peak_speed(p.move), bound, p.t0), out)
            if p.corner is not None:
                out.corners.append((p.line, p.t0, p.corner))
        if self.path_state.mode == "polynomial":
            while self.blender.corners:
                corner = self.blender.corners.popleft()
                if self.keep_poly_corners:
                    self.poly_corners.append(corner)
        return out


    def _final(self, row: PlannedBlock, out: Placement) -> None:
        """A row that is complete: out, and the kinds up to its line forgotten."""
        out.rows.append(row)
        if row.line in self._kinds:
            while self._kinds.popitem(last=False)[0] != row.line:
                pass


def plan_program(text: str, cfg: MachineConfig, profile: str | None = None,
                 file: str = "<program>", origin=(0.0, 0.0, 0.0),
                 tolerance: float | None = None, blend: str | None = None,
                 rapid_profile: str | None = None) -> Plan:
    """The whole :class:`PlanStream` of ``text`` kept in one :class:`Plan` (for programs
    that fit in memory: tests, benchmarks, the report)."""
    stream = PlanStream(text, cfg, profile, file, origin, tolerance, blend, rapid_profile)
    stream.keep_poly_corners = True
    plan = Plan(origin=tuple(origin))
    for placement in stream:
        plan.moves += placement.moves
        plan.blocks += placement.rows
        plan.corners += placement.corners
    plan.cycle_time, plan.path_length = stream.cycle_time, stream.path_length
    plan.planning_time = stream.planning_time
    plan.poly_corners = stream.poly_corners
    plan.low_speed, plan.max_deviation = stream.low_speed, stream.max_deviation
    return plan


def filtered_blocks(t0: float, move: FilteredMove, kinds: dict[int, str]
                    ) -> list[PlannedBlock]:
    """A look-ahead part's rows, one per program line its pulses run: the path time the
    line's pulses take (the machine follows a kernel's mean later), its length and top
    pulse speed."""
    knots = np.concatenate(([0.0], np.cumsum(move.durations)))
    speed = np.linalg.norm(move.velocities, axis=1)
    rows = []
    cut = np.flatnonzero(np.diff(move.lines)) + 1
    for a, b_ in zip(np.concatenate(([0], cut)), np.concatenate((cut, [move.lines.size]))):
        line = int(move.lines[a])
        rows.append(PlannedBlock(line, kinds.get(line, "feed"),
                                 float(np.sum(speed[a:b_] * move.durations[a:b_])),
                                 float(knots[b_] - knots[a]), float(speed[a:b_].max()),
                                 "lookahead", t0 + float(knots[a])))
    return rows


__all__ = ["Plan", "PlanError", "PlanStream", "PlannedBlock", "Placement", "plan_program",
           "GCodeError"]
