"""The terminal UI's one connection to the machine: a zenoh node that only reads the bus
and sends the commands scripts send (``protocol/`` alone, no private channel).

Telemetry is kept as *latest wins* (the UI samples it on its own timer, so a slow
screen drops status, never blocks the bus); events, the programmed path and command
replies are handed to the UI through ``deliver`` — the App's thread-safe
``post_message`` — in order.  Commands run on threads of their own: a command is never
dropped and never blocks the UI, its reply (or the machine's refusal) comes back as a
message too.  The executor's commands go one after another, in the order sent (a jog's
stop must not overtake the jog it stops: on a pool of four it could, and the axis ran
on), except the e-stop, which overtakes anything; the others' (a program's check or
load, which may take minutes) on a small pool.
"""
from __future__ import annotations

import dataclasses
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable

import numpy as np

from protocol import frames, keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import MachineConfig
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import VALIDATED_LOAD_TIMEOUT_S, Block, Event, JobReport, JobStart, Status


@dataclasses.dataclass(frozen=True)
class Reply:
    """What a command came back with: ``data`` when accepted, else ``error``."""
    process: str
    name: str
    data: dict | None = None
    error: str | None = None
    code: str | None = None
    line: int | None = None  # the program line a refusal names (a bad program)


@dataclasses.dataclass(frozen=True)
class Path:
    """A piece of the programmed path (a block of the job being streamed)."""
    job: int
    block: Block | None  # None: a new job starts (clear the path)
    origin: list[float] | None = None


class MachineLink:
    """Subscriptions and commands of one UI on one machine's bus."""

    def __init__(self, cfg: MachineConfig, endpoint: str,
                 deliver: Callable[[Any], None]) -> None:
        self.cfg, self.endpoint, self.machine = cfg, endpoint, cfg.name
        self.deliver = deliver
        self.node = Node("tui", cfg, endpoint)
        self.status: Status | None = None
        self.status_count = 0  # statuses received (the UI measures its update rate)
        self.measured: np.ndarray | None = None  # last encoder position (mm), X and Y
        self.counts_per_mm: dict[str, float] = {}
        self.pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="tui-cmd")
        self.in_order = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tui-executor")

    def __enter__(self) -> "MachineLink":
        self.node.__enter__()
        n = self.node
        n.subscribe(keys.status(self.machine, "executor"), self._on_status)
        n.subscribe(keys.events_any(self.machine), self._on_event)
        n.subscribe(keys.stream(self.machine, "blocks"), self._on_block)
        n.subscribe(keys.encoders(self.machine), self._on_encoders)
        n.subscribe(keys.replay_probe(self.machine), lambda sample: None)  # (a replay
        # starts once someone listens)
        return self

    def __exit__(self, *exc: object) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.in_order.shutdown(wait=False, cancel_futures=True)
        self.node.__exit__(None, None, None)

    # ---- from the bus (zenoh's threads: catch everything, hand over, return) ------------
    def _on_status(self, sample) -> None:
        try:
            self.status = messages.decode(sample.payload.to_bytes(), Status)
            self.status_count += 1
        except ProtocolError:
            pass  # a bad sample is dropped like a late one

    def _on_event(self, sample) -> None:
        try:
            msg = messages.decode(sample.payload.to_bytes(), (Event, JobReport))
        except ProtocolError:
            return
        self.deliver(msg)

    def _on_block(self, sample) -> None:
        try:
            msg = messages.decode(sample.payload.to_bytes())
        except ProtocolError:
            return
        if isinstance(msg, JobStart):
            self.deliver(Path(msg.job, None, list(msg.origin)))
        elif isinstance(msg, Block) and msg.kind in ("rapid", "feed", "arc"):
            self.deliver(Path(msg.job, msg))

    def _on_encoders(self, sample) -> None:
        if not self.counts_per_mm:
            return
        try:
            f = frames.decode(sample.payload.to_bytes(), len(self.counts_per_mm))
        except ProtocolError:
            return
        if len(f.data):
            counts = f.data["counts"][-1]
            self.measured = np.array([c / k for c, k in zip(counts,
                                                            self.counts_per_mm.values())])

    # ---- state ----------------------------------------------------------------------------
    def alive(self) -> dict[str, bool]:
        alive = self.node.alive_set()
        return {p: p in alive for p in keys.PROCESSES}

    def learn_config(self) -> None:
        """The machine's encoder scale, from the executor's ``config`` (for the measured
        position); quietly nothing when no executor answers (a replay)."""
        try:
            data = self.node.request("executor", "config", timeout=2.0).data
        except Exception:  # no executor, or this link closed meanwhile (a replay opened)
            return
        lines = data["encoders"]["lines"]
        self.counts_per_mm = {a: 4 * lines / data["axes"][a]["screw_lead"]
                              for a in data["encoders"]["axes"]}

    # ---- commands ---------------------------------------------------------------------------
    def send(self, process: str, name: str, msg: Any = None) -> None:
        """Send a command (the executor's in order, but the e-stop); its :class:`Reply`
        is delivered when it answers (a checked program's load may take minutes: it is
        not given up on after 5 s while the interpreter goes on and starts it)."""
        ordered = process == "executor" and name != "estop"
        (self.in_order if ordered else self.pool).submit(self._send, process, name, msg)

    def _send(self, process: str, name: str, msg: Any) -> None:
        timeout = VALIDATED_LOAD_TIMEOUT_S if getattr(msg, "validate", False) else 5.0
        try:
            data = self.node.request(process, name, msg, timeout=timeout).data
            self.deliver(Reply(process, name, data=data))
        except RequestFailed as exc:
            self.deliver(Reply(process, name, error=exc.error.message, code=exc.error.code,
                               line=exc.error.line))
        except Exception as exc:  # the bus went away: say so, keep the UI alive
            self.deliver(Reply(process, name, error=f"{exc}", code=ErrorCode.UNREACHABLE))
