"""Interpret and plan a whole program without processes (``snapcnc plan``, ``spectrum``).

The same cores as the running chain: the interpreter, :func:`plan_block` and the
blender's core; the result is a list of planned blocks and the timed
moves, which :class:`motion.trajectory.Trajectory` evaluates exactly at any rate.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from motion.families import point_to_point
from motion.profiles import InfeasibleProfile
from motion.trajectory import TimedMove, Trajectory
from protocol.config import MachineConfig
from motion.polyblend import PolyMove, max_norm, derivative
from motion.fir import FilteredMove
from motion.lookahead import Unplanned
from services.blender.core import PathControl, add_move, make_blender
from services.blender.lookahead import LookAheadBlender
from services.blender.polynomial import PolyBlender, Replanned
from services.interpreter import blocks as b
from services.interpreter.errors import GCodeError
from services.interpreter.interpreter import Interpreter, Options
from services.planner.planning import bound_of, machine_limits, plan_move, profile_for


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
        """Times 0, 1/rate, … up to the cycle time, and exact (5, 3, N) states there."""
        n = int(math.floor(self.cycle_time * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        traj = self.trajectory()
        out = np.concatenate([traj.evaluate(t[lo:lo + 65536])
                              for lo in range(0, n, 65536)], axis=2) if n else \
            np.zeros((5, 3, 0))
        return t, out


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


def plan_program(text: str, cfg: MachineConfig, profile: str | None = None,
                 file: str = "<program>", origin=(0.0, 0.0, 0.0),
                 tolerance: float | None = None, blend: str | None = None,
                 rapid_profile: str | None = None) -> Plan:
    """Interpret (raising GCodeError), plan and blend every block of ``text``, through
    the same steps as the planner and blender processes (:func:`plan_move`,
    :func:`make_blender`, :func:`add_move`)."""
    m = cfg.section("machine")
    order_name = profile or m["profile"]
    rapid_name = m["rapid_profile"] if rapid_profile is None else rapid_profile
    default_tol = m["tolerance"] if tolerance is None else tolerance
    path_state = PathControl(default_tol, blend or m["blend"])
    path, axes = machine_limits(cfg)
    blender = make_blender(path_state.mode, path, axes)
    plan = Plan(origin=tuple(origin))
    pos = np.asarray(origin, dtype=float)
    kinds: dict[int, str] = {}

    def place(placed) -> None:
        for p in placed:
            if isinstance(p.payload, Replanned):  # made by the polynomial blender
                p.payload = p.payload.original or ("blend", "blend")
            plan.moves.append(TimedMove(p.t0, p.move, p.line))
            if isinstance(p.move, FilteredMove):
                for row in filtered_blocks(p.t0, p.move, kinds):
                    last = plan.blocks[-1] if plan.blocks else None
                    if last is not None and last.line == row.line and last.bound == row.bound:
                        last.length += row.length  # a block split between two parts
                        last.duration += row.duration
                        last.peak_speed = max(last.peak_speed, row.peak_speed)
                    else:
                        plan.blocks.append(row)
                continue
            kind, bound = p.payload
            plan.blocks.append(PlannedBlock(p.line, kind, p.move.length, p.move.duration,
                                            peak_speed(p.move), bound, p.t0))
            if p.corner is not None:
                plan.corners.append((p.line, p.t0, p.corner))

    for block in Interpreter(text, Options(file=file, origin=tuple(origin))).blocks():
        if isinstance(block, b.ProfileChoice):
            order_name = block.profile
        elif isinstance(block, b.PathControl):
            path_state.update(block.mode, block.tolerance, default_tol, block.merge)
        elif isinstance(block, (b.LineMove, b.ArcMove)):
            t0 = time.perf_counter()
            kind = "arc" if isinstance(block, b.ArcMove) else block.kind
            arc = ({"center": block.center, "normal": block.normal, "sweep": block.sweep}
                   if kind == "arc" else None)
            end = np.asarray(block.end, dtype=float)
            name = profile_for(kind, order_name, rapid_name)
            try:
                move = plan_move(cfg, name, kind, pos, end, block.feed, arc, path_state)
            except InfeasibleProfile as exc:
                raise PlanError(f"{block.src.file}:{block.src.line}: {exc}") from None
            pos = end
            if move.length > 0:
                tol = path_state.tolerance if path_state.blending and \
                    not point_to_point(name) else 0.0
                order = move.order if isinstance(move, Unplanned) else move.profile.order
                kinds[block.src.line] = kind
                place(add_move(blender, path_state, move, order, tol, block.src.line,
                               (kind, bound_of(move, block.feed))))
                plan.path_length += move.length
            plan.planning_time += time.perf_counter() - t0
        elif not isinstance(block, (b.End, b.Message)):
            place(blender.flush())  # anything else happens at rest
            if isinstance(block, b.Dwell):
                blender.wait(block.seconds)
    t0 = time.perf_counter()
    place(blender.flush())
    plan.planning_time += time.perf_counter() - t0
    plan.cycle_time = blender.clock
    if isinstance(blender, PolyBlender):
        plan.poly_corners = blender.corners
    if isinstance(blender, LookAheadBlender):
        plan.low_speed = blender.low_speed
        plan.max_deviation = blender.max_deviation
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


__all__ = ["Plan", "PlanError", "PlannedBlock", "plan_program", "GCodeError"]
