"""The operator's controls in the terminal UI against live processes: homing (H), the
DRO's unhomed axes, touch-off (z) and the work row, MDI (F5) with its history, single
block (b), run from line (L), jog to (g), the jog speed (, .) and the spindle key (F9).
Every assertion reads what is on screen."""
from __future__ import annotations

import pytest

from protocol.config import parse_machine
from tests.test_homing import Homer
from tests.test_tui import connected, mach, run, shown, text, until, up  # noqa: F401
from tui.app import SnapApp

pytestmark = pytest.mark.integration


def work(app) -> list[float]:
    row = next(r for r in text(app, "#dro").splitlines() if r.startswith("G5"))
    return [float(v) for v in row.split()[1:]]


async def typed(pilot, line: str) -> None:
    """A line given in the dialog open: its input filled (pressing each key waits for
    the app to go idle, up to a second a key here), then Enter, pressed."""
    await pilot.pause(0.2)
    pilot.app.screen.query_one("#line").value = line
    await pilot.press("enter")


async def jogged_to(pilot, app, x: float, y: float, z: float) -> None:
    """Jog to (g) X Y Z, and its report said."""
    await pilot.press("g")
    await typed(pilot, f"{x:g} {y:g} {z:g}")
    await until(pilot, app, "#log", f"completed: x={x:.4f} y={y:.4f} z={z:.4f}", timeout=30)


def test_home_touch_off_and_mdi_from_the_keys(endpoint, tmp_path):
    homer = Homer(endpoint, tmp_path)
    homer.start()
    homer.node.__exit__(None, None, None)  # (the UI is the observer here)
    homer.node = None

    async def scenario():
        app = SnapApp(homer.cfg, endpoint, root=str(tmp_path))
        async with connected(app) as pilot:
            dro = await until(pilot, app, "#dro", "X unhomed")
            assert "Y unhomed" in dro and "Z unhomed" in dro
            await pilot.press("f5")
            await typed(pilot, "G0 X1")
            await until(pilot, app, "#log", "not homed")  # refused, said
            await pilot.press("H")
            await until(pilot, app, "#dro", "STATE HOMING")
            await until(pilot, app, "#log", "homed z, x, y", timeout=90)
            dro = await until(pilot, app, "#dro", "STATE IDLE")
            assert "unhomed" not in dro and mach(app) == [140.0, 141.0, 45.0]
            await pilot.press("z")
            await typed(pilot, "x 10")
            await until(pilot, app, "#log", "touch-off: X = 10 in G54")
            await shown(pilot, lambda: work(app)[0], lambda x: x == 10.0, 10.0, "X = 10")
            await pilot.press("f5")
            await typed(pilot, "G0 X0 Y-1")
            await until(pilot, app, "#log", "completed: x=130.0000 y=-1.0000", timeout=30)
            await shown(pilot, lambda: work(app)[:2], lambda p: p == [0.0, -1.0], 10.0,
                        "X 0 Y -1")  # (a report can come before the last status)
            await pilot.press("f5")  # the history: Up gives the last line again
            await pilot.pause(0.3)
            await pilot.press("up")
            assert app.screen.query_one("#line").value == "G0 X0 Y-1"
            await pilot.press("escape")
    try:
        run(scenario)
    finally:
        homer.stop()


def test_single_block_run_from_line_jog_to_speed_and_spindle_keys(up, endpoint, tmp_path):
    prog = tmp_path / "p.ngc"
    prog.write_text("G21 G90 F1200\nG1 X4\nG1 X8\nG1 Y3\nM30\n")

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, root=str(tmp_path), program=str(prog))
        async with connected(app) as pilot:
            await until(pilot, app, "#source", "checked")
            await pilot.press("b")
            await until(pilot, app, "#dro", " SB")
            await pilot.press("r")
            await until(pilot, app, "#log", "single block: line 2 done", timeout=30)
            await until(pilot, app, "#dro", "STATE HOLD")
            await shown(pilot, lambda: mach(app), lambda p: p == [4.0, 0.0, 0.0], 10.0,
                        "machine at 4, 0, 0")
            await pilot.press("space")
            await until(pilot, app, "#log", "single block: line 3 done", timeout=30)
            await pilot.press("t")  # stop: the rest dropped
            await until(pilot, app, "#log", "stopped", timeout=30)
            await pilot.press("b")  # single block off
            await pilot.press("L")
            await typed(pilot, "4")
            await until(pilot, app, "#log", "completed: x=8.0000 y=3.0000", timeout=30)
            await pilot.press("full_stop")  # the jog speed up: 50 mm/s
            await until(pilot, app, "#jog", "at 50 mm/s")
            await jogged_to(pilot, app, 10, 5, 0)
            await pilot.press("f9")
            await until(pilot, app, "#log", "MDI: M3 S1000")
            await until(pilot, app, "#log", "spindle at t=", timeout=30)
    run(scenario)


def test_g88_stops_for_a_manual_retract_and_r_continues_once_jogged_out(up, endpoint,
                                                                       tmp_path):
    prog = tmp_path / "g88.ngc"
    prog.write_text("G21 G90\nG0 X0 Y0 Z5\nS1000 M3\nF600\nG98 G88 X10 Y0 Z-3 R1 P0.2\nG80\n"
                    "G0 X30\nM2\n")

    async def scenario():
        app = SnapApp(parse_machine(), endpoint, root=str(tmp_path), program=str(prog))
        async with connected(app) as pilot:
            await until(pilot, app, "#source", "checked")
            await pilot.press("r")
            await until(pilot, app, "#log", "G88 stops the program", timeout=30)
            await until(pilot, app, "#log", "completed: x=10.0000 y=0.0000 z=-3.0000",
                        timeout=30)
            await until(pilot, app, "#source", "manual retract")
            await pilot.press("r")  # still in the hole: refused, said
            await until(pilot, app, "#log", "still in the hole of line 5")
            await jogged_to(pilot, app, 10, 0, 3)
            await pilot.press("r")
            await until(pilot, app, "#log", "goes on from line 5")
            await until(pilot, app, "#log", "completed: x=30.0000 y=0.0000 z=5.0000",
                        timeout=30)
    run(scenario)
