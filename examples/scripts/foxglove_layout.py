#!/usr/bin/env python3
"""Write the Foxglove layout of docs/foxglove-layout.json (foxglove-sdk's layouts API):
the 3D panel following the machine frame (the scene, the tool's trail, the frames), the
measured position and the executor's path speed plotted over log time (machine time),
the log, and the status as it comes.  Foxglove: Layouts → Import from file.

    python examples/scripts/foxglove_layout.py [--machine NAME] [OUT.json]
"""
from __future__ import annotations

import argparse
import json
import sys

import foxglove.layouts as fl


def layout(machine: str = "sim") -> fl.Layout:
    status = f"/{machine}/executor/status"
    three_d = fl.ThreeDeePanel(title="machine", config=fl.ThreeDeeConfig(
        follow_tf="machine", follow_mode="follow-none",
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/tool/trail": fl.BaseRendererPosesTopicSettings(visible=True, type="line",
                                                                  line_width=0.5)}))
    measured = fl.PlotPanel(title="measured position, mm", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"/measured.{a}", timestamp_method="receiveTime")
               for a in "xyz"], show_legend=True, x_axis_val="timestamp"))
    speed = fl.PlotPanel(title="commanded velocity per axis, mm/s", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{status}.velocity[{i}]", timestamp_method="receiveTime")
               for i in range(3)], show_legend=True, x_axis_val="timestamp"))
    log = fl.LogPanel(title="log", config=fl.LogConfig(topic_to_render="/log",
                                                       min_log_level=1))
    raw = fl.RawMessagesPanel(title="status", config=fl.RawMessagesConfig(topic_path=status))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=measured), fl.SplitItem(content=speed),
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=2, content=log), fl.SplitItem(content=raw)]))])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2,
                                                                  content=right)]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", nargs="?", help="file to write (default: standard output)")
    p.add_argument("--machine", default="sim", help="the machine's name (topics)")
    args = p.parse_args()
    text = json.dumps(json.loads(layout(args.machine).to_json()), indent=1) + "\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
