"""Cutter radius compensation (G41/G42), as LinuxCNC's interpreter does it (pure).

The programmed path is the part's edge; the tool's centre runs one radius to its left
(G41) or right (G42), in the XY plane (G17) or the XZ plane (G18: Z the first axis, X
the second, looking down −Y, as LinuxCNC's XZ arcs turn).  The work is done in the plane's
own (first, second, normal) coordinates and given out in machine X, Y, Z.  As in LinuxCNC:

- **Entry** (the first move after G41/G42): a line ends where a line from the tool
  tangent to a circle of the radius about the programmed end would touch it; an arc
  ends one radius off the programmed end, on a circle through the tool's position.
- **A convex corner** gets an arc of the tool's radius about the programmed corner
  (for a rapid, a straight traverse to where that arc would end).
- **A concave corner** moves the end of the move before it back to where the two
  offset paths meet: that move is *held* until the next one is known.  Moving it back
  past its start would gouge the part, and is an error, as are a tool too large for an
  arc and corners it cannot reach.
- **Exit** (G40): the held move ends where it is; the next move (it must be straight)
  goes from there to its programmed end.
- **A lathe tool** (orientation 1–8, in G18): the radius is the nose's, and the point the
  machine moves is the imaginary tip, one radius off the nose's centre in X and Z by the
  orientation (LinuxCNC's ``latheorigin``): every move given out is shifted by it. An
  entry arc with such a tool is refused (LinuxCNC 2.9 fails on it with an internal error,
  for every orientation but 0 and 9).

Points are machine millimetres (the work offsets and the XY rotation are rigid motions,
so the offset path is the same in program coordinates); the side is +1 left, -1 right.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from gcode.arcs import sweep_angle
from gcode.blocks import Arc, Block, Line, Source
from gcode.errors import GCodeCode, GCodeError

LEFT, RIGHT = 1, -1
XY_FRAME = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # G17, not rotated
# the tip's offset from the nose's centre, in radii along X and Z, by lathe orientation
LATHE_TIP = {1: (-1, 1), 2: (-1, -1), 3: (1, -1), 4: (1, 1), 5: (0, 1), 6: (-1, 0),
             7: (0, -1), 8: (1, 0)}
CORNER_TOLERANCE = 0.05  # rad: LinuxCNC's TOLERANCE_CONCAVE_CORNER
EQUAL_TOLERANCE = 0.0001  # LinuxCNC's TOLERANCE_EQUAL
# rad a held arc may grow by when its end moves back (LinuxCNC compares the sweeps with
# its length units' figure: .0254 in a millimetre program, .001 in an inch one)
SWEEP_GROWTH = {False: 0.0254, True: 0.001}
TOO_SMALL = "Tool radius not less than arc radius with comp"


def _error(message: str) -> GCodeError:
    return GCodeError(GCodeCode.ARC, message)


def sweep_of(start, center, turn: int, end) -> float:
    """The angle from ``start`` to ``end`` about ``center`` for ``turn`` turns (> 0
    counterclockwise): :func:`gcode.arcs.sweep_angle` (LinuxCNC's find_turn, unsigned)."""
    return sweep_angle(start, center, end, turn < 0, abs(turn))


def tool_inside(side: int, turn: int) -> bool:
    """The tool runs inside the arc (G41 with G3, G42 with G2)."""
    return (side == LEFT and turn > 0) or (side == RIGHT and turn < 0)


@dataclass
class Held:
    """A compensated move not given out yet (its end may still move), or a block held
    behind it so that the order stays the program's."""
    kind: str  # "rapid", "feed", "arc" or "block"
    end: list[float] = field(default_factory=list)  # x, y, z
    direction: tuple[float, float] = (0.0, 0.0)  # a line's: the gouge check's reference
    center: tuple[float, float] = (0.0, 0.0)
    turn: int = 0  # an arc's: turns counterclockwise (negative: clockwise)
    sweep: float = 0.0  # an arc's as held (0: a corner's arc, never checked)
    feed: Optional[float] = None
    src: Optional[Source] = None
    block: Optional[Block] = None


class CutterComp:
    """The compensation in effect: the tool's position, the programmed point, and the
    moves held back (LinuxCNC's queue)."""

    def __init__(self, side: int, radius: float, at, frame=XY_FRAME,
                 orientation: int = 0) -> None:
        """``frame``: the plane's first, second and normal axes as machine unit vectors
        (G18: the program's Z, X, Y, turned by the work system's rotation);
        ``orientation``: a lathe tool's (G18 only), 0 or 9 for a round tool."""
        self.side, self.radius = side, radius
        self.inch = False  # the program's units now (the gouge check's tolerance)
        self.frame, self.orientation = frame, orientation
        tx, tz = LATHE_TIP.get(orientation, (0, 0))  # (the program's X is G18's second)
        self.tip = tuple(radius * (tx * x + tz * z) for x, z in zip(frame[1], frame[0]))
        self.first = True  # the next move enters
        self.tool = self._local(at)  # where the tool's centre will be after what is held
        self.prog = self._local(at)  # the programmed point
        self.held: list[Held] = []
        self.start: Optional[tuple[float, float]] = None  # where the held moves begin
        self.out_at = list(at)  # where the last move given out ends (machine X, Y, Z)

    def __repr__(self) -> str:  # (the interpreter compares its state between loop passes)
        return repr((self.side, self.radius, self.frame, self.orientation, self.inch, self.first,
                     self.tool, self.prog, self.held, self.start, self.out_at))

    def _local(self, p) -> list[float]:
        """Machine X, Y, Z → the plane's (first, second, normal)."""
        return [p[0] * f[0] + p[1] * f[1] + p[2] * f[2] for f in self.frame]

    def _machine(self, q) -> tuple[float, float, float]:
        """The plane's (first, second, normal) of the nose's centre → the machine point
        the tool is moved by (its tip, for a lathe tool)."""
        u, v, w = self.frame
        return tuple(q[0] * u[i] + q[1] * v[i] + q[2] * w[i] + self.tip[i] for i in range(3))

    # ---- what comes out -------------------------------------------------------------------
    def hold(self, block: Block) -> list[Block]:
        """A block that does not move: out at once, or behind the held moves."""
        if not self.held:
            return [block]
        self.held.append(Held("block", block=block))
        return []

    def flush(self) -> list[Block]:
        """Everything held, given out as it stands."""
        out: list[Block] = []
        for h in self.held:
            if h.kind == "block":
                out.append(h.block)
                continue
            start, end = tuple(self.out_at), self._machine(h.end)
            if h.kind == "arc":  # (an end moved back never reaches its start: a gouge)
                normal = tuple(c if h.turn > 0 else -c for c in self.frame[2])
                # (the tip lies in the plane: the centre is level with the start)
                center = self._machine((h.center[0], h.center[1], self._local(start)[2]))
                out.append(Arc(start, end, center, normal,
                               sweep_of(self._local(start), self._local(center), h.turn,
                                        self._local(end)),
                               max(1, abs(h.turn)), h.feed, h.src))
            elif end != start:
                out.append(Line(h.kind, start, end, h.feed, h.src))
            self.out_at = list(end)
        self.held = []
        self.start = None
        return out

    def leave(self) -> list[Block]:
        """G40: what is held ends where it is; given out."""
        return self._move_end_and_flush(self.tool[0], self.tool[1])

    def _move_end_and_flush(self, x: float, y: float) -> list[Block]:
        """Every held move now ends at (x, y) — refused where that would reverse a
        line or lengthen an arc past where it was going (the tool would gouge)."""
        for h in self.held:
            if h.kind == "arc":
                if self.start is not None and h.sweep:
                    new = sweep_of(self.start, h.center, h.turn, (x, y))
                    if new > h.sweep + SWEEP_GROWTH[self.inch]:
                        raise _error("Arc move in concave corner cannot be reached by the "
                                     "tool without gouging")
                h.end[0], h.end[1] = x, y
            elif h.kind in ("rapid", "feed"):
                if self.start is not None:
                    dot = (h.direction[0] * (x - self.start[0])
                           + h.direction[1] * (y - self.start[1]))
                    if dot < 0:
                        raise _error(f"Straight {'traverse' if h.kind == 'rapid' else 'feed'}"
                                     " in concave corner cannot be reached by the tool "
                                     "without gouging")
                h.end[0], h.end[1] = x, y
        out = self.flush()
        self.start = (x, y)
        return out

    # ---- lines ---------------------------------------------------------------------------
    def straight(self, kind: str, end, feed: Optional[float], src: Source) -> list[Block]:
        """A G0/G1 to the programmed ``end`` (machine X, Y, Z); the blocks that can be
        given out now."""
        end = self._local(end)
        out = self._entry_line(kind, end, feed, src) if self.first else \
            self._next_line(kind, end, feed, src)
        self.prog = list(end)
        return out

    def _entry_line(self, kind, end, feed, src) -> list[Block]:
        cx, cy = self.tool[0], self.tool[1]
        px, py = end[0], end[1]
        if math.hypot(px - cx, py - cy) <= self.radius:
            raise _error("Length of cutter compensation entry move is not greater than the "
                         "tool radius")
        alpha = math.atan2(py - cy, px - cx) + self.side * math.pi / 2
        new_end = [px + self.radius * math.cos(alpha), py + self.radius * math.sin(alpha),
                   end[2]]
        self.start = (cx, cy)
        self.held.append(Held(kind, new_end, (math.cos(alpha), math.sin(alpha)),
                              feed=feed, src=src))
        self.first = False
        self.tool = list(new_end)
        return []

    def _next_line(self, kind, end, feed, src) -> list[Block]:
        cx, cy = self.tool[0], self.tool[1]
        ox, oy = self.prog[0], self.prog[1]
        px, py = end[0], end[1]
        if px == ox and py == oy:  # no XY motion: Z alone, held like any move
            self.held.append(Held(kind, [cx, cy, end[2]], (0.0, 0.0), feed=feed, src=src))
            self.tool = [cx, cy, end[2]]
            return []
        r, side = self.radius, self.side
        theta = math.atan2(cy - oy, cx - ox)  # from the programmed point to the tool
        alpha = math.atan2(py - oy, px - ox)  # the new move's direction
        if side == LEFT:
            if theta < alpha:
                theta += 2 * math.pi
            beta = theta - alpha - math.pi / 2
        else:
            if alpha < theta:
                alpha += 2 * math.pi
            beta = alpha - theta - math.pi / 2
        normal = alpha + side * math.pi / 2
        new_end = [px + r * math.cos(normal), py + r * math.sin(normal), end[2]]
        mid = (ox + r * math.cos(normal), oy + r * math.sin(normal))
        small = CORNER_TOLERANCE
        front = next((h for h in self.held if h.kind != "block"), None)
        concave = beta < -small or beta > math.pi + small or (
            beta > math.pi - small and front is not None and front.kind == "arc"
            and ((side == RIGHT and front.turn > 0) or (side == LEFT and front.turn < 0)))
        out: list[Block] = []
        if not concave and beta > small:  # convex: around the corner
            out += self._move_end_and_flush(cx, cy)
            if kind == "feed":
                self.held.append(Held("arc", [mid[0], mid[1], self.tool[2]], center=(ox, oy),
                                      turn=-side, feed=feed, src=src))
            else:  # (no arc at a rapid: straight to where the arc would end)
                self.held.append(Held("rapid", [mid[0], mid[1], self.tool[2]], src=src))
            out += self.flush()
            self.start = mid
        elif concave:
            if front is None or front.kind != "arc":  # line, then line: back along it
                half = (beta + math.pi) / 2
                if half == 0.0:
                    raise _error("Zero degree inside corner is invalid for cutter "
                                 "compensation")
                back = r / math.tan(half)
                direction = theta + side * math.pi / 2
                out += self._move_end_and_flush(cx + back * math.cos(direction),
                                                cy + back * math.sin(direction))
            else:  # arc, then line: where the line's offset meets the arc's
                out += self._move_end_and_flush(*self._arc_meets_line(front, ox, oy, px, py))
        else:  # tangent (or nearly): straight on
            out += self.flush()
            self.start = (cx, cy)
        self.held.append(Held(kind, new_end, (px - ox, py - oy), feed=feed, src=src))
        self.tool = new_end
        return out

    def _arc_meets_line(self, prev: Held, ox, oy, px, py) -> tuple[float, float]:
        r, side = self.radius, self.side
        old = math.hypot(prev.center[1] - prev.end[1], prev.center[0] - prev.end[0])
        base = math.atan2(py - oy, px - ox)
        theta = base + math.pi / 2 if prev.turn > 0 else base - math.pi / 2
        phi = math.atan2(prev.center[1] - oy, prev.center[0] - ox)
        inside = tool_inside(side, prev.turn)
        programmed = old + r if inside else old - r
        d = programmed * math.cos(theta - phi)
        ratio = (d - r if inside else d + r) / old
        if not -1.0 <= ratio <= 1.0:
            raise _error("Arc to straight motion makes a corner the compensated tool can't "
                         "fit in without gouging")
        turn = math.acos(ratio)
        sign = (-1 if prev.turn > 0 else 1) if inside else (1 if prev.turn > 0 else -1)
        angle = sign * turn + theta + math.pi
        return (prev.center[0] + old * math.cos(angle), prev.center[1] + old * math.sin(angle))

    # ---- arcs ----------------------------------------------------------------------------
    def arc(self, end, center, turn: int, feed: Optional[float], src: Source,
            spiral_tolerance: float) -> list[Block]:
        """A G2/G3 (``turn`` > 0: counterclockwise about the plane's normal) to the
        programmed ``end`` about the programmed ``center`` (machine X, Y, Z), which the
        interpreter found from the programmed start."""
        end, center = self._local(end), self._local(center)[:2]
        out = self._entry_arc(end, center, turn, feed, src, spiral_tolerance) if self.first \
            else self._next_arc(end, center, turn, feed, src)
        self.prog = list(end)
        return out

    def _entry_arc(self, end, center, turn, feed, src, spiral_tolerance) -> list[Block]:
        if self.orientation not in (0, 9):
            raise _error(f"Cutter compensation entry arc with a lathe tool (orientation "
                         f"{self.orientation}): enter with a straight move (LinuxCNC 2.9 "
                         "stops here: its compensation generates an invalid arc)")
        r, side = self.radius, self.side
        cx, cy = self.tool[0], self.tool[1]
        ex, ey = end[0], end[1]
        if math.hypot(ex - cx, ey - cy) <= r:
            raise _error("Radius of cutter compensation entry arc is not greater than the "
                         "tool radius")
        if tool_inside(side, turn) and math.hypot(center[0] - cx, center[1] - cy) <= r:
            raise _error(TOO_SMALL)
        if tool_inside(side, turn):
            gamma = math.atan2(center[1] - ey, center[0] - ex)
        else:
            gamma = math.atan2(ey - center[1], ex - center[0])
        nx, ny = ex + r * math.cos(gamma), ey + r * math.sin(gamma)
        # the compensated arc: through the tool and the new end, its centre on the line
        # from the new end toward the programmed centre
        half = math.hypot(cy - ny, cx - nx) / 2.0
        toward = math.atan2(center[1] - ny, center[0] - nx)
        angle = math.atan2(cy - ny, cx - nx) - toward
        if abs(math.cos(angle)) < EQUAL_TOLERANCE:
            raise _error(TOO_SMALL)
        reach = half / math.cos(angle)
        new_center = (nx + reach * math.cos(toward), ny + reach * math.sin(toward))
        if abs(math.hypot(new_center[0] - nx, new_center[1] - ny)
               - math.hypot(new_center[0] - cx, new_center[1] - cy)) > spiral_tolerance:
            raise _error("Bug in tool radius comp")
        self.first = False
        self.start = (cx, cy)
        new_end = [nx, ny, end[2]]
        self.held.append(Held("arc", new_end, center=new_center, turn=turn,
                              sweep=sweep_of((cx, cy), new_center, turn, (nx, ny)),
                              feed=feed, src=src))
        self.tool = new_end
        return []

    def _next_arc(self, end, center, turn, feed, src) -> list[Block]:
        r, side = self.radius, self.side
        ox, oy = self.prog[0], self.prog[1]
        cx, cy = self.tool[0], self.tool[1]
        ex, ey = end[0], end[1]
        arc_radius = math.hypot(center[0] - ex, center[1] - ey)
        theta = math.atan2(cy - oy, cx - ox)
        theta = theta - math.pi / 2 if side == LEFT else theta + math.pi / 2
        delta = math.atan2(center[1] - oy, center[0] - ox)
        alpha = delta - math.pi / 2 if turn > 0 else delta + math.pi / 2
        beta = theta - alpha if side == LEFT else alpha - theta
        if beta > 1.5 * math.pi:
            beta -= 2 * math.pi
        elif beta < -math.pi / 2:
            beta += 2 * math.pi
        inside = tool_inside(side, turn)
        if inside:
            gamma = math.atan2(center[1] - ey, center[0] - ex)
            if arc_radius <= r:
                raise _error(TOO_SMALL)
        else:
            gamma = math.atan2(ey - center[1], ex - center[0])
            delta += math.pi
        new_end = [ex + r * math.cos(gamma), ey + r * math.sin(gamma), end[2]]
        small = CORNER_TOLERANCE
        front = next((h for h in self.held if h.kind != "block"), None)
        out: list[Block] = []
        if beta < -small or beta > math.pi + small or (abs(beta - math.pi) < small
                                                        and not inside):
            if front is None or front.kind != "arc":  # line, then arc
                out += self._move_end_and_flush(*self._line_meets_arc(
                    center, arc_radius, theta, beta, turn, inside))
            else:  # arc, then arc
                out += self._move_end_and_flush(*self._arc_meets_arc(
                    front, center, arc_radius, turn, inside))
        elif beta > small:  # convex: first around the programmed corner
            mid = (ox + r * math.cos(delta), oy + r * math.sin(delta))
            out += self.flush()
            self.start = (cx, cy)
            self.held.append(Held("arc", [mid[0], mid[1], self.tool[2]], center=(ox, oy),
                                  turn=-side, feed=feed, src=src))
            out += self.flush()
            self.start = mid
        else:  # tangent: on along it
            out += self.flush()
            self.start = (cx, cy)
        self.held.append(Held("arc", new_end, center=(center[0], center[1]), turn=turn,
                              sweep=sweep_of((ox, oy), center, turn, (ex, ey)),
                              feed=feed, src=src))
        self.tool = new_end
        return out

    def _line_meets_arc(self, center, arc_radius, theta, beta, turn, inside):
        r = self.radius
        along = arc_radius * math.sin(beta - math.pi / 2)
        if inside:
            reach = arc_radius - r
            ratio = (along + r) / reach
        else:
            reach = arc_radius + r
            ratio = (along - r) / reach
        if not -1.0 <= ratio <= 1.0:
            raise _error("Arc move in concave corner cannot be reached by the tool without "
                         "gouging")
        if inside:
            angle = theta + math.asin(ratio) if turn > 0 else theta - math.asin(ratio)
        else:
            angle = theta + math.pi - math.asin(ratio) if turn > 0 else \
                theta + math.pi + math.asin(ratio)
        return (center[0] + reach * math.cos(angle), center[1] + reach * math.sin(angle))

    def _arc_meets_arc(self, prev: Held, center, arc_radius, turn, inside):
        r = self.radius
        old = math.hypot(prev.center[1] - prev.end[1], prev.center[0] - prev.end[0])
        new = arc_radius - r if inside else arc_radius + r
        apart = math.hypot(prev.center[1] - center[1], prev.center[0] - center[0])
        if old == 0 or apart == 0:
            raise _error("Arc to arc motion is invalid because the arcs have the same center")
        cosine = (old * old + apart * apart - new * new) / (2 * old * apart)
        if not -1.0 <= cosine <= 1.0:
            raise _error("Arc to arc motion makes a corner the compensated tool can't fit in "
                         "without gouging")
        back = math.acos(cosine)
        toward = math.atan2(center[1] - prev.center[1], center[0] - prev.center[0])
        if tool_inside(self.side, prev.turn):
            direction = toward + back if turn > 0 else toward - back
        else:
            direction = toward - back if turn > 0 else toward + back
        return (prev.center[0] + old * math.cos(direction),
                prev.center[1] + old * math.sin(direction))
