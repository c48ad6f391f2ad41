"""The one zenoh adapter every process uses: session, liveliness, commands, motion streams.

Rules learned the hard way (ARCHITECTURE.md, "Motion streams"):

* peers on loopback with multicast scouting off; one process listens on the endpoint and
  the others connect to it (gossip then meshes them directly);
* motion streams are RELIABLE + ``CongestionControl.BLOCK`` with sequence numbers, a credit
  window from consumer to producer and an acknowledged end: ``put()`` returning is not
  delivery, so a producer waits for the end acknowledgement before it may close;
* a short lease (``bus.lease_ms``) so a hung process's token vanishes in about a second;
* every session is closed on exit (an open session keeps the interpreter alive);
* exceptions in zenoh callbacks are caught, logged and answered, never lost.
"""
from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import queue
import socket
import sys
import threading
import time
import traceback
from importlib import metadata
from typing import Any, Callable, Iterable

import zenoh

from protocol import keys, messages
from protocol.access import acl as access_acl, login_from_env, users as users_of
from protocol.config import ConfigError, MachineConfig, load_machine
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import Credit, ErrorReply, Event, Info, StreamEnd
from protocol.runtime import StallProbe, apply_priority, stop_on_signals

ENDPOINT_ENV = "SNAPCNC_ENDPOINT"
log = logging.getLogger("snapcnc")


def software_version() -> str:
    try:
        return metadata.version("snapcnc")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port that is free now (tests, private runs)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def resolve_endpoint(given: str | None, cfg: MachineConfig) -> str:
    """Command line first, then $SNAPCNC_ENDPOINT, then the machine file."""
    return given or os.environ.get(ENDPOINT_ENV) or cfg.section("bus")["endpoint"]


def zenoh_config(endpoint: str, listen: bool, lease_ms: int,
                 access: dict[str, Any] | None = None) -> zenoh.Config:
    """A session on ``endpoint``: a peer on loopback with multicast scouting off (listening
    on the endpoint, or connecting to it and listening on a free port of its host), or
    with ``access["mode"] == "client"`` a client of the router there (several hosts).
    ``access`` (the machine file's ``[bus]``) adds user/password authentication, the
    access control rule set of :func:`acl`, and with ``tls_ca/tls_cert/tls_key`` mutual
    TLS on ``tls/`` endpoints (``examples/make_certs.sh`` makes the files)."""
    access = access or {}
    conf = zenoh.Config()
    client = access.get("mode") == "client"
    conf.insert_json5("mode", '"client"' if client else '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    proto, rest = endpoint.split("/", 1)
    host = rest.rsplit(":", 1)[0]
    own = [] if client else [endpoint] if listen else [f"{proto}/{host}:0"]
    conf.insert_json5("listen/endpoints", json.dumps(own))
    if not listen or client:
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/timeout_ms", "-1")  # keep retrying until the hub is up
    conf.insert_json5("transport/link/tx/lease", str(lease_ms))
    auth = {k: access[k] for k in ("user", "password") if access.get(k)}
    if access.get("credentials"):
        auth["dictionary_file"] = access["credentials"]
    if auth:
        conf.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    if access.get("tls_ca"):  # mutual TLS: every process listens and connects
        tls = {"root_ca_certificate": access["tls_ca"],
               "listen_certificate": access["tls_cert"],
               "listen_private_key": access["tls_key"],
               "connect_certificate": access["tls_cert"],
               "connect_private_key": access["tls_key"], "enable_mtls": True}
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    rules = access_acl(users_of(access["credentials"]), access.get("operators") or []) \
        if access.get("credentials") else None
    if rules is not None:
        conf.insert_json5("access_control", json.dumps(rules))
    return conf


class RequestFailed(RuntimeError):
    """A command answered with an error reply (or not at all)."""

    def __init__(self, error: ErrorReply) -> None:
        super().__init__(f"{error.process or '?'}: {error.code}: {error.message}")
        self.error = error


class StreamBroken(RuntimeError):
    """A stream's peer vanished, a gap appeared, or the process is stopping."""


def no_payload(name: str, payload: bytes) -> None:
    """Refuse a payload sent to a command that takes none."""
    if payload.strip():
        raise ProtocolError(ErrorCode.MALFORMED,
                            f"{name} takes no payload, got {len(payload)} bytes")


class JobFailed(RuntimeError):
    """A stage cannot go on with a job (e.g. an infeasible block); the message says why."""


class Node:
    """One process on the bus: a session, a liveliness token, its commands and events."""

    def __init__(self, process: str, cfg: MachineConfig, endpoint: str, *,
                 listen: bool = False, login: dict[str, str] | None = None) -> None:
        self.process = process
        self.login = login or {}  # the launcher's login for this process (else [bus])
        self.cfg = cfg
        self.machine = cfg.name
        self.endpoint = endpoint
        self.listen = listen
        self.stopping = threading.Event()
        self.commands: dict[str, Callable[[bytes], Any]] = {"info": self._info}
        self.stats: dict[str, Any] = {"errors": 0}
        self._alive: set[str] = set()
        self._alive_cv = threading.Condition()
        self.session: zenoh.Session | None = None
        self._decls: list[Any] = []
        self.options: argparse.Namespace | None = None  # process_main's parsed arguments
        self.probe: StallProbe | None = None

    # ---- lifecycle ------------------------------------------------------------------
    def __enter__(self) -> "Node":
        lease = self.cfg.section("bus")["lease_ms"]
        self.probe = StallProbe().start()
        self.session = zenoh.open(zenoh_config(self.endpoint, self.listen, lease,
                                               {**self.cfg.section("bus"), **self.login}))
        self._decls.append(self.session.liveliness().declare_subscriber(
            keys.alive_any(self.machine), self._guard(self._on_alive), history=True))
        self._decls.append(self.session.declare_queryable(
            keys.command(self.machine, self.process, "*"), self._guard(self._on_query)))
        self.events = self.declare_publisher(keys.events(self.machine, self.process))
        return self

    def announce(self) -> None:
        """Declare the liveliness token: call once every subscriber is in place."""
        self._decls.append(self.session.liveliness().declare_token(
            keys.alive(self.machine, self.process)))

    def __exit__(self, *exc: object) -> None:
        self.stopping.set()
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._decls.clear()
        if self.probe is not None:
            self.probe.stop()
        if self.session is not None:
            self.session.close()
            self.session = None

    # ---- declarations ---------------------------------------------------------------
    def declare_publisher(self, key: str, reliable: bool = True):
        pub = self.session.declare_publisher(
            key, reliability=zenoh.Reliability.RELIABLE,
            congestion_control=(zenoh.CongestionControl.BLOCK if reliable
                                else zenoh.CongestionControl.DROP))
        self._decls.append(pub)
        return pub

    def subscribe(self, key: str, callback: Callable[[zenoh.Sample], None]):
        sub = self.session.declare_subscriber(key, self._guard(callback))
        self._decls.append(sub)
        return sub

    def on_command(self, name: str, handler: Callable[[bytes], Any]) -> None:
        """``handler(payload) -> message``; raise ProtocolError to refuse with a reason."""
        self.commands[name] = handler

    # ---- liveliness -----------------------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = keys.process_of(str(sample.key_expr))
        with self._alive_cv:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            self._alive_cv.notify_all()

    def alive(self, process: str) -> bool:
        with self._alive_cv:
            return process in self._alive

    def alive_set(self) -> set[str]:
        with self._alive_cv:
            return set(self._alive)

    def wait_alive(self, processes: Iterable[str], timeout: float,
                   check: Callable[[], None] | None = None) -> None:
        """Wait for every process's token; ``check`` may raise to abort (a process died)."""
        want = set(processes)
        deadline = time.monotonic() + timeout
        with self._alive_cv:
            while not want <= self._alive:
                if check:
                    check()
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = ", ".join(sorted(want - self._alive))
                    raise TimeoutError(f"no liveliness from {missing} after {timeout:g} s")
                self._alive_cv.wait(min(left, 0.05))

    # ---- commands -------------------------------------------------------------------
    def _on_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        name = key.rsplit("/", 1)[-1]
        try:
            if key != self._command_key(name):  # a wildcard spelling would slip past the
                # access rules, which name keys: a command is asked for by its own key
                raise ProtocolError(ErrorCode.REFUSED, f"commands are addressed by their exact key "
                                    f"({keys.command(self.machine, self.process, 'NAME')}), "
                                    f"not {key!r}")
            handler = self.commands.get(name)
            if handler is None:
                raise ProtocolError(ErrorCode.UNKNOWN_COMMAND, f"{self.process} has no command "
                                    f"{name!r} (it has {', '.join(sorted(self.commands))})")
            payload = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(query.key_expr, messages.encode(handler(payload)))
        except ProtocolError as exc:
            self.report(f"command {name} refused: {exc.code}: {exc.message}", level="warning")
            query.reply_err(messages.encode(messages.error_reply(exc, self.process)))
        except Exception as exc:  # a bug: answer it, keep the process
            self.report(f"command {name} failed: {exc!r}\n{traceback.format_exc()}")
            query.reply_err(messages.encode(ErrorReply("internal", repr(exc), self.process)))

    def _command_key(self, name: str) -> str | None:
        """The exact key of this process's command ``name`` (None for a wildcard)."""
        return keys.command(self.machine, self.process, name) if keys.is_name(name) else None

    def _info(self, payload: bytes) -> Info:
        no_payload("info", payload)
        stats = dict(self.stats)
        if self.probe is not None:
            stats["stalls"] = self.probe.report()
        return Info(self.process, software_version(), os.getpid(), stats)

    def request(self, process: str, name: str, msg: Any = None, timeout: float = 10.0) -> Any:
        """Send a command and return its reply message; raise RequestFailed on refusal."""
        payload = messages.encode(msg) if msg is not None else None
        replies = self.session.get(keys.command(self.machine, process, name),
                                   payload=payload, timeout=timeout)
        for reply in replies:
            if reply.ok is not None:
                return messages.decode(reply.ok.payload.to_bytes())
            try:
                err = messages.decode(reply.err.payload.to_bytes(), ErrorReply)
            except ProtocolError:
                err = ErrorReply("internal", reply.err.payload.to_bytes().decode(
                    errors="replace"), process)
            raise RequestFailed(err)
        raise RequestFailed(ErrorReply("timeout", f"no reply to {name} within {timeout:g} s",
                                       process))

    # ---- events and errors ----------------------------------------------------------
    def emit(self, kind: str, message: str, **kw: Any) -> None:
        self.events.put(messages.encode(Event(self.process, kind, message, **kw)))

    def emit_message(self, msg: Any) -> None:
        self.events.put(messages.encode(msg))

    def report(self, message: str, level: str = "error", **kw: Any) -> None:
        """Log a problem and publish it as an event; never raises."""
        getattr(log, level)("%s: %s", self.process, message)
        if level == "error":
            self.stats["errors"] += 1
        try:
            self.emit(level, message.splitlines()[0], **kw)
        except Exception:  # the session may be closing
            pass

    def _guard(self, fn: Callable[..., None]) -> Callable[..., None]:
        """Zenoh prints and swallows callback exceptions: catch and report them instead."""
        def wrapped(*args: Any) -> None:
            try:
                fn(*args)
            except Exception as exc:
                self.report(f"callback {getattr(fn, '__name__', fn)} failed: {exc!r}\n"
                            f"{traceback.format_exc()}")
        return wrapped


# ---- motion streams -----------------------------------------------------------------

class StreamSender:
    """Producer end of a motion stream: sequenced, credited, with an acknowledged end.

    Item 0 of each job (its ``JobStart``) is repeated until the consumer credits it, so a
    stream never starts into a subscriber that is not there yet; after that the window
    bounds what is in flight and ``finish`` waits for the consumer's end acknowledgement.
    """

    def __init__(self, node: Node, topic: str, window: int) -> None:
        self.node, self.topic, self.window = node, topic, window
        self.consumer = keys.STREAMS[topic][1]
        self.pub = node.declare_publisher(keys.stream(node.machine, topic))
        node.subscribe(keys.credit(node.machine, topic), self._on_credit)
        self.cv = threading.Condition()
        self.job: int | None = None
        self.sent = 0
        self.consumed = 0
        self.ack: dict | None = None

    def _on_credit(self, sample: zenoh.Sample) -> None:
        c = messages.decode(sample.payload.to_bytes(), Credit)
        with self.cv:
            if c.job == self.job:
                self.consumed = max(self.consumed, c.consumed)
                if c.end:
                    self.ack = c.summary
                self.cv.notify_all()

    def _check(self, what: str) -> None:
        if self.node.stopping.is_set():
            raise StreamBroken(f"{self.topic}: stopping while waiting for {what}")
        if not self.node.alive(self.consumer):
            raise StreamBroken(f"{self.topic}: {self.consumer} is gone while waiting for "
                               f"{what}")

    def _wait(self, ready: Callable[[], bool], what: str) -> None:
        if self.sent == 0:  # (an item sent before the consumer took the start would
            # look to it like the start repeated, and be dropped)
            raise StreamBroken(f"{self.topic}: job {self.job}: the stream never began "
                               f"(sending or ending it before its start was taken)")
        with self.cv:
            while not ready():
                self._check(what)
                self.cv.wait(0.1)

    def begin(self, first: Any, handshake_s: float = 0.1) -> None:
        """Start a job's stream with its first message (seq 0), repeated until credited."""
        with self.cv:
            self.job, self.sent, self.consumed, self.ack = first.job, 0, 0, None
        payload = messages.encode(first, seq=0)
        while True:
            self.pub.put(payload)
            with self.cv:
                if self.cv.wait_for(lambda: self.consumed >= 1, timeout=handshake_s):
                    break
            self._check("the handshake")
        self.sent = 1

    def send(self, payload: bytes | Callable[[int], bytes]) -> None:
        """Send one item; ``payload`` may be built from the sequence number it gets."""
        self._wait(lambda: self.sent < self.consumed + self.window, "credit")
        self.pub.put(payload(self.sent) if callable(payload) else payload)
        self.sent += 1

    def send_message(self, msg: Any) -> None:
        self.send(lambda seq: messages.encode(msg, seq=seq))

    def finish(self, error: str | None = None,
               verify: Callable[[dict], str | None] | None = None) -> dict:
        """Send the end (with why the job ended early, if it did) and wait until the
        consumer acknowledges every item.  ``verify(summary)`` may refuse an
        acknowledgement that does not match what the consumer really did (a reason: it
        is reported and the real one awaited)."""
        self._wait(lambda: self.sent < self.consumed + self.window, "credit")
        self.pub.put(messages.encode(StreamEnd(self.job, self.sent, self.sent, error)))
        while True:
            self._wait(lambda: self.ack is not None, "the end acknowledgement")
            ack = dict(self.ack)
            refused = verify(ack) if verify is not None else None
            if refused is None:
                return ack
            self.node.report(f"{self.topic}: job {self.job}: an end acknowledgement "
                             f"refused: {refused}", job=self.job)
            with self.cv:
                if self.ack == ack:
                    self.ack = None


class StreamReceiver:
    """Consumer end of a motion stream: in-order items, duplicates dropped, gaps raised.

    The consumer calls :meth:`done` once it has *processed* an item; credits follow from
    that, so back-pressure runs from the machine clock up to the interpreter.
    """

    def __init__(self, node: Node, topic: str, window: int,
                 decode: Callable[[bytes], Any]) -> None:
        self.node, self.topic, self.window, self.decode = node, topic, window, decode
        self.q: queue.Queue = queue.Queue()
        self.credit_pub = node.declare_publisher(keys.credit(node.machine, topic))
        node.subscribe(keys.stream(node.machine, topic), self._on_sample)
        self.job: int | None = None
        self.expected = 0
        self.credited = 0
        self.duplicates = 0
        self.received = 0
        self.credit_every = 0  # items per credit; 0: a quarter of the window
        self.last_arrival = self.room_opened = time.monotonic()
        self.ended: int | None = None  # the last job whose end arrived (taken or not)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.last_arrival = time.monotonic()
        try:
            item = self.decode(sample.payload.to_bytes())
            if isinstance(item, StreamEnd):
                self.ended = item.job
            self.q.put(item)
        except ProtocolError as exc:
            self.node.report(f"{self.topic}: dropped a bad item: {exc.code}: {exc.message}")

    def _full(self) -> bool:
        """The producer has sent all the window allows."""
        return self.expected + self.q.qsize() >= self.credited + self.window

    def idle_for(self) -> float:
        """Seconds the producer has left room unused: since its last item came, or since
        a credit gave room to a full window (0 while the window is full, or once the
        job's end came: it has nothing to send)."""
        if self._full() or self.ended == self.job:
            return 0.0
        return time.monotonic() - max(self.last_arrival, self.room_opened)

    def waiting(self) -> int:
        """Items arrived and not taken yet (what the link holds)."""
        return self.q.qsize()

    def next(self, timeout: float | None = None) -> Any | None:
        """The next in-order item, or None after ``timeout`` seconds with nothing new."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                item = self.q.get(timeout=left)
            except queue.Empty:
                return None
            if item.job != self.job:
                if item.seq != 0:
                    self.node.report(f"{self.topic}: item {item.seq} of job {item.job} "
                                     f"without its start, dropped", level="warning")
                    continue
                self.job, self.expected, self.credited = item.job, 0, 0
            if item.seq < self.expected:
                self.duplicates += 1
                if item.seq == 0:  # the producer's handshake repeats: credit again
                    self._credit(self.credited)
                continue
            if item.seq > self.expected:  # dropped: the stream goes on if the one
                # expected comes (a forged item), else the job's producer waits for credit
                raise StreamBroken(f"{self.topic}: job {item.job} item {item.seq} arrived "
                                   f"but {self.expected} was expected: dropped")
            self.expected += 1
            self.received += 1
            return item

    def done(self, item: Any) -> None:
        """``item`` is processed: return credit (at once for item 0, else every
        ``credit_every`` items, by default in quarters of the window)."""
        n = item.seq + 1
        every = self.credit_every or max(1, self.window // 4)
        if item.seq == 0 or n - self.credited >= every:
            self._credit(n)

    def ack_end(self, end: StreamEnd, summary: dict | None = None) -> None:
        self._credit(end.seq + 1, end=True, summary=summary or {})

    def _credit(self, n: int, end: bool = False, summary: dict | None = None) -> None:
        full = self._full()
        self.credited = n
        if full and not self._full():
            self.room_opened = time.monotonic()
        self.credit_pub.put(messages.encode(Credit(self.job, n, end, summary or {})))


def decode_json_stream(*types: type) -> Callable[[bytes], Any]:
    return lambda payload: messages.decode(payload, types)


def run_stage(node: Node, rx: StreamReceiver, handle: Callable[[Any], dict | None],
              errors: tuple[type[Exception], ...] = (StreamBroken,),
              on_error: Callable[[Any, Exception], None] | None = None,
              downstream: "StreamSender | None" = None,
              idle: Callable[[], None] | None = None) -> None:
    """The loop of a stage between two streams, until the node stops (``idle``: called
    whenever no item came for 0.1 s).

    ``handle(item)`` processes one in-order item and returns, for the stream's end, the
    summary to acknowledge it with.  An error — one of ``errors``, or any other exception,
    reported with its traceback as an internal error — fails the rest of that job: its
    items are credited unhandled and its end is still acknowledged (with the error), so
    nothing upstream waits forever and the process keeps serving; the ``downstream``
    stream of that job, if begun, is ended with the error too, so nothing downstream
    waits forever either (what was sent before it still runs).
    """
    failed: dict[int, str] = {}
    while not node.stopping.is_set():
        try:
            item = rx.next(timeout=0.1)
        except StreamBroken as exc:  # a gap: that item is dropped, the process serves on
            node.report(str(exc), job=rx.job)
            continue
        if item is None:
            if idle is not None:
                try:
                    idle()
                except Exception as exc:  # reported, never the end of the process
                    node.report(f"idle: internal error: {exc!r}\n" + traceback.format_exc())
            continue
        summary: dict | None = None
        if item.job in failed:
            summary = {"error": failed[item.job]}
        else:
            try:
                summary = handle(item)
            except Exception as exc:  # a bug fails the job, never the process
                expected = isinstance(exc, errors)
                failed = {item.job: f"{node.process}: {exc}" if expected else
                          f"{node.process}: internal error: {exc!r}"}
                summary = {"error": failed[item.job]}
                node.report(f"job {item.job}: {failed[item.job]}" + (
                    "" if expected else "\n" + traceback.format_exc()), job=item.job)
                if on_error is not None:
                    on_error(item, exc)
                if downstream is not None and downstream.job == item.job and \
                        downstream.ack is None and downstream.sent > 0:
                    try:
                        downstream.finish(failed[item.job])
                    except StreamBroken as broken:
                        node.report(f"job {item.job}: {broken}", job=item.job)
        if isinstance(item, StreamEnd):
            rx.ack_end(item, summary or {})
        else:
            rx.done(item)


# ---- process entry point ------------------------------------------------------------

def process_main(process: str, start: Callable[[Node], Callable[[], None]],
                 argv: list[str] | None = None,
                 add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
                 ) -> int:
    """Run one process: parse its arguments, open the bus, run until SIGTERM/SIGINT.

    ``start(node)`` declares what the process needs and returns its main loop, which
    must return when ``node.stopping`` is set.
    """
    parser = argparse.ArgumentParser(prog=f"snapcnc service {process}",
                                     description=f"The snapcnc {process} process.")
    parser.add_argument("--machine", help="machine TOML file (defaults: thesis prototype)")
    parser.add_argument("--endpoint", help=f"zenoh endpoint (else ${ENDPOINT_ENV}, "
                        "else bus.endpoint of the machine file)")
    parser.add_argument("--listen", action="store_true",
                        help="listen on the endpoint instead of connecting to it")
    if add_arguments is not None:  # a process's own options (the recorder's file)
        add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s snapcnc %(levelname)s %(message)s")
    try:
        cfg = load_machine(args.machine)
    except ConfigError as exc:
        print(f"snapcnc {process}: {exc}", file=sys.stderr)
        return 2
    # before the session opens: threads started later (zenoh's) inherit the priority
    priority = apply_priority(process, cfg.section("machine")["priority"])
    node = Node(process, cfg, resolve_endpoint(args.endpoint, cfg), listen=args.listen,
                login=login_from_env())
    node.options = args
    node.stats["priority"] = priority
    stop_on_signals(node.stopping)
    with node:
        loop = start(node)
        gc.collect()  # what start-up made lives as long as the process: out of the
        gc.freeze()   # collector's reach (a full collection over it stalled a process
        # 20-90 ms mid-job, longer than the 48 ms a cut leaves the machine; 1 ms after)
        node.announce()
        log.info("%s: up on %s (machine %s, pid %d, priority: %s)", process, node.endpoint,
                 node.machine, os.getpid(), priority)
        loop()
    log.info("%s: stopped", process)
    return 0
