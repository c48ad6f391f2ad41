"""The machine as Foxglove's 3D, Log and Plot panels show it: what the bus's messages
become in Foxglove's own schemas (``foxglove.*``, protobuf, written with ``foxglove-sdk``).

One view serves the recordings (``protocol.recording``) and the live server
(``snapcnc foxglove``), so both carry the same channels.  Frames (``frame_id``):
``machine`` (machine coordinates, mm), ``work`` (the program's zero: G54–G59.3 + G92, from
the interpreter's ``work_offset`` events) and ``tool`` (the commanded tool tip, from the
executor's status at 50 Hz).  Topics:

- ``/scene`` ``foxglove.SceneUpdate``: the travel (a box), the tool (a cylinder standing
  on its tip), the programmed path of each job (from its blocks: feeds blue, rapids
  dashed grey, arcs drawn every 0.5 mm or 5°) and the executed path (the encoder axes
  as measured, the others where the step frames put them; orange), each in pieces that
  never change once sent;
- ``/tf`` ``foxglove.FrameTransform``: machine → work, machine → tool;
- ``/tool/trail`` ``foxglove.PosesInFrame``: the tool's last 2 s;
- ``/log`` ``foxglove.Log``: every event (errors, lost processes and a latched ESTOP or
  FAULT as errors; warnings and a starved trajectory as warnings);
- ``/measured`` (JSON): the measured position at each encoder batch's last sample.

Every message's timestamp is the log time it is written with (machine time).
"""
from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import foxglove.messages as fg

from protocol import frames
from protocol.config import AXIS_NAMES, MachineConfig

SCENE, TF, TRAIL, LOG, MEASURED = "/scene", "/tf", "/tool/trail", "/log", "/measured"
MACHINE, WORK, TOOL = "machine", "work", "tool"
PATH_PIECE_POINTS = 500  # points of a programmed-path entity before the next one starts
PATH_PIECE_S = 0.25  # … or log time since it began: the live view sees the path soon
TRAIL_S = 2.0
FIXTURES_S = 2.0  # the travel, the tool and the work frame again: a viewer that joins late
# (or a recording opened in its middle) shows them within this much log time
ARC_STEP_MM, ARC_STEP_RAD = 0.5, math.radians(5.0)
FEED_COLOR, RAPID_COLOR = (0.2, 0.5, 1.0, 1.0), (0.6, 0.6, 0.6, 0.8)
EXECUTED_COLOR, TOOL_COLOR, TRAVEL_COLOR = (1.0, 0.55, 0.0, 1.0), (0.8, 0.8, 0.85, 0.9), \
    (0.5, 0.5, 0.5, 0.08)
TOOL_DIAMETER, TOOL_LENGTH = 6.0, 30.0  # mm: only the picture of the tool
ERRORS, WARNINGS = {"error", "process_lost"}, {"warning", "starved", "abandoned"}  # event kinds
MEASURED_SCHEMA = {
    "title": "snapcnc.measured", "type": "object",
    "description": "The measured position at the last sample of an encoder batch: the "
                   "encoder axes from their counts, the others as commanded (mm).",
    "properties": {"job": {"type": "integer"}, "period": {"type": "integer"},
                   "x": {"type": "number"}, "y": {"type": "number"},
                   "z": {"type": "number"}},
    "required": ["job", "period", "x", "y", "z"]}


@dataclass(frozen=True)
class ChannelSpec:
    """A channel's schema: name, schema encoding, schema data, message encoding."""
    schema: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str


def _spec(cls) -> ChannelSpec:
    s = cls.get_schema()
    return ChannelSpec(s.name, s.encoding, bytes(s.data), "protobuf")


CHANNELS = {SCENE: _spec(fg.SceneUpdate), TF: _spec(fg.FrameTransform),
            TRAIL: _spec(fg.PosesInFrame), LOG: _spec(fg.Log),
            MEASURED: ChannelSpec("snapcnc.measured", "jsonschema",
                                  json.dumps(MEASURED_SCHEMA).encode(), "json")}


def _stamp(log_ns: int) -> fg.Timestamp:
    return fg.Timestamp(sec=log_ns // 1_000_000_000, nsec=log_ns % 1_000_000_000)


def _color(rgba) -> fg.Color:
    return fg.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _v3(p) -> fg.Vector3:
    return fg.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(p=(0.0, 0.0, 0.0)) -> fg.Pose:
    return fg.Pose(position=_v3(p), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def arc_points(start, end, center, normal, sweep: float) -> np.ndarray:
    """Points along an arc or helix (the block's geometry): every ``ARC_STEP_MM`` or
    ``ARC_STEP_RAD``, the end included, the start not."""
    s, e, c, n = (np.asarray(v, float) for v in (start, end, center, normal))
    r0 = s - c
    radius = float(np.linalg.norm(r0))
    rise = float(np.dot(e - s, n))  # a helix's travel along the normal
    count = max(1, int(math.ceil(max(sweep / ARC_STEP_RAD,
                                     sweep * radius / ARC_STEP_MM))))
    phi = sweep * np.arange(1, count + 1) / count
    b = np.cross(n, r0)
    pts = (c + np.cos(phi)[:, None] * r0 + np.sin(phi)[:, None] * b
           + (phi / sweep)[:, None] * rise * n)
    pts[-1] = e
    return pts


class CommandedPath:
    """Where the step frames put the axes, by control period, over the frames in flight:
    the executed path's axes without an encoder (a frame that a cut re-sends from an
    earlier period replaces what was sent from there)."""

    KEEP_PERIODS = 8192  # kept behind the last period looked up

    def __init__(self, steps_per_mm: np.ndarray) -> None:
        self.spm = steps_per_mm
        self.job: int | None = None
        self.last = np.zeros(3)  # absolute steps after the newest frame
        self.end = 0  # the period after the newest frame
        self.joined: tuple | None = None  # the frames' arrays joined, for lookups
        self.frames: list[tuple[int, np.ndarray, np.ndarray]] = []  # (first period,
        # each entry's first period, absolute steps after each entry)

    def start(self, job: int, origin) -> None:
        if job != self.job:
            self.job, self.frames, self.joined = job, [], None
            self.last = np.rint(np.asarray(origin, float) * self.spm)

    def add(self, fr) -> None:
        if fr.job != self.job or not len(fr.data):
            return
        self.frames = [f for f in self.frames if f[0] < fr.first_period]
        before = self.steps_at(np.array([fr.first_period - 1]))[0] if self.frames \
            else self.last
        d = fr.data
        ticks = frames.ticks(d)
        moved = np.where((d["cmd"] == frames.CMD_MOTION)[:, None],
                         d["steps"][:, :3].astype(np.int64), 0)
        starts = fr.first_period + np.concatenate(([0], np.cumsum(ticks)[:-1]))
        absolute = before + np.cumsum(moved, axis=0)
        self.frames.append((fr.first_period, starts, absolute))
        self.joined = None
        self.last = absolute[-1]
        self.end = fr.first_period + int(ticks.sum())

    def covers(self, job: int, period: int) -> bool:
        """The frames of ``job`` up to ``period`` are here (they travel on another key
        than the encoder batches, so may arrive after them)."""
        return job == self.job and bool(self.frames) and period < self.end

    def steps_at(self, periods: np.ndarray) -> np.ndarray:
        """Absolute steps after the entry running in each period (sorted periods)."""
        if not self.frames:
            return np.tile(self.last, (len(periods), 1))
        if self.joined is None:
            self.joined = (np.concatenate([f[1] for f in self.frames]),
                           np.concatenate([f[2] for f in self.frames]))
        starts, absolute = self.joined
        i = np.searchsorted(starts, periods, side="right") - 1
        out = absolute[np.clip(i, 0, None)]
        return out

    def at(self, periods: np.ndarray) -> np.ndarray:
        """Positions (mm) at ``periods``; frames long behind them are let go."""
        out = self.steps_at(periods) / self.spm
        keep = int(periods[-1]) - self.KEEP_PERIODS
        while len(self.frames) > 1 and self.frames[1][0] <= keep:
            self.frames.pop(0)
            self.joined = None
        return out


class FoxgloveView:
    """Bus messages in, Foxglove messages out (``feed``)."""

    def __init__(self, cfg: MachineConfig) -> None:
        self.cfg = cfg
        self.enc = [AXIS_NAMES.index(a) for a in cfg.encoder_axes]
        self.cpm = np.array([cfg.counts_per_mm(AXIS_NAMES[i]) for i in self.enc])
        self.fixtures_at = 0  # log time the fixtures are due
        self.work = np.zeros(3)
        self.tool = np.zeros(3)
        self.trail: deque = deque()
        self.path: list[np.ndarray] = []  # the programmed piece being gathered
        self.path_key: tuple | None = None  # (job, rapid)
        self.path_since = 0
        self.pieces = 0
        self.last_executed: dict[int, np.ndarray] = {}
        self.commanded = CommandedPath(np.array([a.steps_per_mm for a in cfg.axes]))
        self.measured: deque = deque()  # (encoder batch, its log time) waiting for the
        # step frames of its periods

    # ---- the messages -------------------------------------------------------------------
    @staticmethod
    def _scene(*entities: fg.SceneEntity) -> tuple[str, bytes]:
        return SCENE, fg.SceneUpdate(entities=list(entities)).encode()

    def _lines(self, log_ns: int, ident: str, pts: np.ndarray, rgba, dashed: bool = False,
               thickness: float = 2.0) -> fg.SceneEntity:
        kind = fg.LinePrimitiveLineType.LineList if dashed else fg.LinePrimitiveLineType.LineStrip
        if dashed and len(pts) >= 2:  # every other step of the strip
            pts = np.repeat(pts, 2, axis=0)[1:-1]
        line = fg.LinePrimitive(type=kind, pose=_pose(), thickness=thickness,
                                scale_invariant=True,
                                points=[fg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                        for p in pts], color=_color(rgba))
        return fg.SceneEntity(timestamp=_stamp(log_ns), frame_id=MACHINE, id=ident,
                              lines=[line])

    def _transform(self, log_ns: int, child: str, where) -> tuple[str, bytes]:
        return TF, fg.FrameTransform(
            timestamp=_stamp(log_ns), parent_frame_id=MACHINE, child_frame_id=child,
            translation=_v3(where),
            rotation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)).encode()

    def fixtures(self, log_ns: int) -> list[tuple[str, bytes]]:
        """The travel, the tool's picture, the work frame at zero."""
        travel = np.array([(a.travel_min, a.travel_max) for a in self.cfg.axes], float)
        lo, hi = travel[:, 0], travel[:, 1]
        box = fg.SceneEntity(timestamp=_stamp(log_ns), frame_id=MACHINE, id="travel",
                             cubes=[fg.CubePrimitive(pose=_pose((lo + hi) / 2),
                                                     size=_v3(np.maximum(hi - lo, 1e-3)),
                                                     color=_color(TRAVEL_COLOR))])
        tool = fg.SceneEntity(timestamp=_stamp(log_ns), frame_id=TOOL, id="tool",
                              frame_locked=True, cylinders=[fg.CylinderPrimitive(
                                  pose=_pose((0.0, 0.0, TOOL_LENGTH / 2)),
                                  size=_v3((TOOL_DIAMETER, TOOL_DIAMETER, TOOL_LENGTH)),
                                  bottom_scale=0.3, top_scale=1.0,
                                  color=_color(TOOL_COLOR))])
        return [self._scene(box, tool), self._transform(log_ns, WORK, self.work),
                self._transform(log_ns, TOOL, self.tool)]

    # ---- in ------------------------------------------------------------------------------
    def feed(self, kind: str, msg, log_ns: int) -> list[tuple[str, bytes, int]]:
        """The Foxglove messages one bus message (decoded: a message or a frame) makes:
        (topic, payload, log time) — the measured path at its batch's log time."""
        out: list[tuple] = []
        if log_ns >= self.fixtures_at:
            self.fixtures_at = log_ns + int(FIXTURES_S * 1e9)
            out += self.fixtures(log_ns)
        if self.path and (log_ns - self.path_since > PATH_PIECE_S * 1e9 or kind in (
                "end", "job_report")):
            out.append(self._flush_path(log_ns))
        if kind == "block":
            out += self._block(msg, log_ns)
        elif kind == "status":
            out += self._status(msg, log_ns)
        elif kind == "frame.encoders":
            self.measured.append((msg, log_ns))
        elif kind == "frame.steps":
            self.commanded.add(msg)
        elif kind == "event":
            out += self._event(msg, log_ns)
        elif kind == "job_start":
            self.commanded.start(msg.job, msg.origin)
        # the measured path once the step frames of its periods are here (at a job's end,
        # with what came)
        while self.measured and (kind == "job_report" or self.commanded.covers(
                self.measured[0][0].job, int(self.measured[0][0].data["period"][-1]))):
            batch, measured_ns = self.measured.popleft()
            out += [(topic, data, measured_ns) for topic, data in
                    self._encoders(batch, measured_ns)]
        return [o if len(o) == 3 else (o[0], o[1], log_ns) for o in out]

    def _block(self, b, log_ns: int) -> list[tuple[str, bytes]]:
        if b.kind not in ("rapid", "feed", "arc"):
            return []
        out = []
        key = (b.job, b.kind == "rapid")
        if self.path_key != key and self.path:
            out.append(self._flush_path(log_ns))
        if not self.path:
            self.path_key, self.path_since = key, log_ns
            self.path.append(np.asarray([b.start], float))
        if b.kind == "arc":
            self.path.append(arc_points(b.start, b.end, b.center, b.normal, b.sweep))
        else:
            self.path.append(np.asarray([b.end], float))
        if sum(len(p) for p in self.path) >= PATH_PIECE_POINTS:
            out.append(self._flush_path(log_ns))
        return out

    def _flush_path(self, log_ns: int) -> tuple[str, bytes]:
        job, rapid = self.path_key
        pts = np.concatenate(self.path)
        self.path, self.pieces = [], self.pieces + 1
        ent = self._lines(log_ns, f"program/{job}/{self.pieces}", pts,
                          RAPID_COLOR if rapid else FEED_COLOR, dashed=rapid)
        return self._scene(ent)

    def _status(self, s, log_ns: int) -> list[tuple[str, bytes]]:
        self.tool = np.asarray(s.position, float)
        self.trail.append((log_ns, self.tool))
        while self.trail and self.trail[0][0] < log_ns - TRAIL_S * 1e9:
            self.trail.popleft()
        trail = fg.PosesInFrame(timestamp=_stamp(log_ns), frame_id=MACHINE,
                                poses=[_pose(p) for _, p in self.trail])
        return [self._transform(log_ns, TOOL, self.tool), (TRAIL, trail.encode())]

    def _encoders(self, fr, log_ns: int) -> list[tuple[str, bytes]]:
        if not len(fr.data) or not self.enc:
            return []
        pts = self.commanded.at(fr.data["period"].astype(np.int64)) \
            if fr.job == self.commanded.job else np.tile(self.tool, (len(fr.data), 1))
        # (a jog is a job of the executor's own: no job_start; its axes as the status has)
        pts[:, self.enc] = fr.data["counts"] / self.cpm
        before = self.last_executed.get(fr.job)
        self.last_executed = {fr.job: pts[-1]}
        if before is not None:
            pts = np.vstack([before, pts])
        ent = self._lines(log_ns, f"executed/{fr.job}/{fr.seq}", pts, EXECUTED_COLOR)
        last = {"job": fr.job, "period": int(fr.data["period"][-1]),
                **{a: float(v) for a, v in zip(AXIS_NAMES, pts[-1])}}
        return [self._scene(ent), (MEASURED, json.dumps(last).encode())]

    def _event(self, ev, log_ns: int) -> list[tuple[str, bytes]]:
        out = []
        if ev.kind == "work_offset" and isinstance(ev.data.get("offset"), list):
            self.work = np.asarray(ev.data["offset"], float)
            out.append(self._transform(log_ns, WORK, self.work))
        # (the executor's state events say ``to``, the machine's latches ``state``)
        latched = ev.data.get("to", ev.data.get("state")) in ("estop", "fault")
        level = fg.LogLevel.Error if ev.kind in ERRORS or latched else \
            fg.LogLevel.Warning if ev.kind in WARNINGS else fg.LogLevel.Info
        text = f"{ev.kind}: {ev.message}" + (f" (job {ev.job})" if ev.job is not None else "")
        out.append((LOG, fg.Log(timestamp=_stamp(log_ns), level=level, message=text,
                                name=ev.process, file=str(ev.data.get("file", "")),
                                line=int(ev.line or 0)).encode()))
        return out
