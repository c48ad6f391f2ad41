"""Executor adapter: the bus wiring of the executor (:mod:`.executor`) — the trajectory
stream in, the step frames out, the operator's commands, the machine's and the
launcher's events, and the threads that produce, watch and publish status.  The
executor owns the machine state, evaluates the trajectory every T_s on the path clock,
streams step frames to the machine, publishes status, and reports each job once the
machine acknowledges its end.

Operator commands (``cmd/<name>``; ``execution.states`` says which state allows
which): ``start`` (a program loaded with ``start: false``), ``hold`` (decelerate along the
path and stop), ``resume``, ``stop`` (hold, then end the job: the rest of the program is
dropped), ``estop`` (the machine's e-stop: step output stops in the period it arrives),
``reset``, ``feed`` {"override": 0…2}, ``motion`` (position, v, a, j, snap per axis),
``position``, ``time``, ``version``, ``config``, ``states``, ``command_log``,
``position_log``.

Spindle, coolant and dwell blocks (which the blender places at rest) become the
coprocessor's own command entries, in order with the motion: a switch takes no period,
a dwell one entry for all its periods (at feed 100 %; under an override or a hold a
dwell runs in path time, as still entries).  The job report carries the machine's
account and the contour error measured from the encoder batches; the time-aligned trace
goes out on ``executor/trace``."""
from __future__ import annotations

from __future__ import annotations

import threading
import time
from typing import Callable

from execution import states
from motion.steps import StepOverflow
from protocol import frames, keys, messages
from protocol.bus import JobFailed, Node, StreamBroken, StreamReceiver, decode_json_stream, \
    no_payload, run_stage, software_version
from protocol.errors import ProtocolError
from protocol.messages import Action, Event, JobStart, Reply, StreamEnd, TrajectoryPiece
from services.executor.executor import Executor

WINDOW = 64  # trajectory items in flight from the blender


def start(node: Node) -> Callable[[], None]:
    cfg = node.cfg
    ex = Executor(node)
    rx = StreamReceiver(node, "trajectory", WINDOW,
                        decode_json_stream(JobStart, TrajectoryPiece, Action, StreamEnd))
    ex.rx = rx

    def on_encoders(sample) -> None:
        job = ex.job
        if job is None:
            return
        try:
            job.encoders.add(frames.decode(sample.payload.to_bytes(),
                                           len(cfg.encoder_axes)))
        except ProtocolError as exc:
            node.report(f"bad encoder batch: {exc.message}", level="warning")

    node.subscribe(keys.encoders(node.machine), on_encoders)

    def handle(item) -> dict | None:
        if isinstance(item, JobStart):
            ex.begin(item)
        elif isinstance(item, TrajectoryPiece):
            ex.add_piece(item)
        elif isinstance(item, Action):
            ex.add_action(item)
        elif isinstance(item, StreamEnd):
            return ex.end(item)
        return None

    cmds = ex.commands
    for name in ("start", "hold", "resume", "stop", "feed", "optional_stop", "spindle_override",
                 "rapid_override"):
        node.on_command(name, cmds.logged(name, lambda payload, name=name:
                                          cmds.command(name, payload)))
    node.on_command("jog", cmds.logged("jog", ex.jogger.command))
    node.on_command("home", cmds.logged("home", ex.homing.command))
    node.on_command("estop", cmds.logged("estop", cmds.estop))
    node.on_command("reset", cmds.logged("reset", cmds.reset))
    node.on_command("command_log", lambda p: no_payload("command_log", p) or Reply(
        True, {"entries": list(cmds.log)}))
    node.on_command("position_log", lambda p: no_payload("position_log", p) or Reply(
        True, cmds.position_log()))
    node.on_command("motion", lambda p: no_payload("motion", p) or Reply(True, _locked(ex)))
    node.on_command("position", lambda p: no_payload("position", p) or Reply(
        True, {k: v for k, v in _locked(ex).items()
               if k in ("position", "period", "t", "here", "homed")}))
    node.on_command("time", lambda p: no_payload("time", p) or Reply(
        True, {"wall": time.time(), "monotonic": time.monotonic(),
               **{k: v for k, v in _locked(ex).items() if k in ("t", "path_time", "period")}}))
    node.on_command("version", lambda p: no_payload("version", p) or Reply(
        True, {"software": software_version(), "protocol": messages.VERSION}))
    node.on_command("config", lambda p: no_payload("config", p) or Reply(True, cfg.public()))
    node.on_command("states", lambda p: no_payload("states", p) or Reply(
        True, {"states": list(states.STATES), "commands": states.table()}))
    def events_of(process: str, handle: Callable[[Event], None]) -> None:
        """Subscribe ``handle`` to ``process``'s events; a bad one is reported, dropped."""
        def on_event(sample) -> None:
            try:
                ev = messages.decode(sample.payload.to_bytes())
            except ProtocolError as exc:
                node.report(f"bad {process} event: {exc.message}", level="warning")
                return
            if isinstance(ev, Event):
                handle(ev)
        node.subscribe(keys.events(node.machine, process), on_event)

    events_of("hardware_sim", ex.supervision.on_machine_event)

    events_of(keys.LAUNCHER, ex.supervision.on_launcher_event)

    def loop() -> None:
        ex.supervision.adopt_machine_state()
        threading.Thread(target=ex.publish_status, daemon=True).start()
        threading.Thread(target=ex.producer.produce_forever, daemon=True).start()
        threading.Thread(target=ex.supervision.watch, daemon=True).start()
        run_stage(node, rx, handle, (StreamBroken, StepOverflow, JobFailed), ex.failed)

    return loop


def _locked(ex: Executor) -> dict:
    with ex.cv:
        return ex.snapshot()


