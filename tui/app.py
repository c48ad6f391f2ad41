"""``snapcnc tui``: operate a machine from the terminal (Textual), over the same zenoh
interface scripts use.

The screen: program source with the current line and progress, the DRO, the XY
toolpath, jog, health, messages, buttons and a footer of keys.  Telemetry is sampled
at ``REFRESH_HZ`` from the link's latest status (a slow terminal drops telemetry, never
commands); events, the programmed path and command replies arrive as messages posted
from zenoh's threads (``post_message`` is thread-safe).  Motion commands are disabled
while the executor or the machine is not alive.
"""
from __future__ import annotations

import time
from pathlib import Path as FilePath
from typing import Any, Iterable

import numpy as np
from textual import events, on
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, RichLog

from protocol.config import MachineConfig
from protocol.errors import ErrorCode
from protocol.messages import (JOG_JOBS, MDI_NAME, ContinueProgram, Event, FeedOverride, Home,
                               JobReport, Jog, LoadProgram, OptionalStop, RapidOverride,
                               SpindleOverride, TouchOff, new_job_id)
from tui.dialogs import BUSY_STATES, AskLine, ConfirmQuit, OpenProgram, touch_off_words
from tui.keyjog import RUN, STEP, KeyJog
from tui.link import MachineLink, Path, Reply
from tui.panels import JOG_SPEEDS, JOG_STEPS, Dro, Health, JogPanel, SourceView
from tui.toolpath import Toolpath

REFRESH_HZ = 25.0
SHORT_ROWS = 36  # a screen with fewer rows gets the compact layout
NARROW_COLUMNS = 120  # ... with fewer columns, fewer buttons (the footer has every key)
KEY_WATCH_S = 0.02  # how often a continuous jog's key is checked for being up
KEY_STALL_S = 0.1  # a watch this late means the UI stalled: look again at the next one
MANUAL_RPM = 1000.0  # the spindle speed F9/F10 start it at (LinuxCNC's DEFAULT_SPINDLE_SPEED)
MOTION = ("start", "hold", "resume", "stop", "feed", "jog", "optional_stop", "home",
          "touch_off", "load", "spindle_override", "rapid_override")  # disabled without a machine
JOG_KEYS = {"right": ("x", 1), "left": ("x", -1), "up": ("y", 1), "down": ("y", -1),
            "pageup": ("z", 1), "pagedown": ("z", -1)}


class Bus(Message):
    """Something from the bus (an event, a job report, a path block, a command reply)."""

    def __init__(self, item: Any) -> None:
        super().__init__()
        self.item = item


class SnapApp(App):
    """The operator's terminal."""

    TITLE = "snapcnc"
    # the DRO's 36 columns always fit (the right pane never narrower than 38); the
    # source and the toolpath take what is left; on a short screen (``short``: fewer than
    # SHORT_ROWS rows) the health panel is one line and the jog panel's help goes (the
    # footer lists the keys), so the log keeps a few lines at 80×24
    CSS = """
    #left { width: 1fr; min-width: 30; }
    #right { width: 40%; min-width: 38; max-width: 66; }
    #source { height: 11; border: round $primary; text-wrap: nowrap; text-overflow: ellipsis; }
    #dro { height: 12; border: round $primary; text-wrap: nowrap; }
    #path { border: round $primary; }
    #jog { height: 4; border: round $primary; text-wrap: nowrap; text-overflow: ellipsis; }
    #health { height: auto; max-height: 9; border: round $primary; text-wrap: nowrap; }
    #log { height: 1fr; min-height: 3; border: round $primary; }
    #buttons { height: 3; }
    #buttons Button { min-width: 8; margin: 0 1 0 0; }
    .narrow #buttons Button { min-width: 6; margin: 0; padding: 0; }
    .narrow #b-resume, .narrow #b-reset { display: none; }
    #picker { width: 80%; height: 80%; background: $panel; border: thick $primary; }
    .short #source { height: 8; }
    .short #jog { height: 3; }
    """
    # in the footer's order: what stops the machine first, so a narrow screen keeps them
    BINDINGS = [
        Binding("e", "estop", "E-STOP", priority=True),
        Binding("space", "hold_resume", "hold/resume", priority=True),
        Binding("t", "stop", "stop"), Binding("r", "start", "start"),
        Binding("q", "quit", "quit"), Binding("o", "open", "open"),
        Binding("R", "reset", "reset"),
        Binding("plus", "feed(10)", "feed+"), Binding("minus", "feed(-10)", "feed-"),
        Binding("i", "jog_mode", "jog mode"),
        Binding("m", "optional_stop", "M1 stop", show=False), Binding("left_square_bracket", "jog_step(-1)",
                                                      "step-", show=False),
        Binding("right_square_bracket", "jog_step(1)", "step+", show=False),
        Binding("H", "home", "home", show=False),
        Binding("b", "single_block", "single block", show=False),
        Binding("L", "run_from_line", "run from line", show=False),
        Binding("g", "jog_to", "jog to", show=False),
        Binding("comma", "jog_speed(-1)", "jog slower", show=False),
        Binding("full_stop", "jog_speed(1)", "jog faster", show=False),
        Binding("left_parenthesis", "rapid_override(-10)", "rapid-", show=False),
        Binding("right_parenthesis", "rapid_override(10)", "rapid+", show=False),
        Binding("less_than_sign", "spindle_override(-10)", "spindle-", show=False),
        Binding("greater_than_sign", "spindle_override(10)", "spindle+", show=False),
        *[Binding(k, f"manual('{k}')", what, show=False) for k, what in (
            ("f9", "spindle cw"), ("f10", "spindle ccw"), ("f7", "mist"), ("f8", "flood"))],
        Binding("z", "touch_off", "touch off", show=False),
        Binding("f5", "mdi", "MDI", show=False),
        Binding("shift+up", "scroll_log(-1)", "log up", show=False),
        Binding("shift+down", "scroll_log(1)", "log down", show=False),
        *[Binding(k, f"jog('{k}')", f"jog {a}{'+' if d > 0 else '-'}", show=False)
          for k, (a, d) in JOG_KEYS.items()],
    ]

    def __init__(self, cfg: MachineConfig, endpoint: str, *, program: str | None = None,
                 source: str = "machine", root: str = ".") -> None:
        super().__init__()
        self.cfg, self.endpoint, self.source, self.root = cfg, endpoint, source, root
        self.link: MachineLink | None = None
        self.program: tuple[str, str] | None = None  # (path, text)
        self.initial = program
        self.job: int | None = None  # the job of the program loaded from here
        self.retract_stop: Event | None = None  # G88 stopped it for a manual retract: the
        # operator jogs the tool out, then r (start) continues it
        self.refreshes = 0  # screen updates (the benchmark's)
        self.connected = False
        self.losses: dict[str, int] = {}  # times each process was lost (the launcher's word)
        self.replayer = None  # `snapcnc replay` of a recording opened here
        self.quitting = False  # the operator quit while the machine ran: stopping first
        self.keyjog = KeyJog()  # the continuous jogs' keys, held or up
        self.watched = time.monotonic()  # when the keys were last watched
        self.skipped = False  # the last watch was skipped (the UI had stalled)
        self.key_time = time.monotonic()  # when the key being handled came
        self.mdi_history: list[str] = []  # the MDI lines given, oldest first
        self.manual_state = {"spindle": None, "mist": False, "flood": False}  # what the
        # F7-F10 keys last switched (None: spindle off; "cw" / "ccw")

    # ---- layout -----------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header(show_clock=True)
        with Horizontal():
            with Vertical(id="left"):
                yield SourceView(id="source")
                yield Toolpath(id="path")
                with Horizontal(id="buttons"):
                    # (what stops first: a narrow screen cuts the last ones, which the
                    # footer's keys still offer)
                    for name, label in [("estop", "E-STOP e"), ("hold", "Hold ␣"),
                                        ("stop", "Stop t"), ("start", "Start r"),
                                        ("resume", "Resume ␣"), ("reset", "Reset R"),
                                        ("home", "Home H")]:
                        button = Button(label, id=f"b-{name}",
                                        variant="error" if name == "estop" else "default")
                        button.can_focus = False  # Enter must never start (a key, or a click)
                        yield button
            with Vertical(id="right"):
                yield Dro(id="dro")
                yield JogPanel(id="jog")
                yield Health(id="health")
                log = RichLog(id="log", wrap=True, max_lines=500, markup=True, min_width=20)
                log.can_focus = False  # the arrows jog
                yield log
        yield Footer(compact=True)

    def on_resize(self, event) -> None:
        """Short screens keep the log: the health panel on one line, a shorter source."""
        short = event.size.height < SHORT_ROWS
        self.screen_stack[0].set_class(short, "short")
        self.screen_stack[0].set_class(event.size.width < NARROW_COLUMNS, "narrow")
        self.panel(Health).set_class(short, "compact")

    def action_scroll_log(self, lines: int) -> None:
        self.panel(RichLog).scroll_relative(y=lines * 3, animate=False)

    def on_mount(self) -> None:
        self.link = MachineLink(self.cfg, self.endpoint, lambda item: self.post_message(
            Bus(item))).__enter__()
        jp = self.panel(JogPanel)
        jp.speed_index = int(np.argmin([abs(v - self.cfg.section("machine")["jog_velocity"])
                                        for v in JOG_SPEEDS]))
        jp.show()
        self.say(f"connecting to {self.source} {self.cfg.name} on {self.endpoint}")
        if self.initial:  # (a recording switches the link first)
            self.load_file(self.initial)
        self.run_worker(self.link.learn_config, thread=True)

    def on_ready(self) -> None:
        """The screen is up: sample the telemetry from now on."""
        self.set_interval(1.0 / REFRESH_HZ, self.tick)
        self.set_interval(KEY_WATCH_S, self.watch_keys)

    def on_unmount(self) -> None:
        if self.link is not None:
            self.link.__exit__(None, None, None)
        if self.replayer is not None:
            self.replayer.terminate()
            self.replayer.wait(10)

    def panel(self, selector, kind=None):
        """A widget of the main screen (a picker may be on top: ``query_one`` would look
        there)."""
        if not self.screen_stack:  # quitting: the screens are gone (a tick may still run)
            raise NoMatches(f"no screen for {selector}")
        main = self.screen_stack[0]
        return main.query_one(selector) if kind is None else main.query_one(selector, kind)

    # ---- the periodic refresh ---------------------------------------------------------
    def tick(self) -> None:
        try:
            self._tick()
        except NoMatches:
            pass  # the screen is being taken down (quitting)

    def _tick(self) -> None:
        link = self.link
        alive = link.alive()
        connected = alive["executor"] and alive["hardware_sim"]
        if connected != self.connected:
            self.connected = connected
            self.say("machine connected" if connected else
                     "[b red]machine LOST: motion commands disabled[/]")
            for name in ("start", "hold", "resume", "stop", "home"):
                self.panel(f"#b-{name}", Button).disabled = not connected
            if connected and self.panel(SourceView).checked == "checking ...":
                self.check_program()
            if connected:  # the work offsets kept: the DRO's work row
                self.link.send("interpreter", "offsets")
        if self.replayer is not None and self.replayer.poll() not in (None, 0):
            err = self.replayer.stderr.read().decode(errors="replace").strip()
            self.say(f"[b red]replay failed: {err or self.replayer.returncode}[/]")
            self.replayer = None
        s = link.status
        if self.quitting and (not connected or s is None or s.state not in BUSY_STATES):
            self.exit()  # at rest (or no machine to wait for)
            return
        word = "DISCONNECTED" if not connected else s.state.upper() if s is not None else ""
        if self.sub_title != word:  # the state in the header too: seen at any size
            self.sub_title = word
        self.panel(Dro).show(s, connected)
        self.panel(Health).show(self.endpoint, alive, self.source, self.losses)
        if s is not None:
            self.panel(Toolpath).move_to(np.asarray(s.position), link.measured)
            if self.program is not None and self.job is not None and s.job == self.job:
                self.panel(SourceView).show(s.line, s.t, max(0.0, s.duration - s.t),
                                            s.duration_final)
        self.refreshes += 1

    # ---- messages from the bus --------------------------------------------------------
    @on(Bus)
    def from_bus(self, message: Bus) -> None:
        try:
            self._from_bus(message.item)
        except NoMatches:
            pass  # the screen is being taken down (quitting)

    def _from_bus(self, item: Any) -> None:
        if isinstance(item, Reply):
            if item.process == "executor" and item.error is None:
                self._tick()  # the command's effect at once, not at the next 25 Hz sample
            if item.name == "check":
                self.checked(item)
            elif item.error is not None:
                if item.name == "stop" and self.quitting:
                    self.quitting = False  # not stopped: the operator decides again
                    self.say("[b red]not quitting: the machine did not stop[/]")
                self.say(f"[b red]{item.name} refused:[/] {item.error}")
                self.notify(f"{item.name}: {item.error}", severity="error")
            elif item.name == "continue" and item.data:
                self.job, self.retract_stop = item.data["job"], None
                self.panel(SourceView).started()
            elif item.name == "load" and item.data and item.data.get("job") == self.job:
                self.panel(SourceView).bound = item.data.get("time_bound")
            elif item.name in ("offsets", "touch_off") and item.data:
                self.work_zero("G54", item.data["zero"])
            elif item.name in ("jog",) and item.data:
                self.panel(JogPanel).held = dict(item.data["held"])
                self.panel(JogPanel).show()
        elif isinstance(item, Path):
            tp = self.panel(Toolpath)
            if item.block is None:
                tp.clear_path()
            else:
                tp.add_block(item.block)
        elif isinstance(item, JobReport):
            where = " ".join(f"{a}={v:.4f}" for a, v in zip("xyz", item.final_position))
            ended = item.outcome or ("completed" if item.completed else "failed")
            if item.job == self.job:
                stopped = self.retract_stop is not None and self.retract_stop.job == item.job
                self.panel(SourceView).outcome = "stopped for a manual retract (G88)" \
                    if stopped and item.completed else ended
            self.say(f"job {item.job} {ended if item.completed else ended.upper()}: "
                     f"{where}" + (f" ({item.error})" if item.error else ""))
            if item.job >= JOG_JOBS:
                self.panel(JogPanel).held = {}
                self.panel(JogPanel).show()
        elif isinstance(item, Event):
            self.event(item)

    def work_zero(self, system: str, zero: list[float]) -> None:
        """The program zero in machine coordinates (the DRO's work row) and its system."""
        dro = self.panel(Dro)
        dro.work_origin, dro.system = np.asarray(zero, float), system

    def event(self, e: Event) -> None:
        if e.kind == "process_lost" and (e.data or {}).get("process"):
            name = e.data["process"]
            self.losses[name] = self.losses.get(name, 0) + 1
        data = e.data or {}
        if e.kind == "work_offset" and isinstance(data.get("offset"), list):
            self.work_zero(str(data.get("system", "G54")), data["offset"])
        elif e.kind == "offsets" and isinstance(data.get("zero"), list):
            self.work_zero("G54", data["zero"])
        elif e.kind == "manual_retract" and e.job == self.job and self.job is not None:
            self.retract_stop = None if data.get("given_up") else e
            if self.retract_stop is not None:
                self.say(f"[b yellow]line {e.line}: G88 stops the program at the bottom of "
                         "the hole for a manual retract: jog the tool out (i, g), then r "
                         "continues[/]")
                self.notify("G88: jog the tool out of the hole, then r continues",
                            severity="warning")
        if e.kind in ("state", "error", "warning", "message", "estop", "hard_limit",
                      "homing", "homed", "offsets", "spindle", "orient", "coolant",
                      "underrun", "fault", "program", "configured", "replay_end", "pause",
                      "process_lost", "process_restarted", "starved", "fed", "under_way", "stopping",
                      "link_lost"):
            line = f" line {e.line}" if e.line else ""
            color = "red" if e.kind in ("error", "estop", "hard_limit", "underrun",
                                        "fault", "process_lost", "stopping", "link_lost") else \
                "cyan" if e.kind == "message" else ""
            text = f"{e.process}{line}: {e.message}"
            self.say(f"[{color}]{text}[/]" if color else text)

    def say(self, markup: str) -> None:
        self.panel(RichLog).write(f"{time.strftime('%H:%M:%S')} {markup}")

    # ---- actions ------------------------------------------------------------------------
    def command(self, name: str, msg: Any = None, process: str = "executor") -> None:
        if name in MOTION and not self.connected:
            self.say(f"[b red]{name}: no machine (motion commands are disabled)[/]")
            return
        self.link.send(process, name, msg)

    def action_open(self) -> None:
        self.push_screen(OpenProgram(self.root), lambda p: p and self.load_file(p))

    def load_file(self, path: str) -> None:
        if path.endswith(".mcap"):
            self.open_replay(path)
            return
        try:
            text = FilePath(path).read_text(encoding="utf-8")
        except OSError as exc:
            self.say(f"[b red]cannot open {path}: {exc.strerror}[/]")
            return
        self.program, self.job, self.retract_stop = (path, text), None, None
        self.panel(SourceView).set_program(FilePath(path).name, text)
        self.say(f"opened {path} ({len(text.splitlines())} lines): r starts it")
        self.check_program()

    def check_program(self) -> None:
        """Have the machine's interpreter check the program opened, at once rather than
        at start (once the machine is there)."""
        if self.program is not None and self.connected:
            path, text = self.program
            self.link.send("interpreter", "check", LoadProgram(
                0, FilePath(path).name, text, origin=None, validate=True))

    def checked(self, item: Reply) -> None:
        """The interpreter's check of the program opened: its error marked at its line,
        or its bound on the cycle time."""
        view = self.panel(SourceView)
        if item.error is None:
            data = item.data or {}
            bound = data.get("time_bound") or 0.0
            view.checked_as(None, f"checked: at least {bound:.1f} s; r starts it")
            if self.job is None:  # (not over a run started meanwhile)
                self.panel(Toolpath).preview(data.get("path") or [])
        elif item.code == ErrorCode.BAD_PROGRAM:
            view.checked_as((item.line or 0, item.error))
            self.say(f"[b red]{self.program[0] if self.program else 'program'}: "
                     f"{item.error}[/]")
        else:  # no answer (no machine yet): it is checked again at start
            view.checked_as(None, "")

    def open_replay(self, path: str) -> None:
        """Show a recording as a live machine: ``snapcnc replay`` republishes it on an
        endpoint of its own, and the UI reconnects there (motion commands have no
        machine to go to)."""
        import socket
        import subprocess
        import sys
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            endpoint = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
        if self.replayer is not None:
            self.replayer.terminate()
        self.replayer = subprocess.Popen(
            [sys.executable, "-m", "snapcnc", "replay", path, "--endpoint",
             endpoint, "--machine", self.cfg.name, "--wait", "30"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.link.__exit__(None, None, None)
        self.endpoint, self.source = endpoint, f"replay of {FilePath(path).name}"
        self.link = MachineLink(self.cfg, endpoint, lambda item: self.post_message(
            Bus(item))).__enter__()
        self.program, self.job = None, None
        self.panel(Toolpath).clear_path()
        self.say(f"replaying {path} on {endpoint}")

    def action_start(self, from_line: int | None = None) -> None:
        """Run the program opened here, from where the machine stands (soft limits checked
        before it moves; one line at a time in single block); with none opened, the
        executor's ``start`` (a program loaded elsewhere with ``start: false``, or the
        machine's reason why not)."""
        if self.program is None or not self.connected:
            self.command("start")
            return
        if self.retract_stop is not None and from_line is None:  # (G88's stop)
            self.link.send("interpreter", "continue", ContinueProgram(new_job_id(time.time())))
            return
        path, text = self.program
        self.job = new_job_id(time.time())
        self.panel(SourceView).started()
        self.link.send("interpreter", "load", LoadProgram(
            self.job, FilePath(path).name, text, origin=None, validate=True,
            from_line=from_line, single_block=self.panel(Dro).single_block))

    def action_single_block(self) -> None:
        """Single block for the next start: it pauses after every line that moves (Space
        runs the next); the DRO says SB."""
        dro = self.panel(Dro)
        dro.single_block = not dro.single_block
        self.say(f"single block {'on' if dro.single_block else 'off'} (from the next start)")

    def action_run_from_line(self) -> None:
        """Run the program opened from a line: read from its start, nothing before the
        line moving, then a safe approach (up, across, down) to where it is there."""
        if self.program is None:
            self.say("[b red]run from line: open a program first (o)[/]")
            return

        def given(text: str | None) -> None:
            if text is None:
                return
            try:
                line = int(text)
            except ValueError:
                self.say(f"[b red]run from line: {text!r} is not a line number[/]")
                return
            self.action_start(from_line=line)
        self.push_screen(AskLine("Run from line: the line to start at (the program is read "
                                 "from its start; a safe approach first), Esc cancels",
                                 str(max(1, self.panel(SourceView).current))), given)

    def action_jog_to(self) -> None:
        """Jog to a point: X,Y,Z in machine coordinates, at the panel's jog speed."""
        def given(text: str | None) -> None:
            if text is None:
                return
            try:
                target = [float(v) for v in text.replace(",", " ").split()]
                if len(target) != 3:
                    raise ValueError
            except ValueError:
                self.say(f"[b red]jog to: give X Y Z in machine mm, not {text!r}[/]")
                return
            self.command("jog", Jog("to", target=target, speed=self.jog_speed()))
        self.push_screen(AskLine("Jog to: X Y Z in machine coordinates (mm), Esc cancels",
                                 "0 0 0"), given)

    def jog_speed(self) -> float:
        return min(self.panel(JogPanel).speed, self.cfg.path_limits[0])

    def action_jog_speed(self, d: int) -> None:
        jp = self.panel(JogPanel)
        jp.speed_index = min(len(JOG_SPEEDS) - 1, max(0, jp.speed_index + d))
        jp.show()

    def action_rapid_override(self, delta: int) -> None:
        s = self.link.status
        now = s.rapid_override if s is not None else 1.0
        self.command("rapid_override",
                     RapidOverride(min(1.0, max(0.0, round(now + delta / 100, 2)))))

    def action_spindle_override(self, delta: int) -> None:
        s = self.link.status
        now = s.spindle_override if s is not None else 1.0
        self.command("spindle_override",
                     SpindleOverride(min(2.0, max(0.0, round(now + delta / 100, 2)))))

    def action_manual(self, key: str) -> None:
        """F9 spindle clockwise, F10 counter-clockwise (again: stop), F7 mist, F8 flood:
        each an MDI line (M3/M4 S…, M5, M7/M8, M9) as LinuxCNC's AXIS sends them."""
        st = self.manual_state
        if key in ("f9", "f10"):
            way = "cw" if key == "f9" else "ccw"  # (again the same key: off)
            st["spindle"] = None if st["spindle"] == way else way
            line = "M5" if st["spindle"] is None else \
                f"{'M3' if way == 'cw' else 'M4'} S{MANUAL_RPM:g}"
        else:
            name = "mist" if key == "f7" else "flood"
            st[name] = not st[name]
            line = " ".join(["M9"] + (["M7"] if st["mist"] else [])
                            + (["M8"] if st["flood"] else []))
        self.mdi(line)

    def action_hold_resume(self) -> None:
        s = self.link.status
        self.command("resume" if s is not None and s.state == "hold" else "hold")

    def action_stop(self) -> None:
        self.keyjog.forget()
        self.command("stop")

    def action_estop(self) -> None:
        self.keyjog.forget()
        self.link.send("executor", "estop")  # always: even with the link in doubt

    def action_reset(self) -> None:
        self.link.send("executor", "reset")

    def action_feed(self, step: int) -> None:
        s = self.link.status
        now = s.feed if s is not None else 1.0
        self.command("feed", FeedOverride(min(2.0, max(0.0, round(now * 100 + step) / 100))))

    def action_jog(self, key: str) -> None:
        axis, d = JOG_KEYS[key]
        jp = self.panel(JogPanel)
        if jp.incremental:
            self.command("jog", Jog("increment", axis, distance=d * jp.step,
                                    speed=self.jog_speed()))
            return
        what = self.keyjog.press(axis, d, self.key_time)
        if what == STEP:  # a tap: one step, at once
            self.command("jog", Jog("increment", axis, distance=d * jp.step,
                                    speed=self.jog_speed()))
        elif what == RUN:  # held (its first repeat), or a reversal
            self.command("jog", Jog("continuous", axis, d, speed=self.jog_speed()))

    async def on_event(self, event: events.Event) -> None:
        if isinstance(event, events.Key):
            self.key_time = event.time  # when the key came (monotonic), not when handled:
            # a busy UI handles a held key's repeats late and unevenly
        await super().on_event(event)

    def watch_keys(self) -> None:
        """Stop the continuous jogs whose key is up (its repeats stopped) — not right
        after the UI itself stalled, when the repeats may be waiting in its queue (once:
        a UI that stalls on every watch still stops the jog at the next)."""
        now = time.monotonic()
        stalled = now - self.watched > KEY_STALL_S and not self.skipped
        self.watched, self.skipped = now, stalled
        if stalled:
            return
        for axis in self.keyjog.released(now):
            self.command("jog", Jog("continuous", axis, 0))

    def action_optional_stop(self) -> None:
        """Turn the M1 switch over (the machine keeps it; the DRO shows it)."""
        s = self.link.status
        self.command("optional_stop", OptionalStop(not (s.optional_stop if s else True)))

    def action_jog_mode(self) -> None:
        jp = self.panel(JogPanel)
        jp.incremental = not jp.incremental
        for axis in list(self.keyjog.held):
            self.command("jog", Jog("continuous", axis, 0))
        self.keyjog.forget()
        jp.show()

    def action_jog_step(self, d: int) -> None:
        jp = self.panel(JogPanel)
        jp.step_index = min(len(JOG_STEPS) - 1, max(0, jp.step_index + d))
        jp.show()

    async def action_quit(self) -> None:
        """Quit — asking first while a job or a jog is on: the machine is brought to a
        controlled stop on the path and the UI quits once it is at rest (a UI that started
        the machine stops its processes as it quits: never while they move), or, for a UI
        that did not start it, left running."""
        s = self.link.status if self.link is not None else None
        if not self.connected or s is None or s.state not in BUSY_STATES:
            self.exit()
            return
        what = {"auto": f"running job {s.job}", "hold": f"holding job {s.job}",
                "manual": "jogging", "homing": "homing"}[s.state]
        self.push_screen(ConfirmQuit(what, may_leave=self.source == "remote"), self._quit_as)

    def _quit_as(self, how: str | None) -> None:
        if how == "leave":
            self.exit()
        elif how == "stop":
            self.quitting = True
            self.say("[b]quitting: stopping the machine first[/]")
            self.link.send("executor", "stop")

    def action_home(self) -> None:
        """Home every axis, in the machine's homing order (the DRO's column heads say
        which are not homed yet)."""
        self.command("home", Home())

    def action_touch_off(self) -> None:
        """Touch off: the work coordinate an axis has where the machine stands (G10 L20,
        kept in the machine's parameter file)."""
        def given(text: str | None) -> None:
            if text is None:
                return
            try:
                axis, value, system = touch_off_words(text)
            except ValueError as exc:
                self.say(f"[b red]touch off: {exc}[/]")
                return
            self.command("touch_off", TouchOff(axis, value, system), process="interpreter")
        self.push_screen(AskLine("Touch off: the axis and its work coordinate here "
                                 "(G54 unless a system is given), Enter sets it, Esc cancels",
                                 "x 0   or   z 12.5 G55"), given)

    def mdi(self, text: str) -> None:
        """Run a line of G-code now, from where the machine stands."""
        self.job = None  # (the program opened stays; this is not its run)
        self.say(f"MDI: {text}")
        self.command("load", LoadProgram(new_job_id(time.time()), MDI_NAME, text + "\n",
                                         origin=None, validate=True), process="interpreter")

    def action_mdi(self) -> None:
        """MDI: a line of G-code run at once from where the machine stands (with the
        kept work offsets; each line starts in the program's initial modes)."""
        def given(text: str | None) -> None:
            if text is None:
                return
            if not self.mdi_history or self.mdi_history[-1] != text:
                self.mdi_history.append(text)
            self.mdi(text)
        self.push_screen(AskLine("MDI: a line of G-code, run at once (Up/Down: the lines "
                                 "before), Esc cancels", "G0 X10 Y10",
                                 self.mdi_history), given)

    @on(Button.Pressed)
    def pressed(self, event: Button.Pressed) -> None:
        name = event.button.id.removeprefix("b-")
        {"start": self.action_start, "estop": self.action_estop,
         "reset": self.action_reset, "stop": self.action_stop,
         "home": self.action_home}.get(
            name, lambda: self.command(name))()

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        for title, help_, cb in [
                ("Open program", "pick a G-code file", self.action_open),
                ("Start", "load the program and run it from where the machine stands",
                 self.action_start),
                ("Hold / resume", "decelerate on the path / continue", self.action_hold_resume),
                ("Stop", "controlled stop, the rest dropped", self.action_stop),
                ("E-stop", "stop step output now", self.action_estop),
                ("Reset", "clear ESTOP / FAULT", self.action_reset),
                ("Home", "home every axis", self.action_home),
                ("Touch off", "set an axis's work coordinate here (G10 L20)",
                 self.action_touch_off),
                ("MDI", "run a line of G-code now", self.action_mdi),
                ("Spindle clockwise / stop", "M3 S1000 / M5 (F9)",
                 lambda: self.action_manual("f9")),
                ("Spindle counter-clockwise / stop", "M4 S1000 / M5 (F10)",
                 lambda: self.action_manual("f10")),
                ("Flood coolant on / off", "M8 / M9 (F8)", lambda: self.action_manual("f8")),
                ("Mist coolant on / off", "M7 / M9 (F7)", lambda: self.action_manual("f7")),
                ("Single block", "the next start runs a line at a time (b)",
                 self.action_single_block),
                ("Run from line", "start the program at a line (L)", self.action_run_from_line),
                ("Jog to", "a point in machine coordinates (g)", self.action_jog_to)]:
            yield SystemCommand(title, help_, cb)
