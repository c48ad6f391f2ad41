"""The terminal UI (Textual ``run_test`` + ``Pilot``) against live processes on a loopback
bus: open a program through the file picker, start, hold, resume, stop, e-stop, reset,
jog, a refused command's reason, a killed process in the health panel.  Every assertion
reads what is on screen (the widgets' text)."""
from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import time

import pytest

from protocol.config import parse_machine
from tests.conftest import EXAMPLES, ROOT, pid_of, processes_using
from tests.test_processes import _start
from textual.widgets import Button

from tui.app import SnapApp
from tui.dialogs import ConfirmQuit
from tui.toolpath import FEED, RAPID

pytestmark = pytest.mark.integration
SIZE = (160, 48)


@pytest.fixture
def up(endpoint):
    proc = _start(["snapcnc", "up"], endpoint)
    assert "snapcnc up:" in proc.stdout.readline()
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
        assert processes_using(endpoint) == []


def text(app, selector: str) -> str:
    w = app.query_one(selector)
    if selector == "#log":  # (wrapped: a message may span lines)
        return " ".join(" ".join(str(line.text) for line in w.lines).split())
    return str(w.content)


async def shown(pilot, read, ok, timeout: float, what: str):
    """Wait until ``ok(read())`` (the screen catches up with the machine at its own
    pace); what was read last."""
    deadline = time.monotonic() + timeout
    while not ok(now := read()):
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not on screen: {now!r}")
        await pilot.pause(0.05)
    return now


async def until(pilot, app, selector: str, needle: str, timeout: float = 20.0) -> str:
    if selector == "#log":
        needle = " ".join(needle.split())
    return await shown(pilot, lambda: text(app, selector), lambda now: needle in now,
                       timeout, f"{needle!r} in {selector}")


def mach(app) -> list[float]:
    """The DRO's machine position, as shown."""
    row = next(r for r in text(app, "#dro").splitlines() if r.startswith("mach"))
    return [float(v) for v in row.split()[1:]]


def run(scenario):
    asyncio.run(scenario())


@contextlib.asynccontextmanager
async def connected(app):
    """The app running headless, once it sees the machine alive: its pilot."""
    async with app.run_test(size=SIZE) as pilot:
        await until(pilot, app, "#health", "hardware_sim alive")
        yield pilot


def test_open_start_hold_resume_to_the_end(up, endpoint, tmp_path):
    prog = tmp_path / "line.ngc"
    prog.write_text("G21 G90\nG1 X80 F1200\nG1 Y20 F3000\nG0 X0 Y0\nM30\n")  # 4 s on line 2

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, root=str(tmp_path))
        async with connected(app) as pilot:
            await pilot.press("o")
            await pilot.pause(0.5)
            await pilot.press("down", "enter")  # the picker: the one file, chosen
            await until(pilot, app, "#source", "line.ngc: line 0 of 5")
            await pilot.press("r")
            await until(pilot, app, "#dro", "STATE AUTO")
            await until(pilot, app, "#source", ">    2  G1 X80 F1200")  # highlighted
            await pilot.press("space")
            held = await until(pilot, app, "#dro", "STATE HOLD")
            await until(pilot, app, "#dro", "rate   0.0%")
            assert "executor: AUTO -> HOLD: operator hold" in text(app, "#log")
            x, y, _ = mach(app)  # held mid-program, on the path (the corner is blended
            # within the 0.1 mm tolerance): not at its start, nor past the second line
            off = min(abs(y) if x <= 80 else 1e9, abs(x - 80) if 0 <= y <= 20 else 1e9)
            assert off <= 0.1 + 1e-9 and 0 < x <= 80 and y < 20, held
            await pilot.press("space")
            await until(pilot, app, "#dro", "STATE AUTO")
            log = await until(pilot, app, "#log", "completed: x=0.0000 y=0.0000 z=0.0000")
            assert "HOLD -> AUTO: operator resume" in log
            await until(pilot, app, "#dro", "STATE IDLE")
            assert mach(app) == [0.0, 0.0, 0.0]
            assert ">    4  G0 X0 Y0" in text(app, "#source")  # the last move's line
            await until(pilot, app, "#source", "line.ngc: line 4 of 5 (100 %)  completed")
    run(scenario)


def _long_raster(tmp_path) -> str:
    """A raster of 40 passes that takes 2 minutes: a job the keys meet still running,
    however slowly a busy computer gets through them (under load, examples/zigzag.ngc's
    17 s once ran out before the key that was to stop it was read)."""
    raster = tmp_path / "raster.ngc"
    raster.write_text("G21 G90\nG0 X-30 Y-10\n" + "".join(
        f"G1 X{30 if i % 2 == 0 else -30} F1200\nY{-10 + 0.5 * (i + 1):g}\n"
        for i in range(40)) + "M2\n")
    return str(raster)


def test_stop_estop_reset_and_a_refusal_with_its_reason(up, endpoint, tmp_path):
    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=_long_raster(tmp_path))
        async with connected(app) as pilot:
            await pilot.press("space")  # hold in IDLE: the machine refuses, saying why
            await until(pilot, app, "#log", "hold refused: hold is refused in state IDLE "
                                            "(allowed in AUTO)")
            await pilot.press("r")
            await until(pilot, app, "#dro", "STATE AUTO")
            await pilot.press("t")
            await until(pilot, app, "#log", "STOPPED")  # the operator's stop, not a failure
            assert "stopped by the operator" in text(app, "#log")
            await until(pilot, app, "#dro", "STATE IDLE")
            await pilot.press("r")
            await until(pilot, app, "#dro", "STATE AUTO")
            await pilot.press("e")
            await until(pilot, app, "#dro", "STATE ESTOP")
            assert "e-stop" in text(app, "#log")
            await pilot.press("r")  # start is refused while the e-stop is latched
            await until(pilot, app, "#log", "refused")
            await pilot.press("R")
            await until(pilot, app, "#dro", "STATE IDLE")
            await until(pilot, app, "#log", "ESTOP -> IDLE")
    run(scenario)


def test_a_continuous_jog_follows_the_key_and_increments_step(up, endpoint):
    """#19 item 4: a terminal reports presses and auto-repeats, not releases: a press
    steps once (the panel's increment), the first repeat (after the terminal's repeat
    delay) starts a continuous jog, and it stops by itself once the repeats stop —
    never by a second press's parity."""
    async def scenario():
        app = SnapApp(parse_machine(), endpoint)
        async with connected(app) as pilot:
            # (keys posted as the terminal sends them: Pilot.press waits for the screen,
            # up to 2 s, longer than a repeat delay)
            down = time.monotonic()
            app.simulate_key("right")  # X+ down: a step of 1 mm at once ...
            await pilot.pause(max(0.0, down + 0.25 - time.monotonic()))  # ... the
            # terminal's repeat delay ...
            until_t = time.monotonic() + 1.0
            while time.monotonic() < until_t:  # ... and its repeats, 25 a second
                app.simulate_key("right")
                await pilot.pause(0.04)
            try:  # the key is up: the jog stops by itself
                await until(pilot, app, "#jog", "held: none", timeout=5)
                await until(pilot, app, "#dro", "STATE IDLE", timeout=5)
            except AssertionError as exc:
                raise AssertionError(f"{exc}\n{text(app, '#log')}") from None
            x = mach(app)[0]  # a continuous jog ran (further than the first step's 1 mm)
            assert x > 2.0 and mach(app)[1:] == [0.0, 0.0], x
            assert app.keyjog.delay is not None  # learnt (how well: tests/test_keyjog.py)
            app.simulate_key("left")  # a tap: one step back, 1 mm
            deadline = time.monotonic() + 20
            while mach(app) != [round(x - 1.0, 3), 0.0, 0.0] or \
                    "STATE IDLE" not in text(app, "#dro"):
                assert time.monotonic() < deadline, (x, text(app, "#dro"))
                await pilot.pause(0.05)
            await pilot.pause(1.0)  # and nothing more
            assert mach(app) == [round(x - 1.0, 3), 0.0, 0.0]
            x = mach(app)[0]
            await pilot.press("i", "up", "up")  # increments of 1 mm on Y
            assert "increment 1 mm" in text(app, "#jog")
            deadline = time.monotonic() + 20
            while mach(app) != [x, 2.0, 0.0] or "STATE IDLE" not in text(app, "#dro"):
                assert time.monotonic() < deadline, text(app, "#dro")
                await pilot.pause(0.05)
    run(scenario)


def test_a_killed_process_shows_faults_and_comes_back_after_reset(up, endpoint):
    """`snapcnc up` starts the planner again; the machine latches FAULT naming it and
    how it died; R (reset) brings it back to IDLE; a killed machine disables motion."""
    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=str(EXAMPLES / "square.ngc"))
        async with connected(app) as pilot:
            os.kill(pid_of(endpoint, "services.planner", up), signal.SIGKILL)
            await until(pilot, app, "#log", "process planner was killed by SIGKILL")
            await until(pilot, app, "#dro", "STATE FAULT")
            # (LOST shows while it is down, which on a busy computer may be between two
            # screen updates; the count stays)
            await until(pilot, app, "#health", "planner      alive (lost 1x)", timeout=60)
            await pilot.press("R")
            await until(pilot, app, "#dro", "STATE IDLE")
            os.kill(pid_of(endpoint, "-m services.hardware_sim", up), signal.SIGKILL)
            await until(pilot, app, "#log", "machine LOST: motion commands disabled")
            assert app.query_one("#b-start").disabled
            await pilot.press("r")
            await until(pilot, app, "#log", "start: no machine")
    run(scenario)


def test_opening_a_recording_replays_it_as_a_live_machine(tmp_path):
    rec = ROOT / "recordings" / "pocket.mcap"
    (tmp_path / "pocket.mcap").write_bytes(rec.read_bytes())

    async def scenario():
        app = SnapApp(parse_machine(), "tcp/127.0.0.1:9", root=str(tmp_path))  # no machine
        async with app.run_test(size=SIZE) as pilot:
            await pilot.press("o")
            await pilot.pause(0.5)
            await pilot.press("down", "enter")
            await until(pilot, app, "#health", "replay of pocket.mcap")
            await until(pilot, app, "#log", "completed")  # the recorded job report
            assert "interpreter: examples/pocket.ngc accepted as job" in text(app, "#log")
            await until(pilot, app, "#dro", "STATE IDLE")
            assert mach(app) == [0.0, 0.0, 2.0]  # where the recorded job ended
            assert app.panel("#path").segments  # the programmed path, from the blocks
            await pilot.press("space")  # nothing to command: a replay has no executor
            await until(pilot, app, "#log", "hold: no machine")
        assert app.replayer.wait(10) is not None
    run(scenario)


def test_a_recording_given_at_start_replays_and_a_bad_one_says_why(tmp_path):
    """`snapcnc tui --replay FILE` opens the recording at start (SnapApp's program)."""
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a recording")

    async def scenario(path, needle):
        app = SnapApp(parse_machine(), "tcp/127.0.0.1:9", program=str(path))
        async with app.run_test(size=SIZE) as pilot:
            await until(pilot, app, "#log", needle)
    asyncio.run(scenario(ROOT / "recordings" / "pocket.mcap", "completed"))
    asyncio.run(scenario(bad, "replay failed: snapcnc replay:"))


def test_enter_never_starts_and_quitting_a_running_job_asks_then_stops_it(up, endpoint,
                                                                          tmp_path):
    """#19 item 5: Enter does not start (no button takes focus); q while a job runs asks
    first — Esc stays, the job goes on — and s brings the machine to a controlled stop
    on the path, the UI quitting once it is at rest."""
    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=_long_raster(tmp_path))
        async with connected(app) as pilot:
            await pilot.press("enter", "enter")
            await pilot.pause(1.0)
            assert "STATE IDLE" in text(app, "#dro") and not isinstance(app.focused, Button)
            await pilot.press("r")
            await until(pilot, app, "#dro", "STATE AUTO")
            await pilot.press("q")
            await pilot.pause(0.3)
            assert isinstance(app.screen, ConfirmQuit) and app.is_running
            assert "running job" in str(app.screen.query_one("#ask").content)
            await pilot.press("l")  # a UI that started nothing may leave it; this one asks
            await pilot.press("escape")  # ... to stay
            await pilot.pause(0.3)
            assert not isinstance(app.screen, ConfirmQuit) and app.is_running
            assert "STATE AUTO" in text(app, "#dro")
            await pilot.press("q", "s")
            await until(pilot, app, "#log", "quitting: stopping the machine first")
            deadline = time.monotonic() + 30
            while app.is_running:
                assert time.monotonic() < deadline, text(app, "#dro")
                await pilot.pause(0.05)
        s = app.link.status  # what the UI saw last: the machine at rest, the job stopped
        assert s.state == "idle" and not any(s.velocity), s
        assert s.t < s.duration, s  # stopped on its way, not run to its end
    run(scenario)


def test_the_file_picker_goes_anywhere_shows_programs_only_and_takes_a_typed_path(
        endpoint, tmp_path):
    """#19 item 5: Backspace goes up a folder; only folders and .ngc/.nc/.tap/.mcap show
    (no .git, no other files); a typed path opens a file or moves to a folder, and a
    wrong one says so."""
    (tmp_path / "sub").mkdir()
    (tmp_path / ".git").mkdir()
    for name in ("a.ngc", "b.txt", ".hidden.ngc", "sub/c.tap", "sub/d.NC", "sub/e.py"):
        (tmp_path / name).write_text("G0 X1\nM2\n")

    async def shown(pilot, tree, want):
        deadline = time.monotonic() + 10
        while sorted(str(n.label) for n in tree.root.children) != want:
            assert time.monotonic() < deadline, [str(n.label) for n in tree.root.children]
            await pilot.pause(0.05)

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, root=str(tmp_path / "sub"))
        async with app.run_test(size=SIZE) as pilot:
            await pilot.press("o")
            await pilot.pause(0.3)
            tree = app.screen.query_one("#tree")
            await shown(pilot, tree, ["c.tap", "d.NC"])
            await pilot.press("backspace")  # up: the parent folder
            await shown(pilot, tree, ["a.ngc", "sub"])
            where = app.screen.query_one("#where")
            where.focus()
            where.value = str(tmp_path / "nowhere.ngc")
            await pilot.press("enter")
            await pilot.pause(0.2)
            assert "no such file or folder" in str(app.screen.query_one("#why").content)
            where.value = "sub"  # relative to the folder shown
            await pilot.press("enter")
            await shown(pilot, tree, ["c.tap", "d.NC"])
            where.value = str(tmp_path / "a.ngc")
            await pilot.press("enter")
            await until(pilot, app, "#source", "a.ngc: line 0 of 2")
    run(scenario)


def test_a_long_programs_time_left_is_a_bound_until_planned_and_states_stand_out(
        up, endpoint, tmp_path):
    """#19 item 6: 100 mm at F120 is 50 s, while the executor knows 2 s of it ahead: the
    time left is the load's bound (every move at its top speed), said as such, not the
    2 s planned ahead; the state is a coloured word in the DRO and in the header; a stop
    by the operator reads "stopped", and the line share stays where it stopped."""
    prog = tmp_path / "slow.ngc"
    prog.write_text("G21 G90\nG1 X100 F120\nM30\n")

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=str(prog))
        async with connected(app) as pilot:
            await pilot.press("r")
            await until(pilot, app, "#dro", "STATE AUTO")
            shown = await until(pilot, app, "#source", "(still planning)")
            least = float(shown.split("remaining at least ")[1].split(" s")[0])
            assert 40.0 < least <= 50.0, shown
            assert "+ s" in text(app, "#dro") and app.sub_title == "AUTO"  # more to come
            dro = app.query_one("#dro").content
            badge = [str(sp.style) for sp in dro.spans
                     if dro.plain[sp.start:sp.end] == " AUTO "]
            assert badge == ["bold black on green"], dro.spans
            await pilot.press("t")
            await until(pilot, app, "#dro", "STATE IDLE")
            shown = await until(pilot, app, "#source", "stopped")
            assert "100 %" not in shown and "FAILED" not in shown
            assert app.sub_title == "IDLE"
    run(scenario)


def test_a_programs_error_shows_at_open_with_its_line_marked(up, endpoint, tmp_path):
    """#19 item 5: the machine's interpreter checks a program as it is opened: its error
    (LinuxCNC's words, its line) above the source and the line marked — not only at
    start; a good program says what it will take at least."""
    bad = tmp_path / "bad.ngc"
    bad.write_text("G21 G90\nG1 X10 F600\nG1 X20 Y5 G2\nG1 Y10\nM2\n")
    good = tmp_path / "good.ngc"
    good.write_text("G21 G90\nG1 X10 F600\nG0 X0 Y5\nM2\n")  # 10 mm at 10 mm/s, and back

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=str(bad))
        async with connected(app) as pilot:
            shown = await until(pilot, app, "#source", "ERROR")
            assert "bad.ngc:3" in shown and "!    3  G1 X20 Y5 G2" in shown, shown
            assert "bad.ngc:3" in text(app, "#log")
            app.load_file(str(good))
            shown = await until(pilot, app, "#source", "checked: at least 1.2 s")  # +0.2 s G0
            assert "ERROR" not in shown and "!" not in shown
            # and its path before it runs: the preview, rapids apart from feeds
            path = app.query_one("#path")
            assert [(k, p.tolist()) for k, p in path.segments] == [
                (FEED, [[0.0, 0.0], [10.0, 0.0]]), (RAPID, [[10.0, 0.0], [0.0, 5.0]])]
            assert "blue" in {str(sp.style) for sp in path.render().spans}
    run(scenario)


@pytest.mark.parametrize("size", [(80, 24), (100, 30), (160, 48)])
def test_each_layout_keeps_the_dro_state_program_controls_and_log_visible(up, endpoint,
                                                                          size):
    """#19 item 7: at 80×24, 100×30 and 160×48 nothing of the DRO wraps or is cut, the
    state is in the DRO and the header, the program, the E-STOP, hold and stop buttons,
    the footer's quit and a log of at least a line are on the screen."""
    w, h = size

    def on_screen(widget) -> bool:
        r = widget.region
        return r.width > 0 and r.height > 0 and r.right <= w and r.bottom <= h

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, program=str(EXAMPLES / "square.ngc"))
        async with app.run_test(size=size) as pilot:
            await until(pilot, app, "#dro", "STATE IDLE")
            await until(pilot, app, "#health", "alive")
            dro = app.query_one("#dro")
            rows = text(app, "#dro").splitlines()
            assert len(rows) == 10 and max(map(len, rows)) <= dro.content_region.width, rows
            assert dro.content_region.height >= len(rows) and on_screen(dro)
            assert app.sub_title == "IDLE"
            source = app.query_one("#source")
            assert on_screen(source) and source.content_region.height >= 6
            for name in ("estop", "hold", "stop", "start"):
                assert on_screen(app.query_one(f"#b-{name}")), name
            log = app.query_one("#log")
            assert on_screen(log) and log.content_region.height >= 1
            deadline = time.monotonic() + 5  # (the footer recomposes as bindings change)
            while not any(on_screen(k) for k in app.screen.query("FooterKey")
                          if "quit" in str(k.render())):
                assert time.monotonic() < deadline, "no quit in the footer"
                await pilot.pause(0.05)
            await pilot.press("r")  # and while it runs
            await until(pilot, app, "#dro", "STATE AUTO")
            rows = text(app, "#dro").splitlines()
            assert max(map(len, rows)) <= dro.content_region.width, rows
    run(scenario)
