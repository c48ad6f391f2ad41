"""The machine's operating states and which operator command each allows (pure).

    IDLE   no program moving (a loaded program may wait for ``start``)
    AUTO   a program moving
    HOLD   a program held on its path (ramping down, stopped, or ramping back up)
    MANUAL jogging: ``stop`` brings every jog to rest; IDLE again once at rest
    HOMING homing axes (``home``): ``stop`` brings it to rest and leaves the axis unhomed
    ESTOP  the e-stop latched in the machine: ``reset`` clears it
    FAULT  a fault latched (underrun, a process lost, a machine fault): ``reset`` clears it

A command in a state that does not allow it is refused with code ``refused`` and the
state named, and nothing changes.
"""
from __future__ import annotations

from protocol.errors import ErrorCode, ProtocolError

IDLE, AUTO, HOLD, MANUAL, HOMING, ESTOP, FAULT = ("idle", "auto", "hold", "manual", "homing",
                                                  "estop", "fault")
STATES = (IDLE, AUTO, HOLD, MANUAL, HOMING, ESTOP, FAULT)

ALLOWED: dict[str, tuple[str, ...]] = {  # command -> the states it is accepted in
    "start": (IDLE,),
    "hold": (AUTO,),
    "resume": (HOLD,),
    "stop": (IDLE, AUTO, HOLD, MANUAL, HOMING),  # IDLE: a loaded program waiting for start
    "estop": STATES,  # always: a latched e-stop answers with its state
    "reset": (IDLE, ESTOP, FAULT),
    "feed": (IDLE, AUTO, HOLD, MANUAL),  # MANUAL: for the next program (a jog has a speed)
    "optional_stop": (IDLE, AUTO, HOLD, MANUAL, HOMING),  # the M1 switch: any time
    "spindle_override": (IDLE, AUTO, HOLD, MANUAL, HOMING),
    "rapid_override": (IDLE, AUTO, HOLD, MANUAL, HOMING),
    "jog": (IDLE, MANUAL),
    "home": (IDLE,),
}
AFTER = {"start": AUTO, "hold": HOLD, "resume": AUTO, "estop": ESTOP, "reset": IDLE,
         "jog": MANUAL, "home": HOMING}


def check(command: str, state: str) -> None:
    """Raise the refusal for ``command`` in ``state`` (no-op when it is allowed)."""
    allowed = ALLOWED[command]
    if state not in allowed:
        raise ProtocolError(ErrorCode.REFUSED, f"{command} is refused in state {state.upper()} "
                            f"(allowed in {', '.join(s.upper() for s in allowed)})",
                            state=state)


def table() -> list[dict]:
    """The transition table, for the docs and ``snapcnc states``."""
    return [{"command": c, "allowed": list(a), "then": AFTER.get(c)} for c, a in ALLOWED.items()]
