"""Start the processes as separate OS processes, supervise them, stop them cleanly.

Children get PR_SET_PDEATHSIG so that none outlives a launcher killed without warning.
Supervision (:meth:`Supervisor.check`, called by ``up``, ``run`` and the UI's launcher
every 0.2 s): a child that exits is named with its exit status or signal and the last
lines of its log in a ``process_lost`` event — the executor latches FAULT with that
reason — and started again; one whose liveliness token is gone while it still runs
(hung past the lease) is killed first.  ``process_restarted`` follows once it is back;
``reset`` on the executor then returns the machine to IDLE.  A process that dies
:data:`RESTART_LIMIT` times within a minute is not started again (a crash loop: its log
says why), and the machine stays in FAULT.  Logs go to ``logs/<machine>/`` (rotated at
every launch, :data:`KEPT_LOGS` kept) so they outlive the launcher.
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
from protocol.access import login_env, process_logins
from protocol.bus import Node, RequestFailed
from protocol.config import ConfigError, MachineConfig, parse_machine
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import Configure, Reply

MODULES = {"interpreter": "services.interpreter", "planner": "services.planner",
           "blender": "services.blender", "executor": "services.executor",
           "hardware_sim": "services.hardware_sim"}
START_TIMEOUT_S = 30.0
RESTART_LIMIT = 5  # deaths within RESTART_WINDOW_S after which a process stays down
RESTART_WINDOW_S = 60.0
KEPT_LOGS = 5  # a process's log of this launch and of the four before it
LOG_DIR = Path("logs")  # beside recordings/: where `up`, `run` and `tui` keep the logs
LOG_LINES_MAX = 2000


def exit_status(code: int) -> str:
    """A child's return code as an operator reads it."""
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def rotate_logs(folder: Path, name: str) -> None:
    """``name.log`` becomes ``name.log.1`` (and so on, :data:`KEPT_LOGS` in all)."""
    for k in range(KEPT_LOGS - 1, 0, -1):
        older = folder / f"{name}.log{'' if k == 1 else f'.{k - 1}'}"
        if older.exists():
            older.replace(folder / f"{name}.log.{k}")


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
                 record_exclude: list[str] = (), only: list[str] | None = None,
                 keep_parameters: bool = False, program_dir: Path | None = None) -> None:
        self.cfg, self.endpoint, self.machine_file = cfg, endpoint, machine_file
        self.keep_parameters = keep_parameters  # the work offsets outlive this launch
        self.program_dir = program_dir  # the folder of the program given at the start:
        # where its subroutine files are looked for first (then machine.subroutine_path)
        # the processes to run here (the rest run elsewhere: on another host, joined
        # through a router)
        self.modules = {n: m for n, m in MODULES.items() if only is None or n in only}
        self.record = record  # an MCAP file: a recorder starts first and stops last
        self.record_exclude = list(record_exclude)
        # with logins on, each process gets its own (protocol/access.py), when all of
        # them run here (on several hosts they share [bus] user)
        self._secrets = tempfile.TemporaryDirectory(prefix="snapcnc-bus-") \
            if cfg.section("bus")["credentials"] and only is None else None
        self.logins = process_logins(cfg.section("bus")["credentials"],
                                     [keys.LAUNCHER, keys.RECORDER, *self.modules],
                                     Path(self._secrets.name))[1] if self._secrets else {}
        self.node = Node(keys.LAUNCHER, cfg, endpoint, listen=True,
                         login=self.logins.get(keys.LAUNCHER))
        self._tmp = None if log_dir else tempfile.TemporaryDirectory(prefix="snapcnc-")
        self.log_dir = Path(log_dir or self._tmp.name)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._fresh: tempfile.TemporaryDirectory | None = None  # a run's parameter file
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.args: dict[str, tuple[str, list[str]]] = {}  # how each was started
        self.deaths: dict[str, list[float]] = {}  # when each died (crash-loop guard)
        self.restarting: dict[str, str] = {}  # started again, not yet alive: why
        self.hung: set[str] = set()  # killed by the supervisor for a lost token
        self.given_up: dict[str, str] = {}  # crash loops: left down, why
        self.losses: dict[str, str] = {}  # every process lost in this launch: the last why
        self.watching = False
        # a configuration sent (`configure`) waiting for the main thread to restart with it
        # (there, because a child's parent-death signal follows the thread that spawned it)
        self.pending: tuple[MachineConfig, str] | None = None
        self.lock = threading.Lock()

    def __enter__(self) -> "Supervisor":
        self.node.__enter__()
        self.node.on_command("configure", self.configure)
        self.node.on_command("logs", self.logs_command)
        self.node.announce()
        try:
            self._start_all()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    @staticmethod
    def _env() -> dict:
        """The processes' environment: this one's, the project on the path, and numpy's
        BLAS in the calling thread unless said otherwise (its worker threads spin after
        each call and make a call wait for them: latency, not speed, counts here; the
        butterfly planned as fast with one)."""
        root = str(Path(__file__).resolve().parents[2])
        return {"OPENBLAS_NUM_THREADS": "1", **os.environ, "PYTHONPATH": os.pathsep.join(
            [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}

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
        for name in self.modules:
            self.restarting.pop(name, None)
            self.given_up.pop(name, None)
            self.hung.discard(name)
        for name, module in self.modules.items():
            self._spawn(name, module, env, self._interpreter_args()
                        if name == "interpreter" else [])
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
            raise ProtocolError(ErrorCode.INVALID_FIELD, str(exc), field="toml") from None
        if cfg.name != self.cfg.name or cfg.data["bus"] != self.cfg.data["bus"]:
            raise ProtocolError(ErrorCode.REFUSED,
                                "configure: machine.name and [bus] cannot change "
                                "while the machine runs (restart snapcnc up with the file)")
        try:
            state = self.node.request("executor", "motion", timeout=2.0).data["state"]
        except (RequestFailed, TimeoutError) as exc:
            raise ProtocolError(ErrorCode.REFUSED, f"configure: the executor does not answer: {exc}"
                                ) from None
        if state != "idle":
            raise ProtocolError(ErrorCode.REFUSED, f"configure is refused in state {state.upper()} "
                                "(allowed in IDLE)", state=state)
        with self.lock:
            if self.pending is not None:
                raise ProtocolError(ErrorCode.REFUSED, "configure: a restart is already under way")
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

    def _interpreter_args(self) -> list[str]:
        args = ["--parameters", str(self.parameter_file()),
                "--tool-table", str(self.parameter_file().with_name("tools.tbl"))]
        return args + (["--subroutine-dir", str(self.program_dir)] if self.program_dir else [])

    def parameter_file(self) -> Path:
        """The interpreter's parameter file: ``machine.parameter_file`` (relative to the
        machine file), else for a machine that stays up (``up``, ``tui``: the offsets
        outlive it) ``parameters.var`` in its log folder (``logs/<machine>/``), else (a
        ``snapcnc run``, which starts from the same state every time) a new one."""
        given = self.cfg.section("machine")["parameter_file"]
        if not given:
            if self.keep_parameters:
                return self.log_dir / "parameters.var"
            if self._fresh is None:
                self._fresh = tempfile.TemporaryDirectory(prefix="snapcnc-var-")
            return Path(self._fresh.name) / "parameters.var"
        path = Path(given)
        if not path.is_absolute() and self.machine_file:
            path = Path(self.machine_file).resolve().parent / path
        return path

    def _spawn(self, name: str, module: str, env: dict, extra: list[str] = (),
               again: bool = False) -> None:
        cmd = [sys.executable, "-m", module, "--endpoint", self.endpoint, *extra]
        if self.machine_file:
            cmd += ["--machine", self.machine_file]
        self.args[name] = (module, list(extra))
        self.logs[name] = self.log_dir / f"{name}.log"
        if not again:
            rotate_logs(self.log_dir, name)
        with open(self.logs[name], "ab" if again else "wb") as log:
            if again:
                log.write(f"---- {time.strftime('%Y-%m-%d %H:%M:%S')} started again by "
                          f"the launcher ----\n".encode())
                log.flush()
            if name in self.logins:
                env = {**env, **login_env(self.logins[name])}
            self.procs[name] = subprocess.Popen(
                cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=env, preexec_fn=_die_with_parent)

    def _check_exited(self) -> None:
        """While starting: a process that exits is an error (a bad file, a bad option)."""
        for name, proc in self.procs.items():
            code = proc.poll()
            if code is not None:
                raise ProcessDied(name, f"{exit_status(code)}{self.tail(name)}")

    def check(self) -> list[str]:
        """Supervise (see the module text): restart what died or hung, say so on the bus;
        restart everything with a configuration sent (``configure``).  Returns the
        processes found lost in this call."""
        if self.pending is not None:
            self._restart(*self.pending)
        if not self.watching:
            return []
        lost = []
        alive = self.node.alive_set()
        for name, proc in list(self.procs.items()):
            code = proc.poll()
            if code is not None:
                if name not in self.given_up:
                    lost.append(name)
                    self._lost(name, code)
            elif name in self.restarting:
                if name in alive:
                    why = self.restarting.pop(name)
                    self.node.emit("process_restarted", f"{name} is running again (it "
                                   f"{why})", data={"process": name, "status": why})
            elif name not in alive and name not in self.hung:
                self.hung.add(name)  # its token went while it runs: hung past the lease
                proc.kill()
        return lost

    def _lost(self, name: str, code: int) -> None:
        why = exit_status(code)
        if name in self.hung:
            self.hung.discard(name)
            why = f"hung (its liveliness lease ran out) and {why} by the launcher"
        tail = self.tail_lines(name, 15)
        self.losses[name] = why
        now = time.monotonic()
        deaths = [t for t in self.deaths.get(name, []) if now - t < RESTART_WINDOW_S]
        self.deaths[name] = deaths + [now]
        again = len(self.deaths[name]) < RESTART_LIMIT
        self.node.emit("process_lost", f"process {name} {why}; " + (
            "starting it again" if again else
            f"it died {RESTART_LIMIT} times within {RESTART_WINDOW_S:g} s: left down, see "
            f"its log {self.logs[name]}"), data={"process": name, "status": why,
                                                  "log_tail": tail, "restarting": again})
        if again and name == keys.RECORDER:  # its file is kept (`snapcnc recover`);
            # a new one would overwrite it: the recording stops, never the machine
            self.node.emit("error", f"the recording stopped: recorder {why}; the machine "
                           "goes on (the file keeps what was written: snapcnc recover)",
                           data={"process": name, "status": why})
            again = False
        if again:
            module, extra = self.args[name]
            self._spawn(name, module, self._env(), extra, again=True)
            self.restarting[name] = why
        else:
            self.given_up[name] = why

    def tail_lines(self, name: str, lines: int) -> list[str]:
        try:
            return self.logs[name].read_text(errors="replace").splitlines()[-lines:]
        except (OSError, KeyError):
            return []

    def died(self, name: str) -> ProcessDied:
        """The error naming a lost process: how it ended and its last output."""
        return ProcessDied(name, self.losses[name] + self.tail(name))

    def tail(self, name: str, lines: int = 15) -> str:
        text = self.tail_lines(name, lines)
        return ("; its last output:\n  " + "\n  ".join(text)) if text else ""

    def logs_command(self, payload: bytes) -> Reply:
        """``cmd/logs``: the last lines of a process's log (this launch's)."""
        msg = messages.decode(payload, messages.LogsRequest)
        if msg.process not in self.logs:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"logs: no process {msg.process!r} here "
                                f"(there are {', '.join(sorted(self.logs))})",
                                field="process")
        if not 1 <= msg.lines <= LOG_LINES_MAX:
            raise ProtocolError(ErrorCode.INVALID_FIELD, f"logs: lines must be 1 to "
                                f"{LOG_LINES_MAX}, got {msg.lines}", field="lines")
        return Reply(True, {"process": msg.process, "path": str(self.logs[msg.process]),
                            "lines": self.tail_lines(msg.process, msg.lines)})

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
        if self._secrets is not None:
            self._secrets.cleanup()
        if self._fresh is not None:
            self._fresh.cleanup()
