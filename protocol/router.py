"""``snapcnc router``: a zenoh router in a Python process, so that the processes of one
machine can run on several hosts (``bus.mode = "client"`` in each host's machine file,
``bus.endpoint`` = one of the router's endpoints) by configuration alone.

It is a plain zenoh router: multicast scouting off, only the endpoints given, and the
machine file's ``[bus]`` credentials and operator access control applied to what
comes in (``protocol.bus.zenoh_config``), the same as on every process."""
from __future__ import annotations

import json
import sys
import threading

import zenoh

from protocol.bus import zenoh_config
from protocol.config import MachineConfig
from protocol.runtime import stop_on_signals


def router_config(cfg: MachineConfig, listen: list[str]) -> zenoh.Config:
    bus = cfg.section("bus")
    conf = zenoh_config(listen[0], True, bus["lease_ms"], dict(bus, mode="peer"))
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", "[]")
    return conf


def run_router(cfg: MachineConfig, listen: list[str]) -> int:
    """Route until SIGINT or SIGTERM."""
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        session = zenoh.open(router_config(cfg, listen))
    except zenoh.ZError as exc:
        print(f"snapcnc router: cannot listen on {', '.join(listen)}: {exc}",
              file=sys.stderr)
        return 2
    with session:
        print(f"snapcnc router: machine {cfg.name}, listening on {', '.join(listen)}; "
              "Ctrl-C to stop", flush=True)
        stop.wait()
    print("snapcnc router: stopped", file=sys.stderr)
    return 0
