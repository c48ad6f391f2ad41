"""``snapcnc foxglove``: a running machine served to the Foxglove app over Foxglove's
WebSocket protocol (``foxglove-sdk``'s server), with the channels a recording has.

Every bus message of the machine goes through the recorder's ``Transcoder``: on its own
topic as JSON, and as the Foxglove view (``/scene``, ``/tf``, ``/tool/trail``, ``/log``,
``/measured``), stamped with machine time.  Channels appear as their first message
arrives.  Read-only: nothing a client sends reaches the bus — unless the machine's access
control makes this session's user an operator (``[bus] credentials``, ``user`` listed in
``operators``); then the executor's ``hold``, ``resume``, ``stop`` and ``feed`` are
offered as Foxglove services (the request: the command's JSON payload, ``{}`` if it has
none; the response: its reply or error, JSON).  The zenoh callback only queues; one
thread converts and logs, catching and reporting what fails (a message never stops it).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import queue
import sys
import threading
import time

import foxglove
from foxglove.websocket import Capability, MessageSchema, Service, ServiceSchema

from protocol import keys, messages
from protocol.bus import ENDPOINT_ENV, Node, RequestFailed, resolve_endpoint
from protocol.config import MachineConfig, load_machine
from protocol.errors import ProtocolError
from protocol.recording import Transcoder
from protocol.runtime import stop_on_signals

SERVICES = {"hold": None, "resume": None, "stop": None, "feed": messages.FeedOverride}
DEFAULT_PORT = 8765


def add_parser(sub) -> None:
    p = sub.add_parser("foxglove", help="serve the running machine to the Foxglove app",
                       description="Serve the machine on the bus to Foxglove (Open "
                       "connection → Foxglove WebSocket, ws://HOST:PORT) with the channels "
                       "of a recording: the 3D scene, the log, every bus message.  "
                       "Read-only unless the machine's [bus] access makes its user an "
                       "operator.")
    p.add_argument("--machine", metavar="FILE", help="machine TOML (default: the built-in)")
    p.add_argument("--endpoint", help=f"bus endpoint (default: ${ENDPOINT_ENV} or the "
                   "machine file's)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"WebSocket port ({DEFAULT_PORT}; 0 = a free one, printed)")


def as_client(cfg: MachineConfig) -> MachineConfig:
    """The machine file as a client's session uses it: its login only (the dictionary
    and the rule set are the machine's processes', which check this session)."""
    bus = dict(cfg.data["bus"], credentials="", operators=[])
    return dataclasses.replace(cfg, data=dict(cfg.data, bus=bus))


def is_operator(cfg: MachineConfig) -> bool:
    """The machine's access control lists this session's user among its operators."""
    bus = cfg.section("bus")
    return bool(bus["credentials"] and bus["user"] and bus["user"] in bus["operators"])


class LiveView:
    """The bus of one machine, transcoded onto a Foxglove context's channels."""

    def __init__(self, node: Node, context: foxglove.Context) -> None:
        self.node, self.context = node, context
        self.transcoder = Transcoder(node.cfg)
        self.channels: dict[str, foxglove.Channel] = {}
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.logged = self.failed = 0

    def on_sample(self, sample) -> None:
        self.inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _channel(self, w) -> foxglove.Channel:
        s = w.spec
        ch = foxglove.Channel(w.topic, message_encoding=s.message_encoding,
                              schema=foxglove.Schema(name=s.schema, encoding=s.schema_encoding,
                                                     data=s.schema_data),
                              context=self.context, metadata=w.metadata)
        self.channels[w.topic] = ch
        return ch

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                key, payload, wall = self.inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                for w in self.transcoder.convert(key, payload, wall):
                    ch = self.channels.get(w.topic) or self._channel(w)
                    ch.log(w.data, log_time=w.log_ns)
                self.logged += 1
            except Exception as exc:  # one bad message never stops the view
                self.failed += 1
                print(f"snapcnc foxglove: {key}: {exc!r}", file=sys.stderr, flush=True)


def services(node: Node) -> list[Service]:
    """The executor's motion commands as Foxglove services (for an operator only)."""
    def handler(name: str):
        def call(req) -> bytes:
            cls = SERVICES[name]
            try:
                msg = messages.from_obj({"type": cls.TYPE, "v": messages.VERSION,
                                         **json.loads(req.payload or b"{}")}, cls) \
                    if cls is not None else None
                reply = node.request("executor", name, msg)
                return messages.encode(reply)
            except RequestFailed as exc:
                return messages.encode(exc.error)
            except (ValueError, ProtocolError) as exc:
                return json.dumps({"type": "error", "code": "malformed",
                                   "message": str(exc)}).encode()
        return call

    def schema(name: str) -> ServiceSchema:
        cls = SERVICES[name]
        doc = messages.json_schema(cls) if cls is not None else {"type": "object"}
        req = MessageSchema(encoding="json", schema=foxglove.Schema(
            name=f"snapcnc.{name}", encoding="jsonschema", data=json.dumps(doc).encode()))
        return ServiceSchema(name=f"snapcnc.{name}", request=req)

    return [Service(name, schema=schema(name), handler=handler(name)) for name in SERVICES]


def cmd_foxglove(args: argparse.Namespace) -> int:
    cfg = load_machine(args.machine)
    endpoint = resolve_endpoint(args.endpoint, cfg)
    stop = threading.Event()
    stop_on_signals(stop)
    operator = is_operator(cfg)
    with Node("foxglove", as_client(cfg), endpoint) as node:
        if operator:  # its commands are offered once the executor is seen on the bus
            try:  # (a first query from a session just opened may find no route yet)
                node.wait_alive(["executor"], 10.0)
            except TimeoutError:
                print("snapcnc foxglove: no executor on the bus yet: its commands will "
                      "answer once it is up", file=sys.stderr, flush=True)
        context = foxglove.Context()
        view = LiveView(node, context)
        server = foxglove.start_server(
            name=f"snapcnc {cfg.name}", host=args.host, port=args.port, context=context,
            capabilities=[Capability.Services] if operator else [],
            services=services(node) if operator else None)
        node.subscribe(keys.everything(cfg.name), view.on_sample)
        print(f"snapcnc foxglove: machine {cfg.name} on {endpoint} served on "
              f"ws://{args.host}:{server.port} ({'operator' if operator else 'read-only'})",
              flush=True)
        worker = threading.Thread(target=view.run, args=(stop,), daemon=True)
        worker.start()
        stop.wait()
        worker.join(timeout=2)
        server.stop()
    print(f"snapcnc foxglove: {view.logged} messages served, {view.failed} failed",
          flush=True)
    return 0
