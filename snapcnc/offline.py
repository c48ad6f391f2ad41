"""The offline commands: nothing starts, nothing moves (profile, check, plan, spectrum)."""
from __future__ import annotations

import argparse
import csv
from collections import Counter
import errno
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from motion.profiles import ORDER_NAMES, InfeasibleProfile, Limits, plan_profile
from motion.spectrum import bin_frequencies, threshold_frequency_by_parts
from protocol.config import ConfigError, load_machine
from snapcnc.progress import ReadProgress
from snapcnc.samples import AXES, LimitCheck, SampleFile
from snapcnc import spectrum_files
from snapcnc.spectrum_files import AccelerationFiles

VERIFY_RATE = 8000.0  # Hz: plan --verify samples the exact motion at this rate


def cmd_profile(args: argparse.Namespace) -> int:
    if args.laws_table:
        return _laws_table(args.json)
    if args.hermite_tables:
        return _hermite_tables(args.json)
    if args.dx is None:
        print("snapcnc profile: --dx is required", file=sys.stderr)
        return 2
    if args.law:
        return _law(args)
    if not (math.isfinite(args.v) and math.isfinite(args.a)):
        print("snapcnc profile: --order needs --v and --a", file=sys.stderr)
        return 2
    try:
        p = plan_profile(args.order, args.dx, Limits(args.v, args.a, args.j, args.d))
    except InfeasibleProfile as exc:
        print(f"snapcnc profile: {exc}", file=sys.stderr)
        return 2
    out = {"order": args.order, "name": ORDER_NAMES[args.order], **p.periods,
           "duration": p.duration, "bound": p.bound}
    samples = _samples(p, args.samples, out)
    if samples is False:
        return 2
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{ORDER_NAMES[args.order]} profile (order {args.order}), dx {args.dx:g}: bound by "
          f"{p.bound}")
    for k in ("t_d", "t_j", "t_a", "t_v"):
        print(f"  {k} = {p.periods[k]:.9g} s")
    print(f"  duration = {p.duration:.9g} s")
    if samples is not None:
        print(f"{'t':>12} {'x':>14} {'v':>14} {'a':>14} {'j':>14} {'snap':>14}")
        for row in samples.T:
            print(" ".join(f"{x:14.6g}" if i else f"{x:12.6g}" for i, x in enumerate(row)))
    return 0


def _samples(p, count: int | None, out: dict):
    """``--samples N``: N evenly spaced exact samples of t, x, v, a, j, snap added to
    ``out`` (and returned as rows); None without the option, False (reported) if N < 2."""
    if count is None:
        return None
    if count < 2:
        print("snapcnc profile: --samples must be at least 2", file=sys.stderr)
        return False
    t = np.linspace(0.0, p.duration, count)
    samples = np.vstack((t, p.evaluate(t)))
    out["samples"] = {k: samples[i].tolist() for i, k in
                      enumerate(("t", "x", "v", "a", "j", "snap"))}
    return samples


def _laws_table(as_json: bool) -> int:
    """P1, P2: the laws' peak derivatives beside the published ones."""
    from motion.laws import LAWS, PUBLISHED, peak
    rows = {n: {"computed": [peak(c, k) for k in (1, 2, 3, 4)], "published": PUBLISHED[n]}
            for n, c in LAWS.items()}
    if as_json:
        print(json.dumps(rows))
        return 0
    print("law    max dS/dτ        max d2S/dτ2      max d3S/dτ3      max d4S/dτ4"
          "   (published)")
    for n, r in rows.items():
        c, p = r["computed"], r["published"]
        print(f"{n}  " + "  ".join(f"{c[k]:8.4f} ({p[k]:g})" for k in range(3))
              + f"  {c[3]:10.4f}")
    return 0


def _hermite_tables(as_json: bool) -> int:
    """H44, H61, H62, H53: the Hermite trajectories and baselines beside the published."""
    from motion.hermite import tables
    t = tables()
    if as_json:
        print(json.dumps(t))
        return 0
    print("H44: x -200 -> -350, dt 1, 1, 1 s     v_min (published)   max |a| (published)")
    for r in t["H44"]:
        print(f"  K = {r['K']:<4g}  {r['v_min']:10.2f} ({r['published'][0]:g})"
              f"  {r['a_max']:10.2f} ({r['published'][1]:g})")
    print("H62: x -100 -> 100, dt 1, 2.5, 1 s    v_max (published)   max |a| (published)")
    for r in t["H62"]:
        print(f"  K = {r['K']:<4g}  {r['v_max']:10.2f} ({r['published'][0]:g})"
              f"  {r['a_max']:10.2f} ({r['published'][1]:g})")
    for r in t["PCH-4"]:
        print(f"  {r['table']} PCH-4 ({r['duration']:.4f} s)  v {r['v']:9.2f} "
              f"({r['published'][0]:g})   max |a| {r['a_max']:9.2f} ({r['published'][1]:g})")
    for r in t["formulations"]:
        spans = ", ".join(f"{d:.3f}" for d in r["durations"])
        print(f"  {r['table']} {r['type']} (pieces {spans} s)  v {r['v']:9.2f} "
              f"({r['published'][0]:g})   max |a| {r['a_max']:9.2f} ({r['published'][1]:g})")
    print("H53: re-targeting at t_B = 2 s of -100 -> 100 (generic through -90, 90; 4.5 s)")
    for r in t["H53"]:
        d = r["max_diff_from_original"]
        print(f"  goal {r['goal']:6g}: ends at t {r['t_end']:.4f} s, x {r['x_end']:.12g}, "
              f"v {r['v_end']:.2e}, a {r['a_end']:.2e}; steps at t_B x {r['x_step']:.1e} "
              f"v {r['v_step']:.1e}, a {r['a_branch'][0]:.2f} -> {r['a_branch'][1]:.2f}; "
              f"from the original |x|,|v|,|a| <= {d[0]:.1e}, {d[1]:.1e}, {d[2]:.1e}")
    print("baselines          v exact  v on a 20 ms grid (published)   max |a| exact  20 ms "
          "(published)")
    for r in t["baselines"]:
        print(f"  {r['table']} {r['type']}  {r['v']:9.2f}  {r['v_20ms']:9.2f} "
              f"({r['published'][0]:g})   {r['a_max']:9.2f}  {r['a_max_20ms']:9.2f} "
              f"({r['published'][1]:g})")
    return 0


def _law(args: argparse.Namespace) -> int:
    from motion.families import plan_1d
    if args.dx is None:
        print("snapcnc profile: --law needs --dx", file=sys.stderr)
        return 2
    try:
        p = plan_1d(args.law, args.dx, Limits(args.v, args.a, args.j, args.d))
    except InfeasibleProfile as exc:
        print(f"snapcnc profile: {exc}", file=sys.stderr)
        return 2
    out = {"law": args.law, "dx": args.dx, "duration": p.duration, "bound": p.bound}
    if _samples(p, args.samples, out) is False:
        return 2
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.law} law, dx {args.dx:g}: duration {p.duration:.9g} s, bound by "
              f"{p.bound}")
    return 0


def interpreter_options(cfg, program: str) -> dict:
    """What the interpreter reads beside the program (``Options``): the machine's tool
    table (read, never written offline) and where its subroutine files are."""
    from gcode import tools
    from protocol.config import interpreter_files
    table = cfg.tool_table
    listed: dict = {}
    if table is not None:
        try:
            listed = tools.parse(table.read_text(encoding="utf-8"), str(table))
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{table}: cannot read the tool table (machine.tool_table): "
                              f"{exc}") from None
        except tools.ToolTableError as exc:
            raise ConfigError(str(exc)) from None
    return interpreter_files(cfg, program, listed)


def cmd_check(args: argparse.Namespace) -> int:
    from gcode.blocks import Message
    from gcode.interpreter import Interpreter, Options
    from gcode.summary import ProgramSummary, TimeBound
    cfg = load_machine(getattr(args, "machine", None))
    status, results = 0, []
    for name in args.programs:
        text = _read(name)
        if text is None:
            status = 1
            continue
        interp = Interpreter(text, Options(file=name, **interpreter_options(cfg, name)))
        summary, bound = ProgramSummary(), TimeBound.of(cfg)
        progress = ReadProgress.for_terminal(name, args.json, "checking")
        warnings = []
        for block in interp.check(runs=True):  # (plain lines as runs: gcode.plain)
            summary.add(block)
            bound.add(block)
            if isinstance(block, Message) and block.kind == "warning":
                warnings.append(f"{block.src.file}:{block.src.line}: warning: {block.text}")
            progress.show(interp.line_start[1], interp.read_fraction)
        progress.clear()
        if not args.json:
            for w in warnings:
                print(w, file=sys.stderr)
        counts = Counter(str(e) for e in interp.errors)  # (in the order first met)
        errors = list(counts)
        if errors:
            status = 1
            for e, n in counts.items():  # a loop's error once, with how often it came
                print(e if n == 1 else f"{e} ({n} times)", file=sys.stderr)
        text.close()
        planned = _planned_time(name, cfg, args) if args.time and not errors else None
        bbox = summary.bbox
        results.append({"program": name, "valid": not errors, "errors": errors,
                        "error_counts": [counts[e] for e in errors], "warnings": warnings,
                        "blocks": summary.blocks, "moves": summary.moves,
                        "arcs": summary.arcs, "length": summary.length,
                        "dwell": summary.dwell, "bbox": bbox,
                        "time_bound": None if errors else bound.seconds,
                        "planned_time": planned})
        if not errors and not args.json:
            box = ("" if bbox is None else " box " + " ".join(
                f"{a}[{lo:.3f}, {hi:.3f}]" for a, lo, hi in zip("XYZ", *bbox)))
            time_ = (f", planned {planned:.2f} s" if planned is not None else
                     f", at least {bound.seconds:.2f} s (the programmed speeds, no "
                     "acceleration; --time plans it)")
            print(f"{name}: ok, {summary.blocks} blocks ({summary.moves} lines, "
                  f"{summary.arcs} arcs), path {summary.length:.3f} mm{box}{time_}")
    if args.json:
        print(json.dumps(results, indent=1))
    return status


def _planned_time(name: str, cfg, args: argparse.Namespace) -> float | None:
    """``check --time``: the cycle time the real planner gives (None, said, when a block
    cannot be planned)."""
    from planning.stream import PlanError, PlanStream
    text = _read(name)
    if text is None:
        return None
    stream = PlanStream(text, cfg, file=name,
                        interpreter_options=interpreter_options(cfg, name))
    progress = ReadProgress.for_terminal(name, args.json, "planning")
    try:
        for _ in stream:
            progress.show(stream.line, stream.fraction)
    except PlanError as exc:
        progress.clear()
        print(f"{exc} (no planned time)", file=sys.stderr)
        return None
    finally:
        text.close()
    progress.clear()
    return stream.cycle_time


def _read(path: str):
    """The program file as the interpreter reads it, a window at a time
    (``snapcnc.program_file``: memory is the window, not the program); None, said, where
    it cannot be read or is not UTF-8."""
    from snapcnc.program_file import FileText
    try:
        return FileText(path)
    except (OSError, ValueError) as exc:
        print(f"{path}: cannot read: {exc}", file=sys.stderr)
        return None


def _stream(args: argparse.Namespace):
    """The program's :class:`PlanStream`, its text interpreted once first so that a
    G-code error is said before any output (None, said, on an error)."""
    from gcode.errors import GCodeError
    from gcode.interpreter import Interpreter, Options
    from planning.stream import PlanStream
    text = _read(args.program)
    if text is None:
        return None
    cfg = load_machine(args.machine)
    options = interpreter_options(cfg, args.program)
    progress = ReadProgress.for_terminal(args.program, args.json, "checking")
    interp = Interpreter(text, Options(file=args.program, **options))  # (its windows are
    # read again by the plan: the file, not its text, is what is kept)
    try:
        for _ in interp.blocks():
            progress.show(interp.line_start[1], interp.read_fraction)
    except GCodeError as exc:
        progress.clear()
        print(str(exc), file=sys.stderr)
        return None
    progress.clear()
    return PlanStream(text, cfg, args.profile, args.program, tolerance=args.tolerance,
                      blend=args.blend, rapid_profile=args.rapid_profile,
                      interpreter_options=options)


def _run_stream(stream, args, on_rows, sinks: list) -> str | None:
    """Plan ``stream`` to its end: each placement's rows to ``on_rows``, its moves
    sampled at each sink's ``rate`` for its ``chunk`` (and each move to its ``move``,
    if it has one).
    The error message when a block cannot be planned, else None."""
    from planning.stream import PlanError
    from motion.trajectory import Sampling
    origin = np.asarray(stream.origin, dtype=float)
    samplings = [(Sampling(origin, sink.rate), sink) for sink in sinks]
    progress = ReadProgress.for_terminal(args.program, args.json, "planning")
    try:
        for placement in stream:
            progress.clear()
            on_rows(placement.rows)
            for m in placement.moves:
                for sampling, sink in samplings:
                    if hasattr(sink, "move"):
                        sink.move(m.move)
                    for chunk in sampling.add(m):
                        sink.chunk(*chunk)
            progress.show(stream.line, stream.fraction)
    except PlanError as exc:
        progress.clear()
        return str(exc)
    progress.clear()
    for sampling, sink in samplings:
        for chunk in sampling.finish(stream.cycle_time):
            sink.chunk(*chunk)
    return None


def cmd_plan(args: argparse.Namespace) -> int:
    if args.out and (not args.samples or args.samples <= 0):
        print("snapcnc plan: --out needs --samples RATE (Hz)", file=sys.stderr)
        return 2
    stream = _stream(args)
    if stream is None:
        return 1
    check = LimitCheck(load_machine(args.machine), VERIFY_RATE) if args.verify else None
    try:
        out_file = SampleFile(args.out, args.samples) if args.out else None
    except OSError as exc:
        print(f"snapcnc plan: --out {args.out}: {exc.strerror}", file=sys.stderr)
        return 1
    sinks = [sink for sink in (check, out_file) if sink is not None]
    rows = [0]
    if args.json:  # one JSON document, written as the rows come (a row per line)
        sys.stdout.write("{" + f'"program": {json.dumps(args.program)}, "blocks": [')

        def on_rows(batch) -> None:
            for b in batch:
                sys.stdout.write(("\n" if not rows[0] else ",\n") + json.dumps(vars(b)))
                rows[0] += 1
    else:
        print(f"{'line':>6} {'kind':<6} {'length mm':>11} {'time s':>9} {'peak mm/s':>10}"
              "  bound")

        def on_rows(batch) -> None:
            for b in batch:
                print(f"{b.line:6d} {b.kind:<6} {b.length:11.4f} {b.duration:9.4f} "
                      f"{b.peak_speed:10.3f}  {b.bound}")
            rows[0] += len(batch)
    try:
        error = _run_stream(stream, args, on_rows, sinks)
    except BaseException as exc:
        if out_file:
            out_file.abort()
        if isinstance(exc, OSError):  # (the --out file's disk full, say)
            print(f"\nsnapcnc plan: {exc}", file=sys.stderr)
            return 1
        raise
    if error is not None and out_file:
        out_file.abort()
    result = {"cycle_time": stream.cycle_time, "path_length": stream.path_length,
              "planning_time": stream.planning_time}
    if error is not None:
        result = {"error": error}
    else:
        if check:
            result["verify"] = check.result()
        if out_file:
            result["samples"] = out_file.close()
    failed = error is not None or bool(result.get("verify", {}).get("violations"))
    if args.json:
        tail = json.dumps(result)[1:]
        sys.stdout.write("\n]," + tail + "\n")
        if error is not None:
            print(error, file=sys.stderr)
        return 1 if failed else 0
    if error is not None:
        print(error, file=sys.stderr)
        return 1
    print(f"cycle time {stream.cycle_time:.4f} s, path {stream.path_length:.3f} mm, "
          f"{rows[0]} moves planned in {stream.planning_time * 1e3:.1f} ms")
    if check:
        v = result["verify"]
        print(f"verified at {v['rate']:g} Hz: " + ("no limit exceeded" if not v["violations"]
                                                  else "; ".join(v["violations"])))
    if out_file:
        print(f"wrote {result['samples']['count']} samples at {args.samples:g} Hz to {args.out}")
    return 1 if failed else 0


def cmd_spectrum(args: argparse.Namespace) -> int:
    if not args.program and None in (args.order, args.dx, args.v, args.a):
        print("snapcnc spectrum: give PROGRAM, or --order --dx --v --a [--j --d]",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="snapcnc-spectrum-") as folder:
        try:
            return _spectrum(args, Path(folder))
        except OSError as exc:  # (a full disk: the samples and matrices are in folder)
            room = exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
            print(f"snapcnc spectrum: {exc}" + (
                f" (its temporary files, about 140 bytes a sample, are in {folder}: set "
                "TMPDIR to a larger disk or lower --rate)" if room else ""), file=sys.stderr)
            return 1


def _spectrum(args: argparse.Namespace, folder: Path) -> int:
    """The acceleration of PROGRAM (or of the profile) sampled into ``folder``, then
    transformed; the exit status."""
    if args.program:
        stream = _stream(args)
        if stream is None:
            return 1
        acc = AccelerationFiles(args.rate, AXES, folder)
        error = _run_stream(stream, args, lambda rows: None, [acc])
        del stream  # the program's text: the FFT's blocks come in its place
        if error is not None:
            print(error, file=sys.stderr)
            return 1
    else:
        try:
            p = plan_profile(args.order, args.dx, Limits(args.v, args.a, args.j, args.d))
        except InfeasibleProfile as exc:
            print(f"snapcnc spectrum: {exc}", file=sys.stderr)
            return 2
        acc = AccelerationFiles(args.rate, ("x",), folder)
        t = np.arange(int(np.floor(p.duration * args.rate + 1e-9)) + 1) / args.rate
        acc.chunk(t, (None, None, p.evaluate(t)[2][None]))
    return _spectrum_out(args, acc)


def _spectrum_out(args: argparse.Namespace, acc: AccelerationFiles) -> int:
    """Each axis's threshold frequency printed, and the spectra to ``--out``, a block of
    bins at a time."""
    progress = ReadProgress.for_terminal(args.program or "the profile", args.json,
                                         "transforming")
    n, spectra = acc.count, acc.spectra(lambda share: progress.show(None, share))
    progress.clear()
    bins = n // 2 + 1
    result = {ax: threshold_frequency_by_parts(amps, bins, n, args.rate, args.threshold,
                                               spectrum_files.BLOCK)
              for ax, amps in spectra.items()}
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["f"] + list(spectra))
            for k0 in range(0, bins, spectrum_files.BLOCK):
                k = np.arange(k0, min(k0 + spectrum_files.BLOCK, bins))
                w.writerows(np.column_stack([bin_frequencies(k, n, args.rate)] + [
                    amps(k0, k[-1] + 1) for amps in spectra.values()]).tolist())
    if args.json:
        print(json.dumps({"rate": args.rate, "threshold": args.threshold, "axes": result}))
        return 0
    for ax, r in result.items():
        print(f"{ax}: under {args.threshold:g} from {r['first_below']:.3f} Hz on (last bin "
              f"above {r['last_above']:.3f} Hz, crossing {r['crossing']:.2f} Hz)")
    return 0
