"""Machine configuration: one TOML file, defaults from the thesis prototype
(``machines/thesis.toml`` lists them).

A user file only names what differs from the defaults; every key is checked, and an
unknown key or a bad value is a :class:`ConfigError` naming the file and the key.
Defaults: Table 2 limits (50 mm/s, 1500 mm/s², 5000 mm/s³, 60000 mm/s⁴, tolerance
0.1 mm), 1600 steps/rev on 10 mm/rev screws (6.25 µm a step), T_s = 125 µs, a 512-entry
step buffer, 400-line quadrature encoders on X and Y.

The link to the coprocessor: step frames of ``frame_entries`` (16 ms) in real time,
that many times more at ``--speed FACTOR``, and ``fast_frame_entries`` (256 ms) at
``--speed max``; ``link_frames`` frames may wait in
the coprocessor's receive FIFO ahead of the ring, so neither a bus round trip nor a
process the OS does not schedule for a while starves the ring: 32 frames are 512 ms in
real time beside the 64 ms ring, sized against the longest scheduling stall measured on
a loaded 2-core host (``benchmarks.realtime``, docs/realtime.md).  A hold, stop, resume
or override change cuts through them (the executor's ``cut``), so they do not slow it.
"""
from __future__ import annotations

import functools

import copy
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

AXIS_NAMES = ("x", "y", "z")
PRIORITIES = ("off", "nice", "realtime")  # protocol.runtime: what each asks the OS for
PROFILES = ("trapezoid", "jerk", "snap", "poly5", "poly7", "poly9", "hermite3")
# a profile name on the wire and in files: one of PROFILES, hermite3 optionally with its K
PROFILE_RE = r"^(trapezoid|jerk|snap|poly5|poly7|poly9|hermite3(:[0-9]+(\.[0-9]+)?)?)$"
PROFILE_HELP = "trapezoid, jerk, snap, poly5, poly7, poly9 or hermite3[:K] (3 <= K <= 12)"


def profile_error(name: Any) -> str | None:
    """Why ``name`` is not a profile name (None when it is one)."""
    if not isinstance(name, str) or not re.match(PROFILE_RE, name):
        return f"unknown profile {name!r} (one of {PROFILE_HELP})"
    if ":" in name and not 3 <= float(name.split(":")[1]) <= 12:
        return f"profile {name!r}: K must lie in [3, 12]"
    return None
BLENDS = ("lookahead", "superposition", "polynomial", "none")

_AXIS = {"travel_min": -150.0, "travel_max": 150.0, "steps_per_rev": 1600,
         "screw_lead": 10.0, "velocity": 50.0, "acceleration": 1500.0, "jerk": 5000.0,
         "snap": 60000.0}
# Homing per axis, LinuxCNC's [JOINT_n] keys (docs/manual.md "Homing"): the search toward
# the home switch (its sign is the direction; 0: the axis homes where it stands), the
# latch move (same sign: back off, then approach again slowly and latch where the switch
# closes; opposite sign: leave it slowly and latch where it opens), the machine
# coordinate of the latch point (HOME_OFFSET), where the axis goes after (HOME) and how
# fast (0: jog_velocity), and the order (HOME_SEQUENCE: lower first).
# (offset "": the simulated switch's latch point; home "": offset, the axis stays by it)
_HOMING_AXIS = {"search_velocity": 10.0, "latch_velocity": 1.0, "final_velocity": 0.0,
                "offset": "", "home": 0.0, "sequence": 1}
HOMING_KEYS = tuple(_HOMING_AXIS)
# The plant of each axis (hardware_sim.plant): the carriage follows the commanded (step)
# position through a second-order mode, the motor against its magnetic stiffness and the
# axis's inertia, and an optional second, structural mode (frequency 0 = none).  X is the
# lighter axis; Y carries the gantry.  Lag at 50 mm/s: Σ 2ζ/ω·v = 48 µm (X), 56 µm (Y).
# Its home switch: ``home_switch_inset`` mm inside the travel's ``home_switch_side`` end
# ("max" or "min"), closed from there outward, open again only ``home_hysteresis`` back;
# ``power_on``: where the carriage stands when the machine is switched on (machine
# coordinates; the controller counts from 0 there).
_SWITCH = {"home_switch_inset": 5.0, "home_switch_side": "max", "home_hysteresis": 0.05,
           "power_on": 0.0}
_PLANT = {"x": {"frequency": 120.0, "damping": 0.35, "mode2_frequency": 400.0,
                "mode2_damping": 0.05, **_SWITCH},
          "y": {"frequency": 90.0, "damping": 0.30, "mode2_frequency": 320.0,
                "mode2_damping": 0.05, **_SWITCH},
          "z": {"frequency": 150.0, "damping": 0.40, "mode2_frequency": 0.0,
                "mode2_damping": 0.05, **_SWITCH}}
DEFAULTS: dict[str, Any] = {
    "machine": {"name": "sim", "control_period": 125e-6, "buffer_entries": 512,
                "frame_entries": 128, "fast_frame_entries": 2048, "link_frames": 32,
                "profile": "snap", "rapid_profile": "", "rapid_velocity": 50.0, "jog_velocity": 20.0,
                "tolerance": 0.1, "blend": "lookahead", "soft_limits": True,
                "priority": "nice", "program_dirs": [], "parameter_file": "",
                "subroutine_path": [], "tool_table": ""},
    "limits": {"velocity": 50.0, "acceleration": 1500.0, "jerk": 5000.0, "snap": 60000.0},
    "axes": {"x": dict(_AXIS), "y": dict(_AXIS),
             "z": dict(_AXIS, travel_min=-50.0, travel_max=50.0)},
    # required: programs are refused until every axis is homed, soft limits hold only on
    # homed axes, and the simulator never places the carriage (a program starts where
    # the machine stands). false (the thesis prototype): the machine starts homed and a
    # program's origin places the simulated carriage there (docs/manual.md "Homing").
    "homing": {"required": False,
               **{n: dict(_HOMING_AXIS) for n in ("x", "y")},
               "z": dict(_HOMING_AXIS, home="", sequence=0)},
    "plant": {"switch_overtravel": 1.0, "settle_time": 0.1,
              **{n: dict(v) for n, v in _PLANT.items()}},
    "encoders": {"axes": ["x", "y"], "lines": 400, "rate": 1000.0, "decoder_rate": 1.0e6},
    # access (docs/scripting.md "Access"): mode "client" joins a router at the endpoint
    # (processes on several hosts); user/password authenticate this process, credentials
    # (a user:password file) is what it checks others against, and with operators listed
    # every other user may read and query but not command (a zenoh ACL on each process)
    "bus": {"endpoint": "tcp/127.0.0.1:7447", "lease_ms": 3000, "mode": "peer",
            "user": "", "password": "", "credentials": "", "operators": [],
            "tls_ca": "", "tls_cert": "", "tls_key": ""},
}


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Axis:
    name: str
    travel_min: float
    travel_max: float
    steps_per_rev: int
    screw_lead: float
    velocity: float
    acceleration: float
    jerk: float
    snap: float

    @property
    def steps_per_mm(self) -> float:
        return self.steps_per_rev / self.screw_lead

    @property
    def limits(self) -> tuple[float, float, float, float]:
        return (self.velocity, self.acceleration, self.jerk, self.snap)


@dataclass(frozen=True)
class MachineConfig:
    data: dict[str, Any]  # the validated, merged tree (also what is sent and recorded)
    source: str

    @property
    def name(self) -> str:
        return self.data["machine"]["name"]

    @property
    def control_period(self) -> float:
        return self.data["machine"]["control_period"]

    @functools.cached_property
    def axes(self) -> tuple[Axis, ...]:
        """Built once (the planner asks for them per block)."""
        return tuple(Axis(n, **self.data["axes"][n]) for n in AXIS_NAMES)

    @property
    def path_limits(self) -> tuple[float, float, float, float]:
        lim = self.data["limits"]
        return (lim["velocity"], lim["acceleration"], lim["jerk"], lim["snap"])

    @property
    def encoder_axes(self) -> list[str]:
        return list(self.data["encoders"]["axes"])

    def plant_modes(self, axis: str) -> list[tuple[float, float]]:
        """(natural frequency Hz, damping) of each mode of ``axis``'s plant, in series."""
        p = self.data["plant"][axis]
        modes = [(p["frequency"], p["damping"])]
        if p["mode2_frequency"] > 0:
            modes.append((p["mode2_frequency"], p["mode2_damping"]))
        return modes

    def counts_per_mm(self, axis: str) -> float:
        return 4 * self.data["encoders"]["lines"] / self.data["axes"][axis]["screw_lead"]

    def frame_entries(self, speed: float) -> int:
        """Entries per step frame: small in real time (lag), large at full speed (rate);
        a clock ``speed`` times real time gets frames ``speed`` times larger, so the link
        holds the same wall time."""
        m = self.data["machine"]
        if speed <= 0:
            return m["fast_frame_entries"]
        return min(m["fast_frame_entries"], m["frame_entries"] * max(1, math.ceil(speed)))

    def homing(self, axis: str) -> dict[str, Any]:
        """``axis``'s homing keys (``[homing.<axis>]``)."""
        return self.data["homing"][axis]

    @property
    def homing_required(self) -> bool:
        return self.data["homing"]["required"]

    def soft_travel(self) -> list[tuple[float, float]] | None:
        """Each axis's travel, where programs must stay (None: soft limits off)."""
        if not self.data["machine"]["soft_limits"]:
            return None
        return [(a.travel_min, a.travel_max) for a in self.axes]

    def frame_window(self, speed: float, link_frames: int | None = None) -> int:
        """Step frames in flight: the ring's worth plus the link FIFO ahead of it
        (``link_frames`` of it; default ``machine.link_frames``)."""
        m = self.data["machine"]
        link = m["link_frames"] if link_frames is None else link_frames
        return -(-m["buffer_entries"] // self.frame_entries(speed)) + link

    def public(self) -> dict[str, Any]:
        """The tree as it may be shown and recorded: the bus password replaced."""
        out = copy.deepcopy(self.data)
        if out["bus"]["password"]:
            out["bus"]["password"] = "(set)"
        return out

    def relative_path(self, given: str) -> Path:
        """A path of the machine file: relative to the file's folder."""
        path = Path(given)
        if not path.is_absolute() and not self.source.startswith("<"):
            path = Path(self.source).resolve().parent / path
        return path

    def subroutine_dirs(self, program: str | None, extra: list[Path] = ()) -> list[Path]:
        """Where ``o<name> call`` looks for ``name.ngc`` (LinuxCNC: PROGRAM_PREFIX, then
        SUBROUTINE_PATH): the program's own folder, ``extra``, then
        ``machine.subroutine_path``."""
        dirs = [Path(program).resolve().parent] if program and Path(program).is_file() else []
        return dirs + list(extra) + [self.relative_path(d)
                                     for d in self.section("machine")["subroutine_path"]]

    @property
    def tool_table(self) -> Path | None:
        """``machine.tool_table``: the machine's tool table (None: the machine has none)."""
        given = self.section("machine")["tool_table"]
        return self.relative_path(given) if given else None

    def section(self, name: str) -> dict[str, Any]:
        return self.data[name]


def _number(where: str, value: Any, *, positive: bool = True, integer: bool = False) -> Any:
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or not math.isfinite(value) \
            or (positive and value <= 0):
        kind = "a positive integer" if integer else ("a positive number" if positive
                                                       else "a number")
        raise ConfigError(f"{where} must be {kind}, got {value!r}")
    return value if integer else float(value)


def _merge(base: dict, user: dict, where: str, src: str) -> dict:
    out = copy.deepcopy(base)
    for k, v in user.items():
        path = f"{where}.{k}" if where else k
        if k not in base:
            raise ConfigError(f"{src}: unknown key '{path}'")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{src}: '{path}' must be a table")
            out[k] = _merge(base[k], v, path, src)
        else:
            out[k] = v
    return out


def _validate(d: dict, src: str) -> None:
    """Every section of a machine tree checked (numbers converted in place); the first
    problem raised as a ConfigError naming the file and the key."""
    for check in (_validate_machine, _validate_axes, _validate_plant, _validate_homing,
                  _validate_encoders, _validate_bus):
        check(d, src)


def _validate_machine(d: dict, src: str) -> None:
    m = d["machine"]
    if not isinstance(m["name"], str) or not m["name"].replace("_", "").replace("-", "") \
            .isalnum():
        raise ConfigError(f"{src}: machine.name must be letters, digits, '_' or '-', "
                          f"got {m['name']!r}")
    for k in ("control_period", "rapid_velocity", "jog_velocity"):
        m[k] = _number(f"{src}: machine.{k}", m[k])
    m["tolerance"] = _number(f"{src}: machine.tolerance", m["tolerance"], positive=False)
    if m["tolerance"] < 0:
        raise ConfigError(f"{src}: machine.tolerance must be >= 0, got {m['tolerance']!r}")
    for k in ("buffer_entries", "frame_entries", "fast_frame_entries", "link_frames"):
        _number(f"{src}: machine.{k}", m[k], integer=True)
    if not isinstance(m["soft_limits"], bool):
        raise ConfigError(f"{src}: machine.soft_limits must be true or false, got "
                          f"{m['soft_limits']!r}")
    for key in ("program_dirs", "subroutine_path"):
        if not isinstance(m[key], list) or not all(isinstance(d, str) and d for d in m[key]):
            raise ConfigError(f"{src}: machine.{key} must be a list of folders, got "
                              f"{m[key]!r}")
    if not isinstance(m["parameter_file"], str):
        raise ConfigError(f"{src}: machine.parameter_file must be a path (\"\": in the log "
                          f"folder), got {m['parameter_file']!r}")
    if not isinstance(m["tool_table"], str):
        raise ConfigError(f"{src}: machine.tool_table must be a path (\"\": no tool table), "
                          f"got {m['tool_table']!r}")
    if m["priority"] not in PRIORITIES:
        raise ConfigError(f"{src}: machine.priority must be one of {', '.join(PRIORITIES)}, "
                          f"got {m['priority']!r}")
    if m["blend"] not in BLENDS:
        raise ConfigError(f"{src}: machine.blend must be one of {', '.join(BLENDS)}, "
                          f"got {m['blend']!r}")
    for key in ("profile", "rapid_profile"):
        problem = profile_error(m[key]) if m[key] or key == "profile" else None
        if problem:
            raise ConfigError(f"{src}: machine.{key}: {problem}")


def _validate_axes(d: dict, src: str) -> None:
    for k in d["limits"]:
        d["limits"][k] = _number(f"{src}: limits.{k}", d["limits"][k])
    for name, ax in d["axes"].items():
        for k in ax:
            if k == "steps_per_rev":
                _number(f"{src}: axes.{name}.{k}", ax[k], integer=True)
            else:
                ax[k] = _number(f"{src}: axes.{name}.{k}", ax[k],
                                positive=not k.startswith("travel"))
        if ax["travel_min"] >= ax["travel_max"]:
            raise ConfigError(f"{src}: axes.{name}.travel_min must be below travel_max")


def _validate_plant(d: dict, src: str) -> None:
    plant = d["plant"]
    plant["switch_overtravel"] = _number(f"{src}: plant.switch_overtravel",
                                         plant["switch_overtravel"], positive=False)
    plant["settle_time"] = _number(f"{src}: plant.settle_time", plant["settle_time"],
                                   positive=False)
    if plant["switch_overtravel"] < 0 or plant["settle_time"] < 0:
        raise ConfigError(f"{src}: plant.switch_overtravel and plant.settle_time must be "
                          ">= 0")
    for name in AXIS_NAMES:
        for k, v in plant[name].items():
            if k == "home_switch_side":
                if v not in ("min", "max"):
                    raise ConfigError(f"{src}: plant.{name}.home_switch_side must be 'min' or "
                                      f"'max', got {v!r}")
                continue
            plant[name][k] = _number(f"{src}: plant.{name}.{k}", v,
                                     positive=k not in ("mode2_frequency", "power_on",
                                                        "home_switch_inset"))
        ax, p = d["axes"][name], plant[name]
        lo, hi = ax["travel_min"] - plant["switch_overtravel"], \
            ax["travel_max"] + plant["switch_overtravel"]
        if not 0 <= p["home_switch_inset"] < ax["travel_max"] - ax["travel_min"]:
            raise ConfigError(f"{src}: plant.{name}.home_switch_inset must lie in [0, the "
                              f"travel's length), got {p['home_switch_inset']!r}")
        if not lo < p["power_on"] < hi:
            raise ConfigError(f"{src}: plant.{name}.power_on must lie between the limit "
                              f"switches ({lo:g}, {hi:g}), got {p['power_on']!r}")
        if plant[name]["mode2_frequency"] < 0:
            raise ConfigError(f"{src}: plant.{name}.mode2_frequency must be >= 0 (0: no "
                              f"second mode), got {plant[name]['mode2_frequency']!r}")


def home_switch_position(d: dict, axis: str) -> float:
    """Where ``axis``'s simulated home switch closes (machine mm)."""
    p, ax = d["plant"][axis], d["axes"][axis]
    return ax["travel_max"] - p["home_switch_inset"] if p["home_switch_side"] == "max" \
        else ax["travel_min"] + p["home_switch_inset"]


def _validate_homing(d: dict, src: str) -> None:
    h = d["homing"]
    if not isinstance(h["required"], bool):
        raise ConfigError(f"{src}: homing.required must be true or false, got "
                          f"{h['required']!r}")
    for name in AXIS_NAMES:
        a, ax = h[name], d["axes"][name]
        if a["offset"] == "":  # the simulated switch: where it closes, or where it
            # opens again (its hysteresis back) for a latch that leaves it
            p = d["plant"][name]
            leaves = isinstance(a["latch_velocity"], (int, float)) and isinstance(
                a["search_velocity"], (int, float)) and a["latch_velocity"] * a[
                "search_velocity"] < 0
            side = 1.0 if p["home_switch_side"] == "max" else -1.0
            a["offset"] = home_switch_position(d, name) - (side * p["home_hysteresis"]
                                                           if leaves else 0.0)
        if a["home"] == "":
            a["home"] = a["offset"]
        for k in ("search_velocity", "latch_velocity", "final_velocity", "offset", "home"):
            a[k] = _number(f"{src}: homing.{name}.{k}", a[k], positive=False)
        if not isinstance(a["sequence"], int) or isinstance(a["sequence"], bool) \
                or a["sequence"] < 0:
            raise ConfigError(f"{src}: homing.{name}.sequence must be an integer >= 0, got "
                              f"{a['sequence']!r}")
        for k in ("search_velocity", "latch_velocity", "final_velocity"):
            if abs(a[k]) > ax["velocity"]:
                raise ConfigError(f"{src}: homing.{name}.{k} must lie within the axis's "
                                  f"velocity {ax['velocity']:g} mm/s, got {a[k]!r}")
        if a["final_velocity"] < 0:
            raise ConfigError(f"{src}: homing.{name}.final_velocity must be >= 0 (0: the "
                              f"jog velocity), got {a['final_velocity']!r}")
        if a["search_velocity"] and not a["latch_velocity"]:
            raise ConfigError(f"{src}: homing.{name}.latch_velocity must not be 0 when "
                              "search_velocity is not (the latch move finds the switch)")
        if not ax["travel_min"] <= a["home"] <= ax["travel_max"]:
            raise ConfigError(f"{src}: homing.{name}.home must lie in the travel "
                              f"[{ax['travel_min']:g}, {ax['travel_max']:g}], got {a['home']!r}")


def _validate_encoders(d: dict, src: str) -> None:
    enc = d["encoders"]
    if not isinstance(enc["axes"], list) or not set(enc["axes"]) <= set(AXIS_NAMES) \
            or len(set(enc["axes"])) != len(enc["axes"]):
        raise ConfigError(f"{src}: encoders.axes must be distinct names of "
                          f"{', '.join(AXIS_NAMES)}, got {enc['axes']!r}")
    _number(f"{src}: encoders.lines", enc["lines"], integer=True)
    enc["rate"] = _number(f"{src}: encoders.rate", enc["rate"])
    enc["decoder_rate"] = _number(f"{src}: encoders.decoder_rate", enc["decoder_rate"])
    ticks = 1.0 / d["machine"]["control_period"]
    if enc["decoder_rate"] < ticks * (1 - 1e-9):
        raise ConfigError(f"{src}: encoders.decoder_rate must be at least the control rate "
                          f"{ticks:g} Hz, got {enc['decoder_rate']!r}")


def _validate_bus(d: dict, src: str) -> None:
    bus = d["bus"]
    if not isinstance(bus["endpoint"], str) or "/" not in bus["endpoint"]:
        raise ConfigError(f"{src}: bus.endpoint must look like 'tcp/127.0.0.1:7447', "
                          f"got {bus['endpoint']!r}")
    _number(f"{src}: bus.lease_ms", bus["lease_ms"], integer=True)
    if bus["mode"] not in ("peer", "client"):
        raise ConfigError(f"{src}: bus.mode must be 'peer' or 'client' (joining a router), "
                          f"got {bus['mode']!r}")
    for k in ("user", "password", "credentials", "tls_ca", "tls_cert", "tls_key"):
        if not isinstance(bus[k], str):
            raise ConfigError(f"{src}: bus.{k} must be a string, got {bus[k]!r}")
    tls = [k for k in ("tls_ca", "tls_cert", "tls_key") if bus[k]]
    if tls and len(tls) != 3:
        raise ConfigError(f"{src}: bus.tls_ca, bus.tls_cert and bus.tls_key go together "
                          f"(mutual TLS), got only {', '.join(tls)}")
    if tls and not bus["endpoint"].startswith("tls/"):
        raise ConfigError(f"{src}: with bus.tls_* the endpoint must be tls/HOST:PORT, got "
                          f"{bus['endpoint']!r}")
    for k in tls:
        if not Path(bus[k]).is_absolute() and Path(src).is_file():  # beside the file
            bus[k] = str(Path(src).resolve().parent / bus[k])
    if bool(bus["user"]) != bool(bus["password"]):
        raise ConfigError(f"{src}: bus.user and bus.password go together")
    if not isinstance(bus["operators"], list) or \
            not all(isinstance(u, str) and u for u in bus["operators"]):
        raise ConfigError(f"{src}: bus.operators must be a list of user names, got "
                          f"{bus['operators']!r}")
    if bus["operators"] and not bus["credentials"]:
        raise ConfigError(f"{src}: bus.operators needs bus.credentials (who the users are)")
    if bus["credentials"] and not Path(bus["credentials"]).is_absolute() \
            and Path(src).is_file():  # relative to the machine file
        bus["credentials"] = str(Path(src).resolve().parent / bus["credentials"])


def parse_machine(text: str = "", source: str = "<defaults>") -> MachineConfig:
    """Validate TOML ``text`` merged over the defaults."""
    try:
        user = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    data = _merge(DEFAULTS, user, "", source)
    _validate(data, source)
    return MachineConfig(data, source)


def load_machine(path: str | Path | None) -> MachineConfig:
    """The defaults, or the defaults overridden by the TOML file at ``path``."""
    if path is None:
        return parse_machine()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read machine file: {exc.strerror}") from None
    return parse_machine(text, str(p))


def interpreter_files(cfg: MachineConfig, program: str | None, tools: dict,
                      extra: list[Path] = ()) -> dict:
    """What the interpreter reads beside the program (its ``Options``): the tool table's
    ``tools`` (the machine's, or those kept when it names none: then every tool exists)
    and where ``o<name> call`` finds ``name.ngc`` (:meth:`MachineConfig.subroutine_dirs`)."""
    return {"tools": tools, "only_listed_tools": cfg.tool_table is not None,
            "subroutine_file": subroutine_reader(cfg.subroutine_dirs(program, extra))}


MAX_SUBROUTINE_BYTES = 16 * 2**20


def subroutine_reader(dirs: list[Path]):
    """``find(name)``: the (file, text) of ``name.ngc`` in the first of ``dirs`` that has
    it, or None — what :class:`gcode.interpreter.Options` calls for a subroutine the
    program does not define (a file that cannot be read is a ConfigError naming it)."""
    def find(name: str) -> tuple[str, str] | None:
        if not name or "/" in name or "\\" in name or name.startswith("."):
            return None
        for d in dirs:
            path = d / f"{name}.ngc"
            if not path.is_file():
                continue
            if path.stat().st_size > MAX_SUBROUTINE_BYTES:
                raise ConfigError(f"{path}: a subroutine file of more than "
                                  f"{MAX_SUBROUTINE_BYTES} bytes")
            try:
                return str(path), path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise ConfigError(f"{path}: cannot read the subroutine file: {exc}") from None
        return None
    return find
