"""The executor's ``home`` command: each axis finds its home switch as LinuxCNC homes a
joint (``[homing.<axis>]`` in the machine file, docs/manual.md "Homing").

Per axis, in ``sequence`` order (axes of one sequence number one after another, x, y,
z: LinuxCNC moves them together):

1. on the switch already: leave it at the search velocity until it opens;
2. **search**: toward the switch at ``search_velocity`` (its sign is the direction) until
   it closes, then to rest;
3. **latch**: ``latch_velocity`` of the same sign — back off until the switch opens, then
   approach it again at the latch velocity; of the opposite sign — leave it at the latch
   velocity.  The latch point is the step counter the machine captured at the switch's
   change on that slow pass (its capture input: the executor's reaction time does not
   enter, only the carriage's lag at the slow speed);
4. the latch point becomes machine coordinate ``offset`` (HOME_OFFSET): the executor's
   coordinates of that axis move by the difference, and the axis is homed (its soft
   limits hold from now on);
5. **final move** to ``home`` (HOME) at ``final_velocity`` (0: the jog velocity).

``search_velocity`` 0: no switch — the axis is homed where it stands (that position
becomes ``offset``), then the final move.  Every move is a jog job of the executor's own
(same limits, frames and checks), with the state HOMING throughout.  ``stop`` ends the
sequence at rest, the axis being homed left unhomed (homed already once latched, during
its final move); an e-stop or fault ends it too.
Until an axis is homed it has no soft limits (its coordinates mean nothing yet): it may
be jogged anywhere its hard limit switches allow.

The switch is read from the machine's own account (``cmd/state``), never from an event
alone (anyone may publish on the events key).
"""
from __future__ import annotations

import logging
import threading
import time
from typing import Protocol

import numpy as np

from execution import states
from execution.states import ESTOP, FAULT, HOMING, IDLE
from protocol import messages
from protocol.bus import Node, RequestFailed
from protocol.config import AXIS_NAMES, MachineConfig
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import Home, Jog, Reply
from services.executor.jogging import Jogger

log = logging.getLogger("snapcnc")

POLL_S = 0.004  # s between reads of the switch while a homing move runs
REST_WAIT_S = 30.0  # s a homing move may take to come to rest after its stop


class HomingFailed(Exception):
    """Why a homing sequence ended before every axis was homed."""


class HomingHost(Protocol):
    node: Node
    cfg: MachineConfig
    cv: threading.Condition
    state: str
    here: np.ndarray
    homed: list[bool]
    homing: "Homing"
    jogger: Jogger

    def set_state(self, state: str, reason: str = "") -> None: ...

    def snapshot(self) -> dict: ...


def sequence(cfg: MachineConfig, axes: list[str] | None) -> list[str]:
    """The axes to home, in their homing order."""
    names = list(AXIS_NAMES) if axes is None else [a for a in AXIS_NAMES if a in axes]
    return sorted(names, key=lambda a: (cfg.homing(a)["sequence"], AXIS_NAMES.index(a)))


class Homing:
    """One executor's homing sequence (at most one at a time)."""

    def __init__(self, ex: HomingHost) -> None:
        self.ex = ex
        self.thread: threading.Thread | None = None
        self.abort = threading.Event()

    @property
    def active(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def command(self, payload: bytes) -> Reply:
        msg = messages.decode(payload, Home)
        order = sequence(self.ex.cfg, msg.axes)
        if not order:
            raise ProtocolError(ErrorCode.INVALID_FIELD, "home.axes must name x, y or z",
                                field="axes")
        ex = self.ex
        with ex.cv:
            states.check("home", ex.state)
            if ex.job is not None and not ex.job.finished.is_set():
                raise ProtocolError(ErrorCode.REFUSED, f"home: job {ex.job.start.job} is "
                                    "loaded; stop it first", state=ex.state)
            self.abort.clear()
            self.thread = threading.Thread(target=self._run, args=(order,), daemon=True,
                                           name="homing")
            self.thread.start()
            ex.set_state(HOMING, f"homing {', '.join(order)}")
            return Reply(True, {**ex.snapshot(), "axes": order})

    def stop(self) -> Reply:
        """``stop`` in HOMING: the move under way to rest, the sequence ended."""
        self.abort.set()
        return self.ex.jogger.stop(internal=True)

    # ---- the sequence (its own thread) -----------------------------------------------
    def _run(self, order: list[str]) -> None:
        ex = self.ex
        done: list[str] = []
        try:
            for axis in order:
                self._say(axis, f"homing {axis}")
                self._home_axis(axis)
                done.append(axis)
            outcome = f"homed {', '.join(done)}"
            ex.node.emit("homed", outcome, data={"axes": done, "homed": list(ex.homed)})
        except HomingFailed as exc:
            outcome = f"homing stopped: {exc}"
            ex.node.report(outcome, level="warning",
                           data={"axes": done, "homed": list(ex.homed)})
        except Exception as exc:  # a bug ends the sequence, never the executor
            outcome = f"homing failed: internal error {exc!r}"
            ex.node.report(outcome)
        try:
            self._wait_rest()
        except HomingFailed as exc:
            outcome += f"; {exc}"
        with ex.cv:
            self.thread = None
            if ex.state == HOMING:
                ex.set_state(IDLE, outcome)

    def _home_axis(self, axis: str) -> None:
        ex, h = self.ex, self.ex.cfg.homing(axis)
        i = AXIS_NAMES.index(axis)
        with ex.cv:
            ex.homed[i] = False
            ex.jogger.set_homed(ex.homed)
        search, latch = h["search_velocity"], h["latch_velocity"]
        if search == 0:
            at = float(ex.here[i])  # no switch: homed where it stands
        else:
            d = 1.0 if search > 0 else -1.0
            if self._switch(axis)["closed"]:
                self._move_until(axis, -d, abs(search), closed=False)
            self._move_until(axis, d, abs(search), closed=True)
            if (latch > 0) == (search > 0):
                self._move_until(axis, -d, abs(search), closed=False)
                at = self._move_until(axis, d, abs(latch), closed=True)
            else:
                at = self._move_until(axis, -d, abs(latch), closed=False)
        with ex.cv:
            shift = h["offset"] - at
            ex.here[i] += shift
            ex.homed[i] = True
            ex.jogger.set_homed(ex.homed)
        self._say(axis, f"{axis} latched at {at:.4f} mm: now {h['offset']:g} "
                  f"(coordinates moved {shift:+.4f} mm)", latch=at, shift=shift)
        target = ex.here.copy()
        target[i] = h["home"]
        speed = h["final_velocity"] or None
        self._jog(Jog("to", target=target.tolist(), speed=speed))
        self._wait_rest()
        self._check_going()
        self._say(axis, f"{axis} homed at {h['home']:g}")

    def _move_until(self, axis: str, direction: float, speed: float, closed: bool) -> float:
        """Move ``axis`` in ``direction`` at ``speed`` until its switch becomes ``closed``
        (True) or open; to rest; the step counter the machine latched there (mm)."""
        ex = self.ex
        i = AXIS_NAMES.index(axis)
        count = "closings" if closed else "openings"
        before = self._switch(axis)[count]
        with ex.cv:  # (to the end of what the unhomed axis may reach: the switch is before)
            lo, hi = ex.jogger.travel[i]
            target = ex.here.copy()
        target[i] = hi if direction > 0 else lo
        reach = abs(target[i] - ex.here[i])
        self._jog(Jog("to", target=target.tolist(), speed=speed))
        while True:
            self._check_going()
            sw = self._switch(axis)
            if sw[count] > before:
                self.ex.jogger.stop(internal=True)
                self._wait_rest()
                self._check_going()
                return float(sw["closed_at" if closed else "opened_at"])
            with ex.cv:
                job = ex.job
            if job is None or job.finished.is_set():
                sw = self._switch(axis)  # (it may have changed as the move ended)
                if sw[count] > before:
                    return float(sw["closed_at" if closed else "opened_at"])
                raise HomingFailed(f"{axis}: the home switch did not "
                                   f"{'close' if closed else 'open'} within {reach:g} mm")
            time.sleep(POLL_S)

    def _jog(self, msg: Jog) -> None:
        try:
            self.ex.jogger.internal(msg)
        except ProtocolError as exc:
            raise HomingFailed(exc.message) from None

    def _switch(self, axis: str) -> dict:
        try:
            data = self.ex.node.request("hardware_sim", "state", timeout=2.0).data
        except (RequestFailed, TimeoutError) as exc:
            raise HomingFailed(f"the machine does not say its home switches: {exc}") from None
        return data["home_switches"][axis]

    def _check_going(self) -> None:
        if self.abort.is_set():
            raise HomingFailed("stopped by the operator")
        if self.ex.state in (ESTOP, FAULT):
            raise HomingFailed(f"the machine latched {self.ex.state.upper()}")

    def _wait_rest(self) -> None:
        with self.ex.cv:
            job = self.ex.job
        if job is not None and not job.finished.wait(REST_WAIT_S):
            raise HomingFailed("a homing move did not come to rest")

    def _say(self, axis: str, text: str, **data) -> None:
        log.info("executor: %s", text)
        self.ex.node.emit("homing", text, data={"axis": axis, **data})
