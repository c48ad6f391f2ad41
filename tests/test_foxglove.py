"""`snapcnc foxglove` on a running machine, read with a WebSocket client speaking
Foxglove's protocol as the Foxglove app does: the server's channels (the recording's),
the status and the 3D scene decoded with the schemas it advertises; read-only for an
observer, the executor's commands as services for an operator."""
from __future__ import annotations

import base64
import json
import re
import signal
import struct
import subprocess
import sys
import time

import jsonschema
import pytest
from websockets.sync.client import connect

from protocol import keys
from protocol.bus import Node
from protocol.config import load_machine
from protocol.messages import LoadProgram
from tests.conftest import ROOT, processes_using
from tests.foxglove_schemas import decode, published_schemas
from tests.test_access import _as, _machine
from tests.test_machine_processes import CFG
from tests.test_processes import _start

pytestmark = pytest.mark.integration
PROGRAM = "G21 G90\nG1 X30 Y10 F3000\nG1 X0 Y0\nM30\n"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _serve(endpoint: str, *extra: str) -> tuple[subprocess.Popen, str]:
    """`snapcnc foxglove --port 0` and the address it says it serves on."""
    proc = subprocess.Popen([sys.executable, "-m", "snapcnc", "foxglove", "--endpoint",
                             endpoint, "--port", "0", *extra], cwd=ROOT,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"served on (ws://127\.0\.0\.1:\d+) \((operator|read-only)\)", line)
    assert m, (line, proc.poll())
    return proc, m.group(1)


def _stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    return out


class Client:
    """A Foxglove WebSocket client: server info, channels as advertised, messages of the
    channels it subscribes to."""

    def __init__(self, url: str) -> None:
        self.ws = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10)
        self.ws.__enter__()  # (closed with the test's processes)
        self.info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.subscribed: dict[int, str] = {}
        self.got: dict[str, list[bytes]] = {}

    def pump(self, seconds: float, until=None) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (until and until()):
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            if isinstance(m, str):
                op = json.loads(m)
                if op["op"] == "serverInfo":
                    self.info = op
                elif op["op"] == "advertise":
                    for ch in op["channels"]:
                        self.channels[ch["topic"]] = ch
                elif op["op"] == "serviceCallFailure":
                    self.got.setdefault("service", []).append(m.encode())
            elif m[0] == 0x01:  # message data: subscription id, log time, payload
                sid, _ = struct.unpack_from("<IQ", m, 1)
                self.got.setdefault(self.subscribed[sid], []).append(m[13:])
            elif m[0] == 0x03:  # service call response
                self.got.setdefault("service", []).append(m)

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sid = len(self.subscribed) + 1
            self.subscribed[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def schema(self, topic: str) -> tuple[str, bytes]:
        ch = self.channels[topic]
        data = ch["schema"]
        return ch["schemaName"], (base64.b64decode(data) if ch["encoding"] == "protobuf"
                                  else data.encode())


def test_a_viewer_receives_the_status_and_the_scene_of_a_running_machine(endpoint):
    up = _start(["snapcnc", "up"], endpoint)
    server = None
    try:
        with Node("script", CFG, endpoint) as node:
            node.wait_alive(keys.PROCESSES, 30)
            server, url = _serve(endpoint)
            client = Client(url)
            status = f"/{CFG.name}/executor/status"
            client.pump(10, lambda: {status, "/scene", "/tf"} <= set(client.channels))
            assert "services" not in client.info["capabilities"]  # read-only
            assert "clientPublish" not in client.info["capabilities"]
            client.subscribe(status, "/scene", "/tf")
            node.request("interpreter", "load", LoadProgram(1, "p.ngc", PROGRAM, "snap", 1.0))
            client.pump(30, lambda: all(any(
                ident in m for m in client.got.get("/scene", [])) for ident in (
                b"program/1/", b"executed/1/", b"travel", b"tool"))
                and bool(client.got.get("/tf")))  # (the travel and the tool repeat every
            # 2 s for viewers that join late; their frames come right after them)
        published = published_schemas()
        name, data = client.schema(status)
        assert name == "snapcnc.status"
        assert len(client.got[status]) >= 5
        for m in client.got[status]:
            jsonschema.validate(json.loads(m), json.loads(data))
        entities = set()
        for topic in ("/scene", "/tf"):
            name, data = client.schema(topic)
            assert name == {"/scene": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransform"}[topic]
            for m in client.got[topic]:
                obj = decode(name, data, m)
                jsonschema.validate(obj, published[name])
                entities |= {e["id"].split("/")[0] for e in obj.get("entities", [])}
        assert {"travel", "tool", "program", "executed"} <= entities
    finally:
        if server is not None:
            out = _stop(server)
            assert re.search(r"\d+ messages served, 0 failed", out), out
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=30)
    assert processes_using(endpoint) == []


def test_only_an_operator_gets_the_machine_s_commands(endpoint, tmp_path):
    """With access control on, the server of an observer offers no services; that of an
    operator offers hold, resume, stop and feed, and a call reaches the executor (which
    answers, here refusing a hold in IDLE)."""
    path = _machine(tmp_path)
    up = _start(["snapcnc", "up", "--machine", str(path)], endpoint)
    servers = []
    try:
        cfg = load_machine(path)
        with Node("operator", _as(cfg, "operator", "op-secret"), endpoint) as op:
            op.wait_alive(keys.PROCESSES, 30)
        for user, password in (("observer", "obs-secret"), ("operator", "op-secret")):
            mine = tmp_path / f"{user}.toml"
            mine.write_text(path.read_text().replace('user = "snapcnc"', f'user = "{user}"')
                            .replace('password = "machine-secret"', f'password = "{password}"'))
            servers.append(_serve(endpoint, "--machine", str(mine)))
        observer, operator = Client(servers[0][1]), Client(servers[1][1])
        observer.pump(5, lambda: observer.info)
        operator.pump(5, lambda: operator.info)
        assert "services" not in observer.info["capabilities"]
        assert "services" in operator.info["capabilities"]
        operator.ws.send(json.dumps({"op": "subscribe", "subscriptions": []}))
        services: dict[str, int] = {}
        deadline = time.monotonic() + 10
        while len(services) < 4 and time.monotonic() < deadline:
            try:
                m = operator.ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(m, str) and json.loads(m)["op"] == "advertiseServices":
                services.update({s["name"]: s["id"] for s in json.loads(m)["services"]})
        assert set(services) == {"hold", "resume", "stop", "feed"}
        # a call: op 0x02, service id, call id, encoding length, encoding, payload
        call = struct.pack("<BIII", 0x02, services["hold"], 7, 4) + b"json" + b"{}"
        operator.ws.send(call)
        operator.pump(10, lambda: operator.got.get("service"))
        (reply,) = operator.got["service"]
        assert b"hold is refused in state IDLE" in reply
    finally:
        for proc, _ in servers:
            _stop(proc)
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=30)
    assert processes_using(endpoint) == []
