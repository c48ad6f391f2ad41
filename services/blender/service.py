"""Blender adapter: places the moves on the clock — by default with the look-ahead over
many moves (``planning.blend_lookahead``: filtered parts sent as moves of kind
``filtered``), or with look-ahead of one move, blending corners within the path
tolerance by superposition (``planning.blend``) or by polynomials
(``planning.blend_polynomial``: the lines re-planned between speeds and the blends
sent as moves of kind ``blend``)."""
from __future__ import annotations

import time
from typing import Callable

from protocol.bus import Node, StreamReceiver, StreamSender, decode_json_stream, run_stage
from protocol.messages import Action, Block, JobStart, PlannedMove, StreamEnd, TrajectoryPiece
from planning.blend import PathControl, add_move, make_blender
from planning.placed import Replanned
from services.codec import blendable, move_from_message, move_to_message
from planning.planner import machine_limits

WINDOW = 64
KINDS_KEPT = 4096  # program lines whose move kinds the blender remembers (the recent ones:
# a part's lines are among them)
STARVED = 0.5  # s without an item before the look-ahead stops at the end of what it knows
# (the executor keeps up to 2 s of path time committed ahead of the machine)
DIRECTIVES = ("path_control", "profile")  # planning directives: no stop, no action


def start(node: Node) -> Callable[[], None]:
    rx = StreamReceiver(node, "moves", WINDOW,
                        decode_json_stream(JobStart, PlannedMove, Block, StreamEnd))
    tx = StreamSender(node, "trajectory", WINDOW)
    path, axes = machine_limits(node.cfg)
    state: dict = {}

    kinds: dict[int, set] = {}  # line -> the kinds of its moves (rapid, feed, arc)

    def rapid_lines(msg: PlannedMove) -> list[int]:
        """The piece's lines whose moves are all rapids (the rapid override's)."""
        lines = set(msg.lines) if msg.lines else {msg.line}
        return sorted(n for n in lines if kinds.get(n) == {"rapid"})

    def emit(placed) -> None:
        for p in placed:
            msg = p.payload
            if isinstance(msg, Replanned):  # re-planned (a line between speeds, a move the
                # superposition halved), or a polynomial blend: sent as the move placed
                given = msg.original
                kind = "blend" if given is None else given[0] if isinstance(given, tuple) \
                    else given.kind
                msg = move_to_message(p.move, state["job"].job, p.line, kind)
            elif isinstance(msg, tuple):  # made by the look-ahead: (kind, how)
                msg = move_to_message(p.move, state["job"].job, p.line, msg[0])
            tx.send_message(TrajectoryPiece(msg.job, 0, p.t0, p.committed, msg,
                                            rapid_lines(msg)))

    def idle() -> None:
        """Starved (nothing for ``STARVED`` s): the blender ends what it knows at rest
        (the look-ahead's open stretch, a chunk the exact-stop floor holds), so the machine
        stops where the program is still unread rather than runs dry."""
        blender = state.get("blender")
        if getattr(blender, "streaming", False) and \
                time.monotonic() - state["last"] >= STARVED and tx.ack is None:
            emit(blender.flush())

    def handle(item) -> dict | None:
        state["last"] = time.monotonic()
        if isinstance(item, JobStart):
            kinds.clear()
            control = PathControl(item.tolerance, item.blend)
            state.update(job=item, blender=make_blender(control.mode, path, axes),
                         path=control)
            tx.begin(item)
        elif isinstance(item, PlannedMove):
            kinds.setdefault(item.line, set()).add(item.kind)
            if len(kinds) > KINDS_KEPT:
                del kinds[next(iter(kinds))]  # (the oldest: dicts keep their order)
            control = state["path"]
            tol = control.tolerance if control.blending and blendable(item) else 0.0
            emit(add_move(state["blender"], control, move_from_message(item), item.order,
                          tol, item.line, item))
        elif isinstance(item, Block):
            if item.kind == "path_control":
                state["path"].update(item.mode, item.tolerance, state["job"].tolerance,
                                     item.merge)
            if item.kind in DIRECTIVES:
                return None
            emit(state["blender"].flush())  # anything else happens at rest
            tx.send_message(Action(item.job, 0, state["blender"].clock, item))
            if item.kind == "dwell":
                state["blender"].wait(item.seconds)
        elif isinstance(item, StreamEnd):
            emit(state["blender"].flush())
            return {"cycle_time": state["blender"].clock, **tx.finish(item.error)}
        return None

    return lambda: run_stage(node, rx, handle, downstream=tx, idle=idle)
