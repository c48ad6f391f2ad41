#!/usr/bin/env python3
"""A recording drawn the way Foxglove shows it with docs/foxglove-layout.json — the 3D
panel (the programmed and the executed path, the travel, the tool where it ended, the
work frame), a Plot panel (``/measured`` over log time) and the Log panel —
from the recording's own Foxglove channels, decoded as Foxglove decodes them (protobuf
with the FileDescriptorSet each channel carries).  For a picture where no browser is.

    python examples/scripts/foxglove_scene.py recordings/butterfly.mcap docs/foxglove-butterfly.png
"""
from __future__ import annotations

import argparse
import json
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

LEVELS = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "FATAL"}


def protobuf_class(schema):
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def read(path: str) -> dict:
    """What the three panels show, from the recording."""
    out = {"lines": [], "tf": {}, "measured": [], "log": [], "travel": None}
    classes: dict[int, object] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            t = message.log_time / 1e9
            if channel.message_encoding == "protobuf":
                cls = classes.get(schema.id) or classes.setdefault(schema.id,
                                                                    protobuf_class(schema))
                msg = cls.FromString(message.data)
            out.setdefault("t0", t)
            t -= out["t0"]
            if channel.topic == "/scene":
                for e in msg.entities:
                    for ln in e.lines:
                        pts = np.array([[p.x, p.y, p.z] for p in ln.points])
                        c = (ln.color.r, ln.color.g, ln.color.b, ln.color.a)
                        out["lines"].append((e.id, ln.type, pts, c))
                    for cube in e.cubes:
                        out["travel"] = (np.array([cube.pose.position.x, cube.pose.position.y,
                                                   cube.pose.position.z]),
                                         np.array([cube.size.x, cube.size.y, cube.size.z]))
            elif channel.topic == "/tf":
                tr = msg.translation
                out["tf"][msg.child_frame_id] = np.array([tr.x, tr.y, tr.z])
            elif channel.topic == "/log":
                out["log"].append(f"{t:8.3f} {LEVELS.get(msg.level, '?'):5} {msg.name}: "
                                  f"{msg.message}")
            elif channel.topic == "/measured":
                m = json.loads(message.data)
                out["measured"].append((t, m["x"], m["y"], m["z"]))
    return out


def draw(seen: dict, out: str, title: str) -> None:
    fig = plt.figure(figsize=(15, 8.5), facecolor="#1e1e24")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.5, 1], height_ratios=[1, 1])
    ax = fig.add_subplot(grid[:, 0], projection="3d", facecolor="#1e1e24",
                         computed_zorder=False)  # (the panes behind, the paths on top)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((0.16, 0.16, 0.19, 1.0))
    for ident, kind, pts, color in seen["lines"]:
        if kind == 2:  # a line list (rapids, dashed): every other step
            for a, b in zip(pts[0::2], pts[1::2]):
                ax.plot(*np.stack([a, b]).T, color=color, lw=0.8)
        else:
            executed = ident.startswith("executed")
            ax.plot(*pts.T, color=color, lw=1.0 if executed else 3.0,
                    alpha=1.0 if executed else 0.45, zorder=3 if executed else 2)
    if seen["travel"] is not None:
        c, size = seen["travel"]
        lo, hi = c - size / 2, c + size / 2
        for x in (lo[0], hi[0]):
            for y in (lo[1], hi[1]):
                ax.plot([x, x], [y, y], [lo[2], hi[2]], color="0.4", lw=0.5)
        for z in (lo[2], hi[2]):
            ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]],
                    [z] * 5, color="0.4", lw=0.5)
    tool = seen["tf"].get("tool", np.zeros(3))
    ax.plot([tool[0]] * 2, [tool[1]] * 2, [tool[2], tool[2] + 30], color="#d0d0da", lw=6,
            solid_capstyle="round")
    work = seen["tf"].get("work", np.zeros(3))
    for i, color in enumerate(("red", "lime", "deepskyblue")):
        ax.plot(*np.stack([work, work + 10 * np.eye(3)[i]]).T, color=color, lw=2)
    ax.set_xlabel("x, mm", color="w")
    ax.set_ylabel("y, mm", color="w")
    ax.set_zlabel("z, mm", color="w")
    ax.tick_params(colors="0.8")
    ax.set_title("3D: /scene, /tf (frames machine, work, tool)", color="w")
    if seen["travel"] is not None:
        pts = np.vstack([p for _, _, p, _ in seen["lines"]])
        span = np.ptp(pts, axis=0).max() / 2 + 5
        mid = (pts.max(axis=0) + pts.min(axis=0)) / 2
        ax.set_xlim(mid[0] - span, mid[0] + span)
        ax.set_ylim(mid[1] - span, mid[1] + span)
        ax.set_zlim(mid[2] - span / 4, mid[2] + span / 4)
    ax.view_init(elev=38, azim=-62)
    plot = fig.add_subplot(grid[0, 1], facecolor="#26262e")
    if seen["measured"]:
        m = np.array(seen["measured"])
        for i, (axis, color) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"))):
            plot.plot(m[:, 0], m[:, 1 + i], color=color, lw=1, label=f"/measured.{axis}")
        plot.legend(loc="upper right", fontsize=8)
    plot.set_title("Plot: /measured.x .y .z (log time = machine time)", color="w")
    plot.set_xlabel("s", color="0.8")
    plot.set_ylabel("mm", color="0.8")
    plot.tick_params(colors="0.8")
    log = fig.add_subplot(grid[1, 1], facecolor="#26262e")
    log.axis("off")
    log.set_title("Log: /log", color="w")
    log.text(0.0, 1.0, "\n".join(line[:90] for line in seen["log"][-14:]), va="top",
             family="monospace", fontsize=8, color="0.85", transform=log.transAxes)
    fig.suptitle(title, color="w")
    fig.tight_layout()
    fig.savefig(out, dpi=80, facecolor=fig.get_facecolor())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("recording")
    p.add_argument("out", help="PNG to write")
    args = p.parse_args()
    seen = read(args.recording)
    if not seen["lines"]:
        print(f"{args.recording}: no /scene channel (recorded before the Foxglove view?)",
              file=sys.stderr)
        return 1
    draw(seen, args.out, f"{args.recording} as Foxglove shows it")
    print(f"{args.out}: {len(seen['lines'])} path pieces, {len(seen['log'])} log lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
