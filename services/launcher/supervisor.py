"""Start the processes as separate OS processes, watch them, stop them cleanly.

Children get PR_SET_PDEATHSIG so that none outlives a launcher killed without warning; a
child that exits or loses its liveliness token is reported by name.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import threading

from protocol import keys, messages
from protocol.bus import Node, RequestFailed
from protocol.config import ConfigError, MachineConfig, parse_machine
from protocol.errors import ProtocolError
from protocol.messages import Configure, Reply

MODULES = {"interpreter": "services.interpreter", "planner": "services.planner",
           "blender": "services.blender", "executor": "services.executor",
           "hardware_sim": "hardware_sim"}
START_TIMEOUT_S = 30.0


class ProcessDied(RuntimeError):
    def __init__(self, name: str, detail: str) -> None:
        super().__init__(f"process {name} {detail}")
        self.name = name


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Supervisor:
    """The launcher's node (it listens on the endpoint) and its child processes."""

    def __init__(self, cfg: MachineConfig, endpoint: str, machine_file: str | None,
                 log_dir: Path | None = None, record: Path | None = None,
                 record_exclude: list[str] = (), only: list[str] | None = None) -> None:
        self.cfg, self.endpoint, self.machine_file = cfg, endpoint, machine_file
        # the processes to run here (the rest run elsewhere: on another host, joined
        # through a router)
        self.modules = {n: m for n, m in MODULES.items() if only is None or n in only}
        self.record = record  # an MCAP file: a recorder starts first and stops last
        self.record_exclude = list(record_exclude)
        self.node = Node(keys.LAUNCHER, cfg, endpoint, listen=True)
        self._tmp = None if log_dir else tempfile.TemporaryDirectory(prefix="snapcnc-")
        self.log_dir = Path(log_dir or self._tmp.name)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.watching = False
        # a configuration sent (`configure`) waiting for the main thread to restart with it
        # (there, because a child's parent-death signal follows the thread that spawned it)
        self.pending: tuple[MachineConfig, str] | None = None
        self.lock = threading.Lock()

    def __enter__(self) -> "Supervisor":
        self.node.__enter__()
        self.node.on_command("configure", self.configure)
        self.node.announce()
        try:
            self._start_all()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    @staticmethod
    def _env() -> dict:
        root = str(Path(__file__).resolve().parents[2])
        return dict(os.environ, PYTHONPATH=os.pathsep.join(
            [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))

    def _start_all(self) -> None:
        env = self._env()
        if self.record is not None:  # first, so that it hears everything
            self._spawn(keys.RECORDER, "services.recorder", env,
                        ["--out", str(self.record)]
                        + [a for t in self.record_exclude for a in ("--exclude", t)])
            self.node.wait_alive([keys.RECORDER], START_TIMEOUT_S, check=self._check_exited)
        self._start_modules(env)

    def _start_modules(self, env: dict | None = None) -> None:
        env = env or self._env()
        for name, module in self.modules.items():
            self._spawn(name, module, env)
        self.node.wait_alive(self.modules, START_TIMEOUT_S, check=self._check_exited)
        self.watching = True

    # ---- configure: a new machine file at runtime ---------------------------------------
    def configure(self, payload: bytes) -> Reply:
        """Validate the machine file sent, then (machine IDLE) restart every process with
        it (at the next :meth:`check`); the launcher emits ``configured`` when they are
        back."""
        msg = messages.decode(payload, Configure)
        try:
            cfg = parse_machine(msg.toml, "<configure>")
        except ConfigError as exc:
            raise ProtocolError("invalid_field", str(exc), field="toml") from None
        if cfg.name != self.cfg.name or cfg.data["bus"] != self.cfg.data["bus"]:
            raise ProtocolError("refused", "configure: machine.name and [bus] cannot change "
                                "while the machine runs (restart snapcnc up with the file)")
        try:
            state = self.node.request("executor", "motion", timeout=2.0).data["state"]
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError("refused", f"configure: the executor does not answer: {exc}"
                                ) from None
        if state != "idle":
            raise ProtocolError("refused", f"configure is refused in state {state.upper()} "
                                "(allowed in IDLE)", state=state)
        with self.lock:
            if self.pending is not None:
                raise ProtocolError("refused", "configure: a restart is already under way")
            self.pending = (cfg, msg.toml)
        return Reply(True, {"restarting": list(self.modules), "config": cfg.public()})

    def _restart(self, cfg: MachineConfig, text: str) -> None:
        """Every process stopped and started again with ``cfg`` (on the main thread)."""
        try:
            self.watching = False
            path = self.log_dir / "configured.toml"
            path.write_text(text, encoding="utf-8")
            self._stop([p for n, p in self.procs.items() if n in self.modules], 5.0)
            self.cfg, self.machine_file = cfg, str(path)
            self._start_modules()
            self.node.emit("configured", f"every process restarted with the configuration "
                           f"sent ({len(text)} bytes)", data={"config": cfg.public()})
        except Exception as exc:  # reported: `snapcnc up` then stops on the dead process
            self.node.report(f"configure: restart failed: {exc!r}")
            self.watching = True
        finally:
            with self.lock:
                self.pending = None

    def _spawn(self, name: str, module: str, env: dict, extra: list[str] = ()) -> None:
        cmd = [sys.executable, "-m", module, "--endpoint", self.endpoint, *extra]
        if self.machine_file:
            cmd += ["--machine", self.machine_file]
        self.logs[name] = self.log_dir / f"{name}.log"
        with open(self.logs[name], "wb") as log:
            self.procs[name] = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=env, preexec_fn=_die_with_parent)

    def _check_exited(self) -> None:
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                raise ProcessDied(name, f"exited with code {code}{self.tail(name)}")

    def check(self) -> None:
        """Raise ProcessDied if a process exited or lost its liveliness; restart them all
        with a configuration sent (``configure``)."""
        if self.pending is not None:
            self._restart(*self.pending)
        self._check_exited()
        if self.watching:
            alive = self.node.alive_set()
            for name in self.procs:
                if name not in alive:
                    raise ProcessDied(name, f"lost its liveliness token{self.tail(name)}")

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = self.logs[name].read_text(errors="replace").splitlines()[-lines:]
        except OSError:
            return ""
        return ("; its last output:\n  " + "\n  ".join(text)) if text else ""

    @staticmethod
    def _stop(procs: list[subprocess.Popen], grace: float) -> None:
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for proc in procs:
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def pids(self) -> dict[str, int]:
        return {n: p.pid for n, p in self.procs.items()}

    def __exit__(self, *exc: object) -> None:
        self.watching = False
        others = [p for n, p in self.procs.items() if n != keys.RECORDER]
        self._stop(others, 5.0)
        if keys.RECORDER in self.procs:  # last: it records the others going
            self._stop([self.procs[keys.RECORDER]], 30.0)
        self.node.__exit__(None, None, None)
        if self._tmp is not None:
            self._tmp.cleanup()
