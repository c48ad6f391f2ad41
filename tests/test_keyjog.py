"""The jog keys (tui/keyjog.py): a tap steps, a held key runs until its repeats stop."""
from __future__ import annotations

from tui.keyjog import FIRST_GAP_S, RUN, STEP, HeldKey, KeyJog


def _hold(k: KeyJog, axis: str, d: int, t: float, delay: float, rate: float,
          seconds: float) -> tuple[list, float]:
    """A key held from ``t``: its press, the repeat delay, repeats; what each asked for."""
    asked = [k.press(axis, d, t)]
    t += delay
    end = t + seconds
    while t < end:
        asked.append(k.press(axis, d, t))
        assert k.released(t) == []  # never taken for up while its repeats come
        t += 1.0 / rate
    return asked, t - 1.0 / rate


def test_a_tap_steps_and_a_held_key_runs_until_its_repeats_stop():
    k = KeyJog()
    asked, last = _hold(k, "x", 1, 0.0, 0.5, 30.0, 1.0)
    assert asked[0] == STEP and asked[1] == RUN and set(asked[2:]) == {None}
    assert abs(k.delay - 0.5) < 1e-9 and abs(k.interval - 1 / 30) < 1e-9
    window = k.window(k.held["x"])
    assert 0.1 <= window < 0.2  # a few repeat intervals
    assert k.released(last + window * 0.99) == []
    assert k.released(last + window * 1.01) == ["x"] and not k.held  # stopped once
    assert k.released(last + 5.0) == []
    assert k.press("x", 1, 10.0) == STEP  # a tap later: a step, no jog to stop after it
    assert k.released(10.01 + FIRST_GAP_S) == [] and not k.held


def test_a_reversal_of_a_running_jog_runs_at_once_and_a_stop_forgets():
    k = KeyJog()
    _, last = _hold(k, "y", 1, 0.0, 0.3, 25.0, 0.5)
    assert k.press("y", -1, last + 0.01) == RUN  # the other way, while running
    assert k.press("y", -1, last + 0.02) == None  # noqa: E711  (its repeats: held)
    assert k.press("x", 1, last + 0.03) == STEP  # another axis: its own key
    k.forget()
    assert not k.held and k.released(last + 10.0) == []


def test_the_first_gap_is_learnt_and_bounded():
    k = KeyJog()
    assert k.window(HeldKey(1, 0.0, 0.0)) == FIRST_GAP_S  # nothing learnt yet
    _hold(k, "x", 1, 0.0, 0.25, 30.0, 0.2)
    k.forget()
    k.press("x", -1, 5.0)
    assert abs(k.window(k.held["x"]) - (1.5 * 0.25 + 0.05)) < 1e-9
    k2 = KeyJog()
    _hold(k2, "x", 1, 0.0, 2.0, 30.0, 0.2)  # a very slow terminal: at most FIRST_GAP_S
    k2.forget()
    k2.press("x", 1, 9.0)
    assert k2.window(k2.held["x"]) == FIRST_GAP_S
