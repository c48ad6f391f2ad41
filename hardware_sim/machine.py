"""The coprocessor and its machine, as plain data and functions (no I/O, no clock).

``run(ticks)`` executes up to ``ticks`` control periods from the ring (hardware_sim.ring):
a motion entry moves the axes by its step counts over one period, a dwell entry holds
them for its periods, a spindle, coolant or orientation entry switches its relays at once.  The summed
steps drive each axis's plant (hardware_sim.plant); the carriage drives the encoders
(hardware_sim.encoder), sampled every ``sample_every`` periods; the carriage also meets the
limit switches, just outside the travel, and a switch stops step output at the end of the
period it trips in: ESTOP.  Each axis also has a home switch (:class:`HomeSwitch`): an
input with hysteresis whose every change latches the step counter of that period, as a
coprocessor's capture input does (the controller homes on it).

Two frames: the step counter (the controller's coordinates: a job's origin sets it) and
the machine's own, where the switches are (``shift`` = machine − counter; the carriage
stands at ``power_on`` when switched on, the counter at 0).  A machine that ``places``
(homing not required: the simulation stands in for it) puts the carriage at a job's
origin; one that does not keeps the carriage where it is and only sets the counter.

``stop`` is the e-stop input and the fault path: no step is output after it, the entries
not yet run are dropped, the relays open, the plant keeps moving (a carriage does not
stop dead) and the encoders keep counting it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hardware_sim.encoder import QuadratureEncoder
from hardware_sim.plant import AxisPlant
from hardware_sim.ring import StepRing
from protocol import frames

OK, ESTOP, FAULT = "ok", "estop", "fault"
DWELL_CHUNK = 65536  # periods of a dwell simulated at a time (bounded memory)
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class MachineSpec:
    """What the machine is built of (from the machine TOML)."""
    buffer_entries: int
    period_s: float  # the control period T_s
    steps_per_mm: tuple[float, float, float]
    travel: tuple[tuple[float, float], ...]  # (min, max) mm per axis
    switch_overtravel: float
    modes: tuple[list[tuple[float, float]], ...]  # per axis: (Hz, damping) in series
    encoder_axes: tuple[int, ...]
    counts_per_mm: tuple[float, ...]  # per encoder channel
    sample_every: int  # periods between encoder samples
    decoder_oversample: int  # decoder samples per period
    home_switches: tuple["HomeSwitch", ...] = ()  # per axis (none: no home switches)
    power_on: tuple[float, float, float] = (0.0, 0.0, 0.0)  # machine mm at switch-on
    places: bool = True  # a job's origin places the carriage (else it sets the counter)


@dataclass(frozen=True)
class HomeSwitch:
    """A home switch: closed at or beyond ``position`` toward ``side`` (+1: the travel's
    max end, −1: its min end), open again only ``hysteresis`` back from it."""
    position: float  # machine mm
    side: int
    hysteresis: float

    def closes(self, x: np.ndarray) -> np.ndarray:
        return self.side * (x - self.position) >= 0

    def opens(self, x: np.ndarray) -> np.ndarray:
        return self.side * (x - self.position) < -self.hysteresis


@dataclass
class SwitchInput:
    """One home switch input as the coprocessor sees it: its level and the step counter
    (mm) it latched at its last closing and opening, with how many of each."""
    closed: bool
    closings: int = 0
    openings: int = 0
    closed_at: float | None = None
    opened_at: float | None = None

    def public(self) -> dict:
        return {"closed": self.closed, "closings": self.closings, "openings": self.openings,
                "closed_at": self.closed_at, "opened_at": self.opened_at}


@dataclass
class Ran:
    """What one ``run`` did."""
    ticks: int = 0
    samples: list[np.ndarray] = field(default_factory=list)
    io: list[dict] = field(default_factory=list)  # relay switches, in order
    tripped: str | None = None  # the limit switch that stopped the machine
    edges: list[dict] = field(default_factory=list)  # home switch changes, in order


class Machine:
    def __init__(self, spec: MachineSpec) -> None:
        self.spec = spec
        self.ring = StepRing(spec.buffer_entries)
        self.spm = np.asarray(spec.steps_per_mm, dtype=float)
        self.state, self.reason = OK, ""
        self.latches = 0  # latches so far: the current one's number, while latched
        # (oriented: the spindle stopped and held at orient_angle, degrees: M19, G87)
        self.relays = {"spindle": 0, "ccw": 0, "rpm": 0.0, "flood": 0, "mist": 0,
                       "oriented": 0, "orient_angle": 0.0}
        self.shift = np.asarray(spec.power_on, dtype=float)  # machine − counter, mm
        self.switches = [SwitchInput(bool(sw.closes(np.array([p]))[0])) for sw, p in
                         zip(spec.home_switches, spec.power_on)]
        self.origin_steps = np.zeros(3, dtype=np.int64)
        self.steps = np.zeros(frames.STEP_AXES, dtype=np.int64)
        self.reset_job(np.zeros(3, dtype=np.int64))

    def reset_job(self, origin_steps: np.ndarray) -> None:
        """A new job from ``origin_steps`` (the counter, absolute): the carriage at rest
        there (a machine that places), or where it stood with the counter set to it."""
        s = self.spec
        origin_steps = np.asarray(origin_steps, dtype=np.int64)
        if not s.places:  # the carriage stays: the counter's frame moves under it
            end = self.origin_steps + self.steps[:3]
            self.shift = self.shift + (end - origin_steps) / self.spm
        self.origin_steps = origin_steps
        self.origin_mm = self.origin_steps / self.spm
        self.steps = np.zeros(frames.STEP_AXES, dtype=np.int64)  # summed this job
        self.period = 0  # periods run this job
        self.entries = 0  # entries run this job
        self.dwell_left = 0  # periods left of the dwell entry at the head
        self.dropped = 0  # entries a stop dropped from the ring this job
        self.stop_period: int | None = None  # the last period with steps, after a stop
        self.plants = [AxisPlant(s.modes[i], s.period_s) for i in range(3)]
        self.carriage = self.origin_mm.copy()
        self.encoders = [QuadratureEncoder(c, self.origin_mm[a], s.decoder_oversample)
                         for a, c in zip(s.encoder_axes, s.counts_per_mm)]
        self.counts = np.array([e.count for e in self.encoders], dtype=np.int64)
        self.bounds = np.array([(lo - s.switch_overtravel, hi + s.switch_overtravel)
                                for lo, hi in s.travel]) - self.shift[:, None]  # (counter)

    def machine_position(self) -> list[float]:
        """Where the carriage is in the machine's own frame (mm): what homing finds."""
        return (self.carriage + self.shift).tolist()

    @property
    def illegal(self) -> int:
        return sum(e.illegal for e in self.encoders)

    def write(self, entries: np.ndarray) -> None:
        self.ring.write(entries)

    def stop(self, state: str, reason: str) -> int:
        """Stop step output now (e-stop, a limit switch, a fault): latch ``state``, drop
        the entries not yet run and open the relays; returns the entries dropped."""
        if self.state == OK:
            self.state, self.reason = state, reason
            self.stop_period = self.period
            self.latches += 1
        self.dwell_left = 0
        self.relays.update(spindle=0, ccw=0, rpm=0.0, flood=0, mist=0, oriented=0)
        n = self.ring.flush()
        self.dropped += n
        return n

    def reset(self) -> None:
        """Clear a latched ESTOP or FAULT (the operator's reset)."""
        self.state, self.reason = OK, ""

    def ring_end_period(self) -> int:
        """The period after the last one the ring's entries cover (where the next entry
        written would run): the head dwell's periods left, the others' ticks."""
        ring = self.ring
        idx = (ring.head + np.arange(ring.ready)) % len(ring.slots)
        t = frames.ticks(ring.slots[idx])
        if self.dwell_left and len(t):
            t[0] = self.dwell_left
        return self.period + int(t.sum())

    def run(self, ticks: int) -> Ran:
        """Run up to ``ticks`` periods from the ring; fewer when it runs out of entries."""
        out = Ran()
        while out.ticks < ticks and self.ring.ready and self.state == OK:
            cmd = self.ring.peek_cmd()
            if cmd == frames.CMD_MOTION:
                n = self.ring.motion_run(ticks - out.ticks)
                steps = self.ring.take(n)["steps"].astype(np.int64)
                done = self._advance(steps, out)
                self.ring.release(done)
                self.entries += done
                out.ticks += done
            elif cmd == frames.CMD_DWELL:
                if self.dwell_left == 0:
                    self.dwell_left = int(self.ring.take(1).view(frames.DWELL_ENTRY)["periods"][0])
                k = min(ticks - out.ticks, self.dwell_left, DWELL_CHUNK)
                k = self._advance(np.zeros((k, frames.STEP_AXES), dtype=np.int64), out)
                self.dwell_left -= k
                out.ticks += k
                if self.dwell_left == 0 and self.state == OK:
                    self.ring.release(1)
                    self.entries += 1
            else:
                self._switch(self.ring.take(1))
                self.ring.release(1)
                self.entries += 1
                out.io.append({"period": self.period, **self.relays})
            if out.tripped:
                self.stop(ESTOP, f"hard limit {out.tripped} at period {self.period}")
        return out

    def idle(self, ticks: int) -> Ran:
        """Let the plant run on with no step output (settling after a job or a stop).
        The switches stay live: a carriage that coasts onto one latches ESTOP (the plant
        runs on: it does not stop dead)."""
        out = Ran()
        out.ticks = self._advance(np.zeros((ticks, frames.STEP_AXES), dtype=np.int64), out,
                                  stop_at_switch=False)
        if out.tripped and self.state == OK:
            self.stop(ESTOP, f"hard limit {out.tripped} at period {self.period} (settling)")
        elif out.tripped:
            out.tripped = None  # latched already (a trip or a stop): said then
        return out

    def _switch(self, entry: np.ndarray) -> None:
        if int(entry["cmd"][0]) == frames.CMD_SPINDLE:
            e = entry.view(frames.SPINDLE_ENTRY)[0]
            self.relays.update(spindle=int(e["on"]), ccw=int(e["ccw"]),
                               rpm=float(e["rpm"]) if e["on"] else 0.0, oriented=0)
        elif int(entry["cmd"][0]) == frames.CMD_ORIENT:  # (this spindle reaches its angle
            # at once, as it reaches its speed: the plant models the axes alone)
            e = entry.view(frames.ORIENT_ENTRY)[0]
            self.relays.update(spindle=0, rpm=0.0, oriented=1,
                               orient_angle=float(e["angle"]))
        else:
            e = entry.view(frames.COOLANT_ENTRY)[0]
            self.relays.update(flood=int(e["flood"]), mist=int(e["mist"]))

    def _advance(self, steps: np.ndarray, out: Ran, stop_at_switch: bool = True) -> int:
        """Periods with these step counts (N, 7) through plant, switches and encoders; the
        periods actually run (fewer when a switch trips and ``stop_at_switch``; without
        it — settling, no step output to stop — every period runs and the trip is said)."""
        n = len(steps)
        if n == 0:
            return 0
        summed = self.steps[None, :3] + np.cumsum(steps[:, :3], axis=0)
        saved = [(p.state.copy(), p.last) for p in self.plants]
        carriage = self._carriage(summed)
        outside = (carriage < self.bounds[:, :1]) | (carriage > self.bounds[:, 1:])
        hit = np.flatnonzero(outside.any(axis=0))
        if hit.size:
            axis = int(np.flatnonzero(outside[:, hit[0]])[0])
            side = "+" if carriage[axis, hit[0]] > self.bounds[axis, 1] else "-"
            out.tripped = f"{AXES[axis]}{side}"
            if stop_at_switch:  # step output stops at the end of the period it trips in
                n = int(hit[0]) + 1
                for p, (st, last) in zip(self.plants, saved):
                    p.state, p.last = st, last
                summed = summed[:n]
                carriage = self._carriage(summed)
        self._home_switches(carriage, summed, out)
        self.steps[:3] = summed[-1]
        self.carriage = carriage[:, -1].copy()
        periods = self.period + 1 + np.arange(n)
        if self.encoders:
            counts = np.array([e.run(carriage[a]) for e, a in
                               zip(self.encoders, self.spec.encoder_axes)])
            self.counts = counts[:, -1].copy()
            take = periods % self.spec.sample_every == 0
            if take.any():
                sample = np.zeros(int(take.sum()),
                                  dtype=frames.encoder_sample(len(self.encoders)))
                sample["period"] = periods[take]
                sample["counts"] = counts[:, take].T
                out.samples.append(sample)
        self.period += n
        return n

    def _home_switches(self, carriage: np.ndarray, summed: np.ndarray, out: Ran) -> None:
        """Each home switch's changes over these periods (the carriage in the machine's
        frame), each latching the step counter of its period."""
        for axis, (sw, inp) in enumerate(zip(self.spec.home_switches, self.switches)):
            x = carriage[axis] + self.shift[axis]
            i = 0
            while i < len(x):
                change = (sw.opens(x[i:]) if inp.closed else sw.closes(x[i:]))
                hit = np.flatnonzero(change)
                if not hit.size:
                    break
                i += int(hit[0])
                at = float(self.origin_mm[axis] + summed[i, axis] / self.spm[axis])
                inp.closed = not inp.closed
                if inp.closed:
                    inp.closings, inp.closed_at = inp.closings + 1, at
                else:
                    inp.openings, inp.opened_at = inp.openings + 1, at
                out.edges.append({"axis": AXES[axis], "closed": inp.closed, "at": at,
                                  "period": self.period + 1 + i})
                i += 1

    def _carriage(self, summed: np.ndarray) -> np.ndarray:
        """Carriage positions (3, N), mm absolute, for the summed steps after each period."""
        command = summed.T / self.spm[:, None]
        return np.array([self.origin_mm[i] + p.run(command[i])
                         for i, p in enumerate(self.plants)])
