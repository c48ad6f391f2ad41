"""A machine event is confirmed by asking the machine, and an operator's reset can come
and go while the answer is on its way (CI, 2026-12-24: an e-stop's own event, answered
"estop" just before the reset, latched the executor again right after the reset: the
next jog was refused in ESTOP).  The interleaving cannot be forced on live processes, so
here the executor's side is a small host whose machine answers at a chosen moment; the
rule under test is :meth:`Supervision.on_machine_event`."""
from __future__ import annotations

import threading

import numpy as np

from execution.states import ESTOP, FAULT, IDLE
from protocol.messages import Event
from services.executor.supervision import Supervision


class _Node:
    def __init__(self) -> None:
        self.reports: list[str] = []

    def report(self, message: str, level: str = "error", **kw) -> None:
        self.reports.append(message)


class _Host:
    """The executor's state as the supervision sees it; ``answer`` is what the machine
    says when asked, ``meanwhile`` what happens while it answers."""

    def __init__(self, state: str, answer: dict | None, meanwhile=lambda host: None) -> None:
        self.node, self.cv = _Node(), threading.Condition()
        self.state, self.reason, self.job = state, "", None
        self.latch_entries = int(state in (ESTOP, FAULT))
        self.cleared_latch = 0
        self.here, self.steps_per_mm = np.zeros(3), np.ones(3)
        self.tx = self.rx = None
        self.answer, self.meanwhile = answer, meanwhile

    def set_state(self, state: str, reason: str = "") -> None:
        if state != self.state:
            self.latch_entries += state in (ESTOP, FAULT)
            self.state, self.reason = state, reason

    def machine_state(self) -> dict | None:
        answer = self.answer
        self.meanwhile(self)
        return answer

    def cleared(self, latch: int, reason: str) -> None:
        self.cleared_latch = max(self.cleared_latch, latch)
        self.set_state(IDLE, reason)

    def reset(self, latch: int) -> None:  # the executor's reset command, after the machine's
        with self.cv:
            self.cleared(latch, "reset")


def _event(host: _Host, kind: str) -> None:
    Supervision(host).on_machine_event(Event("hardware_sim", kind, f"machine {kind}"))


def test_a_latch_answered_before_a_reset_does_not_latch_again_after_it():
    host = _Host(ESTOP, {"state": "estop", "latch": 1}, lambda h: h.reset(1))
    _event(host, "estop")
    assert host.state == IDLE


def test_a_newer_latch_than_the_reset_cleared_is_followed():
    host = _Host(ESTOP, {"state": "estop", "latch": 2}, lambda h: h.reset(1))
    _event(host, "estop")
    assert host.state == ESTOP


def test_a_latch_while_the_machine_does_not_answer_is_followed():
    host = _Host(IDLE, None)
    _event(host, "fault")
    assert host.state == FAULT


def test_a_reset_answered_before_a_new_latch_does_not_clear_it():
    def latch(h: _Host) -> None:  # the operator's e-stop while the machine answers "ok"
        with h.cv:
            h.set_state(ESTOP, "e-stop")
    host = _Host(FAULT, {"state": "ok", "latch": 1}, latch)
    _event(host, "reset")
    assert host.state == ESTOP


def test_a_reset_the_machine_confirms_clears_and_one_it_does_not_is_reported():
    host = _Host(ESTOP, {"state": "ok", "latch": 3})
    _event(host, "reset")
    assert host.state == IDLE and host.cleared_latch == 3
    for state, answer in [(ESTOP, {"state": "estop", "latch": 4}), (ESTOP, None)]:
        host = _Host(state, answer)
        _event(host, "reset")
        assert host.state == ESTOP
    assert host.node.reports == []  # (no answer: nothing to report, nothing done)
    host = _Host(IDLE, {"state": "ok", "latch": 3})
    _event(host, "estop")
    assert host.state == IDLE and "does not confirm" in host.node.reports[0]
