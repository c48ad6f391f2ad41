"""A continuous jog that follows the key (pure: the clock is passed in).

A terminal reports key presses and their auto-repeats, not releases (Textual has no
release events): a held arrow is a press, a pause of the terminal's repeat delay, then
repeats at its repeat rate. So a press alone is a *tap*: one step of the jog panel's
increment, at once. The first repeat says the key is held: a continuous jog starts,
and it stops once the repeats stop — after the longest gap a held key shows, a few
repeat intervals, learnt from this terminal's own repeats. A press of the other
direction while a continuous jog runs reverses it at once. (Two presses of one key
within the repeat delay read as a hold.)
"""
from __future__ import annotations

from dataclasses import dataclass

FIRST_GAP_S = 0.7  # s: the longest repeat delay assumed before one is measured (X11's
# default is 660 ms, GNOME's 500, macOS's about 250-500)
GAP_MARGIN = 1.5  # a gap this much longer than the learnt one means the key is up
GAP_SLACK_S = 0.05  # ... plus this (a busy terminal or UI delays a repeat)
LEAST_REPEAT_GAP_S = 0.1  # s: a release is never taken sooner than this after a repeat


STEP, RUN = "step", "run"  # what a press asks for: one increment, or a continuous jog


@dataclass
class HeldKey:
    direction: int
    pressed: float  # when the key went down (s)
    last: float  # its last press or repeat
    repeats: int = 0
    running: bool = False  # a continuous jog was started for it


class KeyJog:
    """The jog keys: ``press`` says what to send, ``released`` which axes to stop now."""

    def __init__(self) -> None:
        self.held: dict[str, HeldKey] = {}
        self.delay: float | None = None  # the terminal's repeat delay, once measured
        self.interval: float | None = None  # ... and its repeat interval

    def press(self, axis: str, direction: int, now: float) -> str | None:
        """A press or a repeat of the key for ``axis``: ``STEP`` (a tap: one increment),
        ``RUN`` (held, or a reversal of a running jog: jog continuously at
        ``direction``) or None (a repeat of a key already running)."""
        key = self.held.get(axis)
        if key is None or key.direction != direction:
            running = key is not None and key.running  # a reversal runs at once
            self.held[axis] = HeldKey(direction, now, now, running=running)
            return RUN if running else STEP
        gap = now - key.last
        if key.repeats == 0:
            self.delay = gap if self.delay is None else max(0.8 * self.delay, gap)
        else:
            self.interval = gap if self.interval is None else max(0.8 * self.interval, gap)
        key.repeats += 1
        key.last = now
        if key.running:
            return None
        key.running = True
        return RUN

    def window(self, key: HeldKey) -> float:
        """The longest gap after which ``key`` still counts as held."""
        if key.repeats == 0:
            learnt = self.delay
            return FIRST_GAP_S if learnt is None else min(
                FIRST_GAP_S, GAP_MARGIN * learnt + GAP_SLACK_S)
        learnt = self.interval if self.interval is not None else LEAST_REPEAT_GAP_S
        return max(LEAST_REPEAT_GAP_S, GAP_MARGIN * learnt + GAP_SLACK_S)

    def released(self, now: float) -> list[str]:
        """The axes whose continuous jog is to stop: their key is up by now (every key up
        is forgotten; a tap's step ends by itself)."""
        up = [a for a, k in self.held.items() if now - k.last > self.window(k)]
        stop = [a for a in up if self.held[a].running]
        for a in up:
            del self.held[a]
        return stop

    def forget(self) -> None:
        """Every jog stopped elsewhere (a stop, an e-stop, a mode change)."""
        self.held.clear()
