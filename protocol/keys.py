"""Key expressions: ``snapcnc/@v1/<machine>/<process>/<topic>``.

Nothing else in the project spells a key.  ``**`` does not match a chunk that starts
with ``@``, so subscribe to everything with :func:`everything` (``snapcnc/@v1/**``).
"""
from __future__ import annotations

import re

ROOT = "snapcnc/@v1"
PROCESSES = ("interpreter", "planner", "blender", "executor", "hardware_sim")
LAUNCHER = "launcher"
RECORDER = "recorder"  # records the bus to MCAP; not on the motion path
REPLAY = "replay"  # republishes a recording

# motion streams: topic -> (producer, consumer)
STREAMS = {
    "blocks": ("interpreter", "planner"),
    "moves": ("planner", "blender"),
    "trajectory": ("blender", "executor"),
    "frames": ("executor", "hardware_sim"),
}
ENCODERS = "encoders"  # hardware_sim -> anyone: encoder counts at 1 kHz, in batches
TRACE = "trace"  # executor -> anyone: reference, commanded and measured path of each job
STATUS = "status"  # telemetry, latest wins
EVENTS = "events"  # reliable: job reports, errors, state changes

# the commands that move or change the machine: with access control on, only operators
# may send them (every other command is a read: motion, position, config, info, ...)
OPERATOR_COMMANDS = {
    "interpreter": ("load", "touch_off", "continue"),
    "executor": ("start", "hold", "resume", "stop", "feed", "optional_stop", "spindle_override",
                 "rapid_override", "jog", "home", "estop", "reset"),
    "hardware_sim": ("cut", "estop", "reset"),
    "launcher": ("configure",),
}

_CHUNK = re.compile(r"^[A-Za-z0-9_\-]+$")


def is_name(value: str) -> bool:
    """A chunk of a key (letters, digits, '_', '-'): never a wildcard."""
    return bool(_CHUNK.match(value))


def _check(kind: str, value: str) -> str:
    if not _CHUNK.match(value):
        raise ValueError(f"{kind} {value!r} must be letters, digits, '_' or '-'")
    return value


def key(machine: str, process: str, topic: str) -> str:
    return f"{ROOT}/{_check('machine', machine)}/{_check('process', process)}/{topic}"


def stream(machine: str, topic: str) -> str:
    """The data key of a motion stream, published by its producer."""
    return key(machine, STREAMS[topic][0], topic)


def credit(machine: str, topic: str) -> str:
    """Credits and the end acknowledgement of a stream, published by its consumer (under
    its own name: every key under a process's name is that process's to write)."""
    return key(machine, STREAMS[topic][1], f"{topic}/credit")


def command(machine: str, process: str, name: str) -> str:
    """A process's queryable for one command (``name`` may be ``*`` to declare all)."""
    return key(machine, process, f"cmd/{name}")


def operator_commands() -> list[str]:
    """Key expressions of every operator command, on any machine."""
    return [f"{ROOT}/*/{p}/cmd/{n}" for p, names in OPERATOR_COMMANDS.items() for n in names]


def alive(machine: str, process: str) -> str:
    return key(machine, process, "alive")


def alive_any(machine: str) -> str:
    return f"{ROOT}/{_check('machine', machine)}/*/alive"


def status(machine: str, process: str) -> str:
    return key(machine, process, STATUS)


def events(machine: str, process: str) -> str:
    return key(machine, process, EVENTS)


def events_any(machine: str) -> str:
    return f"{ROOT}/{_check('machine', machine)}/*/{EVENTS}"


def encoders(machine: str) -> str:
    return key(machine, "hardware_sim", ENCODERS)


def trace(machine: str) -> str:
    return key(machine, "executor", TRACE)


def replay_probe(machine: str) -> str:
    """What ``snapcnc replay`` waits for a subscriber on before it starts (a viewer
    subscribes to it, or to everything)."""
    return key(machine, REPLAY, "probe")


def everything(machine: str | None = None) -> str:
    return f"{ROOT}/{_check('machine', machine)}/**" if machine else f"{ROOT}/**"


def with_machine(key_expr: str, machine: str) -> str:
    """``key_expr`` (a snapcnc key) with its machine chunk replaced by ``machine``."""
    parts = key_expr.split("/")
    if len(parts) < 4 or parts[0] != "snapcnc" or parts[1] != "@v1":
        raise ValueError(f"not a snapcnc key: {key_expr!r}")
    parts[2] = _check("machine", machine)
    return "/".join(parts)


def process_of(key_expr: str) -> str:
    """The process chunk of a concrete key."""
    parts = str(key_expr).split("/")
    return parts[3] if len(parts) > 3 and parts[0] == "snapcnc" and parts[1] == "@v1" else ""
