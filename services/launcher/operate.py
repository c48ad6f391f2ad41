"""``snapcnc ctl``: the operator's commands to a running machine (``snapcnc up``), from
the shell — the same executor commands a script or the terminal UI sends."""
from __future__ import annotations

import argparse
import json
import sys

from protocol.bus import Node, RequestFailed, resolve_endpoint
from protocol.config import load_machine
from protocol.messages import FeedOverride

COMMANDS = ("start", "hold", "resume", "stop", "estop", "reset", "feed", "motion",
            "position", "time", "version", "config", "states", "command_log",
            "position_log")


def add_parser(sub) -> None:
    ctl = sub.add_parser("ctl", help="send an operator command to a running machine",
                         description="Send one command to the executor of a running "
                         "machine (`snapcnc up`) and print its reply as JSON: "
                         + ", ".join(COMMANDS) + ". A refused command exits 1 naming "
                         "the machine state.")
    ctl.add_argument("name", choices=COMMANDS, metavar="COMMAND",
                     help="one of " + ", ".join(COMMANDS))
    ctl.add_argument("value", nargs="?", type=float,
                     help="feed: the override in percent (0-200)")
    ctl.add_argument("--machine", metavar="FILE", help="machine TOML")
    ctl.add_argument("--endpoint", help="the machine's zenoh endpoint (default: "
                     "$SNAPCNC_ENDPOINT or bus.endpoint)")


def cmd_ctl(args: argparse.Namespace) -> int:
    cfg = load_machine(args.machine)
    if args.name == "feed" and args.value is None:
        print("snapcnc ctl: feed needs the override in percent, e.g. `feed 80`",
              file=sys.stderr)
        return 2
    msg = FeedOverride(args.value / 100.0) if args.name == "feed" else None
    with Node("ctl", cfg, resolve_endpoint(args.endpoint, cfg)) as node:
        try:
            node.wait_alive(["executor"], 10.0)
        except TimeoutError:
            print(f"snapcnc ctl: no executor of machine {cfg.name} answers",
                  file=sys.stderr)
            return 2
        try:
            reply = node.request("executor", args.name, msg, timeout=10.0)
        except RequestFailed as exc:
            e = exc.error
            print(f"snapcnc ctl: {args.name}: {e.message} [{e.code}]", file=sys.stderr)
            return 1
    print(json.dumps(reply.data, indent=1))
    return 0
