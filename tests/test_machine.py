"""The simulated machine's cores: ring handshake, command entries, stops, limit switches,
plant dynamics, quadrature decoding and the contour measurement (no bus)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hardware_sim.encoder import QuadratureEncoder
from hardware_sim.machine import ESTOP, OK, Machine
from hardware_sim.plant import AxisPlant, lag
from hardware_sim.ring import Overrun
from services.hardware_sim.service import machine_spec
from motion.contour import contour_errors, corners
from motion.moves import LineMove
from protocol import frames
from protocol.config import parse_machine

CFG = parse_machine()
T = CFG.control_period


def _machine(text: str = "") -> Machine:
    return Machine(machine_spec(parse_machine(text)))


def _motion(steps: np.ndarray) -> np.ndarray:
    """Motion entries from per-period steps (N, 3)."""
    return frames.motion_entries(np.asarray(steps, dtype=np.int16).T)


@pytest.mark.parametrize("seed", range(4))
def test_every_entry_runs_once_in_order_and_credits_balance(seed):
    rng = np.random.default_rng(seed)
    m = _machine()
    steps = rng.integers(-3, 4, size=(20_000, 3))
    entries = _motion(steps)
    written = ticks = 0
    while m.entries < len(entries):
        n = int(rng.integers(0, m.ring.free + 1))
        n = min(n, len(entries) - written)
        m.write(entries[written:written + n])
        written += n
        asked, available = int(rng.integers(0, 700)), m.ring.ready
        ran = m.run(asked)
        ticks += ran.ticks
        assert ran.ticks == min(asked, available)  # runs what it can, stops when dry
        assert m.period == ticks == m.entries  # one period per motion entry
        # the machine has summed exactly the first m.entries entries: none skipped or twice
        assert m.steps[:3].tolist() == steps[:m.entries].sum(axis=0).tolist()
        assert m.ring.written == written and m.ring.freed == m.entries
        assert m.ring.ready == written - m.entries
        ready = (m.ring.head + np.arange(m.ring.ready)) % len(m.ring.slots)
        assert np.all(m.ring.slots["state"][ready] == frames.READY)
        assert np.count_nonzero(m.ring.slots["state"] == frames.FREE) == m.ring.free
    assert m.period == len(entries)


def test_writing_past_the_free_entries_is_an_overrun():
    m = _machine()
    m.write(_motion(np.zeros((500, 3))))
    with pytest.raises(Overrun, match="13 entries written with 12 free"):
        m.write(_motion(np.zeros((13, 3))))
    assert m.ring.ready == 500  # nothing of the refused write went in


def test_spindle_coolant_and_dwell_entries():
    m = _machine()
    seq = np.concatenate([
        _motion(np.ones((10, 3))),
        frames.command_entry(frames.CMD_SPINDLE, on=1, ccw=1, rpm=1200.0),
        frames.command_entry(frames.CMD_COOLANT, flood=1, mist=0),
        frames.command_entry(frames.CMD_DWELL, periods=400),
        _motion(np.ones((5, 3))),
        frames.command_entry(frames.CMD_COOLANT, flood=0, mist=1),
        frames.command_entry(frames.CMD_SPINDLE, on=0, ccw=0, rpm=0.0)])
    m.write(seq)
    ran = m.run(10**6)
    assert ran.ticks == 10 + 400 + 5 == m.period  # switches take no period, a dwell 400
    assert m.entries == len(seq) and m.steps[:3].tolist() == [15, 15, 15]
    assert [(c["period"], c["spindle"], c["ccw"], c["rpm"], c["flood"], c["mist"])
            for c in ran.io] == [(10, 1, 1, 1200.0, 0, 0), (10, 1, 1, 1200.0, 1, 0),
                                 (415, 1, 1, 1200.0, 0, 1), (415, 0, 0, 0.0, 0, 1)]


def test_an_orientation_stops_the_spindle_and_holds_its_angle_until_it_starts_again():
    m = _machine()
    m.write(np.concatenate([
        frames.command_entry(frames.CMD_SPINDLE, on=1, ccw=0, rpm=800.0),
        _motion(np.ones((3, 3))),
        frames.command_entry(frames.CMD_ORIENT, mode=2, angle=90.0),
        _motion(np.ones((2, 3))),
        frames.command_entry(frames.CMD_SPINDLE, on=1, ccw=1, rpm=500.0)]))
    ran = m.run(10**6)
    assert ran.ticks == 5  # (an orientation takes no period)
    assert [(c["period"], c["spindle"], c["rpm"], c["oriented"], c["orient_angle"])
            for c in ran.io] == [(0, 1, 800.0, 0, 0.0), (3, 0, 0.0, 1, 90.0),
                                 (5, 1, 500.0, 0, 90.0)]


def test_a_dwell_can_be_split_across_runs():
    m = _machine()
    m.write(frames.command_entry(frames.CMD_DWELL, periods=1000))
    assert m.run(300).ticks == 300 and m.ring.ready == 1  # still executing
    assert m.ring.slots["state"][m.ring.head] == frames.EXECUTING
    assert m.run(10**6).ticks == 700 and m.ring.ready == 0 and m.entries == 1


def test_estop_stops_step_output_and_the_position_stays_known():
    m = _machine()
    m.write(_motion(np.ones((512, 3))))
    m.run(100)
    dropped = m.stop(ESTOP, "operator")
    assert dropped == 412 and m.state == ESTOP and m.ring.ready == 0
    steps = m.steps.copy()
    assert m.run(1000).ticks == 0  # nothing runs while latched
    m.idle(800)  # the carriage comes to rest where the steps put it
    assert m.steps.tolist() == steps.tolist()
    assert np.abs(m.counts - steps[:2]).max() <= 1
    with pytest.raises(Overrun):
        m.write(_motion(np.zeros((600, 3))))
    m.reset()
    assert m.state == OK


def test_a_hard_limit_switch_latches_estop_in_the_period_it_trips():
    m = _machine("[axes.x]\ntravel_max = 1.0\n[plant]\nswitch_overtravel = 0.5\n")
    m.write(_motion(np.tile([1, 0, 0], (512, 1))))  # 50 mm/s towards +x
    while m.state == OK and m.ring.ready:
        ran = m.run(50)
    assert m.state == ESTOP and ran.tripped == "x+"
    assert "hard limit x+" in m.reason
    # step output stopped in the tripping period: the carriage (lagging the steps) is
    # just past the switch at 1.5 mm, the steps no further than it can lag
    assert m.carriage[0] > 1.5 and m.carriage[0] - 1.5 < 50 * T
    assert m.steps[0] / 160 - m.carriage[0] < 50 * lag(CFG.plant_modes("x")) * 1.05


def test_plant_matches_the_continuous_model():
    """The FOH discretisation equals the continuous modes driven by the same linear
    interpolation of the command, at every period end."""
    modes = CFG.plant_modes("y")
    plant = AxisPlant(modes, T)
    rng = np.random.default_rng(3)
    command = np.cumsum(rng.integers(-2, 3, 4000)) / 160.0
    got = plant.run(command[:1500])
    got = np.concatenate((got, plant.run(command[1500:])))  # state carried over
    num, den = [1.0], [1.0]
    for f, z in modes:
        w = 2 * math.pi * f
        num = np.polymul(num, [w * w])
        den = np.polymul(den, [1.0, 2 * z * w, w * w])
    t = np.arange(len(command) + 1) * T
    _, want, _ = signal.lsim((num, den), np.concatenate(([0.0], command)), t, interp=True)
    assert np.abs(got - want[1:]).max() < 1e-9 * np.abs(command).max()


def test_plant_lag_at_constant_speed_and_exact_rest():
    m = _machine()
    m.write(_motion(np.tile([1, 1, 1], (512, 1))))  # 50 mm/s on every axis
    m.run(512)
    behind = m.steps[:3] / 160 - m.carriage
    want = [50 * lag(CFG.plant_modes(a)) for a in "xyz"]
    assert behind == pytest.approx(want, rel=1e-4)
    assert 0.02 < min(want) and max(want) < 0.1  # tens of µm, as the thesis measured
    m.idle(2000)
    assert m.carriage == pytest.approx(m.steps[:3] / 160, rel=1e-9)


def _smooth_random_motion(rng, n: int, vmax_steps: float) -> np.ndarray:
    """Integer steps per period following a smooth random speed up to ``vmax_steps``."""
    knots = rng.uniform(-vmax_steps, vmax_steps, n // 2000 + 2)
    speed = np.interp(np.arange(n), np.linspace(0, n, len(knots)), knots)
    pos = np.rint(np.cumsum(speed))
    return np.diff(np.concatenate(([0.0], pos))).astype(np.int64)


def test_encoder_counts_follow_the_carriage_over_long_random_motion():
    rng = np.random.default_rng(11)
    steps = _smooth_random_motion(rng, 400_000, 3.0)  # up to 150 mm/s, 50 s
    plant = AxisPlant(CFG.plant_modes("x"), T)
    x = plant.run(np.cumsum(steps) / 160.0)
    enc = QuadratureEncoder(160.0, 0.0, oversample=125)  # a 1 MHz decoder
    counts = np.concatenate([enc.run(x[i:i + 4096]) for i in range(0, len(x), 4096)])
    assert enc.illegal == 0
    assert np.abs(counts - x * 160.0).max() <= 0.5 + 1e-9  # within one count, every period
    assert np.abs(np.diff(np.floor(x * 160 + 0.5))).max() >= 2  # sub-samples were needed


def test_illegal_transitions_are_counted_when_the_motion_is_too_fast():
    x = np.arange(1, 2001) * 2.5 / 160.0  # 2 or 3 counts a period: both lines change,
    # or 3 forward look like 1 back
    enc = QuadratureEncoder(160.0, 0.0, oversample=1)  # the decoder at the control rate
    counts = enc.run(x)
    assert enc.illegal > 0
    assert abs(counts[-1] - 5000) > 100  # it lost track
    fine = QuadratureEncoder(160.0, 0.0, oversample=8)
    assert fine.run(x)[-1] == 5000 and fine.illegal == 0


def test_decoder_rate_below_the_control_rate_is_refused():
    with pytest.raises(ValueError, match="encoders.decoder_rate must be at least"):
        parse_machine("[encoders]\ndecoder_rate = 1000.0\n")


def test_bad_command_entries_are_refused_by_the_frame_decoder():
    bad = frames.command_entry(frames.CMD_SPINDLE, on=2, ccw=0, rpm=100.0)
    with pytest.raises(Exception, match="entry 0: spindle flags"):
        frames.decode(frames.encode(frames.KIND_STEPS, 1, 0, 0, bad))
    zero = frames.command_entry(frames.CMD_DWELL, periods=0)
    with pytest.raises(Exception, match="at least one period"):
        frames.decode(frames.encode(frames.KIND_STEPS, 1, 0, 0, zero))
    for mode, angle in [(3, 0.0), (0, -1.0), (1, 360.5), (2, float("nan"))]:
        bad = frames.command_entry(frames.CMD_ORIENT, mode=mode, angle=angle)
        with pytest.raises(Exception, match="entry 0: orientation mode must be 0-2"):
            frames.decode(frames.encode(frames.KIND_STEPS, 1, 0, 0, bad))
    unknown = frames.command_entry(frames.CMD_ORIENT, mode=0, angle=0.0)
    unknown["cmd"] = 5
    with pytest.raises(Exception, match="cmd 5 is not a ready command"):
        frames.decode(frames.encode(frames.KIND_STEPS, 1, 0, 0, unknown))


def _line(a, b) -> LineMove:
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    return LineMove(a, d / np.linalg.norm(d), float(np.linalg.norm(d)), None, None)


def test_contour_error_is_the_distance_to_the_path_not_the_lag():
    """A circle followed 20 ms late and 10 µm outside: contour error 10 µm, tracking the
    lag's chord."""
    r, w = 10.0, 2.0  # mm, rad/s
    path_t = np.arange(0, 3.0, 2.5e-4)
    circle = lambda t: r * np.stack((np.cos(w * t), np.sin(w * t)), axis=1)
    times = np.arange(0.1, 2.9, 1e-3)
    measured = circle(times - 0.02) * (r + 0.01) / r
    ref = circle(times)
    e = contour_errors(path_t, circle(path_t), times, ref, ref, measured, np.zeros((0, 2)))
    assert e.contour == pytest.approx(0.01, rel=1e-3)
    chord = np.hypot((r + 0.01) * math.cos(w * 0.02) - r, (r + 0.01) * math.sin(w * 0.02))
    assert e.tracking == pytest.approx(chord, rel=1e-9)


def test_corner_area_integrates_the_error_about_each_corner():
    moves = [_line([0, 0, 0], [10, 0, 0]), _line([10, 0, 0], [10, 10, 0]),
             _line([10, 10, 0], [10, 10, 5]), _line([10, 10, 5], [20, 10, 5])]
    pts = corners(moves, [0, 1])
    assert pts.tolist() == [[10.0, 0.0]]  # the plunge makes no corner in x-y
    path_t = np.arange(0, 2.0, 1e-3)
    s = path_t * 10.0  # mm along the L
    path = np.where(s[:, None] < 10, np.stack((s, 0 * s), 1),
                    np.stack((10 + 0 * s, s - 10), 1))
    times = path_t[100:1900]
    inside = path[100:1900] + np.where(s[100:1900, None] < 10, [0.0, 0.002], [-0.002, 0.0])
    e = contour_errors(path_t, path, times, path[100:1900], path[100:1900], inside, pts)
    # 2 µm off over the 2 mm of path within 1 mm of the corner, minus the corner's square
    assert e.corner_areas[0] == pytest.approx(0.002 * 2.0, rel=0.01)
    assert e.contour.max() == pytest.approx(0.002, rel=1e-6)


def test_a_long_dwell_runs_in_bounded_chunks():
    m = _machine()
    m.write(frames.command_entry(frames.CMD_DWELL, periods=1_000_000))  # 125 s
    ran = m.run(2**62)
    assert ran.ticks == 1_000_000 == m.period and m.entries == 1
    assert sum(len(s) for s in ran.samples) == 1_000_000 // 8  # encoders sampled at 1 kHz
    assert m.steps.tolist() == [0] * frames.STEP_AXES


def test_a_carriage_coasting_onto_a_switch_while_settling_latches_estop():
    """The switches stay live after the last entry: at 50 mm/s into a stop 1 µm short of
    the switch, the plant's overshoot trips it while settling; the plant runs on."""
    m = _machine("[plant]\nswitch_overtravel = 0.001\n")
    m.reset_job(np.array([(150 - 5) * 160, 0, 0]))
    m.write(_motion(np.tile([1, 0, 0], (512, 1))))
    m.run(512)
    m.write(_motion(np.tile([1, 0, 0], (288, 1))))
    assert m.run(288).tripped is None and m.state == OK  # lagging: not there yet
    ran = m.idle(2000)
    assert ran.ticks == 2000 and ran.tripped == "x+"
    assert m.state == ESTOP and "settling" in m.reason
    assert m.idle(100).tripped is None  # latched: said once
