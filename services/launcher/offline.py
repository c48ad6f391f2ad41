"""The offline commands: nothing starts, nothing moves (profile, check, plan, spectrum)."""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from motion.profiles import ORDER_NAMES, InfeasibleProfile, Limits, plan_profile
from motion.spectrum import amplitude_spectrum, threshold_frequency
from protocol.config import load_machine

AXES = ("x", "y", "z")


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


def cmd_check(args: argparse.Namespace) -> int:
    from services.interpreter.interpreter import Interpreter, Options
    from services.interpreter.summary import ProgramSummary
    status, results = 0, []
    for name in args.programs:
        try:
            text = Path(name).read_text(encoding="utf-8", errors="strict")
        except (OSError, UnicodeDecodeError) as exc:
            print(f"{name}: cannot read: {exc}", file=sys.stderr)
            status = 1
            continue
        interp = Interpreter(text, Options(file=name))
        summary = ProgramSummary()
        for block in interp.check():
            summary.add(block)
        errors = [str(e) for e in interp.errors]
        if errors:
            status = 1
            for e in errors:
                print(e, file=sys.stderr)
        bbox = summary.bbox
        estimate = None if errors else _estimate(text, name, args)
        results.append({"program": name, "valid": not errors, "errors": errors,
                        "blocks": summary.blocks, "moves": summary.moves,
                        "arcs": summary.arcs, "length": summary.length,
                        "dwell": summary.dwell, "bbox": bbox, "estimated_time": estimate})
        if not errors and not args.json:
            box = ("" if bbox is None else " box " + " ".join(
                f"{a}[{lo:.3f}, {hi:.3f}]" for a, lo, hi in zip("XYZ", *bbox)))
            time_ = "" if estimate is None else f", about {estimate:.2f} s"
            print(f"{name}: ok, {summary.blocks} blocks ({summary.moves} lines, "
                  f"{summary.arcs} arcs), path {summary.length:.3f} mm{box}{time_}")
    if args.json:
        print(json.dumps(results, indent=1))
    return status


def _estimate(text: str, name: str, args: argparse.Namespace) -> float | None:
    """The planned cycle time on the machine (None when a block cannot be planned)."""
    from services.planner.offline import PlanError, plan_program
    try:
        return plan_program(text, load_machine(getattr(args, "machine", None)),
                            file=name).cycle_time
    except PlanError:
        return None


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"{path}: cannot read: {exc}", file=sys.stderr)
        return None


def _plan(args: argparse.Namespace):
    from services.interpreter.errors import GCodeError
    from services.planner.offline import PlanError, plan_program
    text = _read(args.program)
    if text is None:
        return None
    try:
        return plan_program(text, load_machine(args.machine), args.profile, args.program,
                            tolerance=args.tolerance, blend=args.blend,
                            rapid_profile=args.rapid_profile)
    except (GCodeError, PlanError) as exc:
        print(str(exc), file=sys.stderr)
        return None


def cmd_plan(args: argparse.Namespace) -> int:
    plan = _plan(args)
    if plan is None:
        return 1
    result = {"program": args.program, "cycle_time": plan.cycle_time,
              "path_length": plan.path_length, "planning_time": plan.planning_time,
              "blocks": [vars(b) for b in plan.blocks]}
    if args.verify:
        result["verify"] = _verify(plan, load_machine(args.machine))
    if args.out:
        if not args.samples or args.samples <= 0:
            print("snapcnc plan: --out needs --samples RATE (Hz)", file=sys.stderr)
            return 2
        result["samples"] = _write_samples(plan, args.samples, args.out)
    if args.json:
        print(json.dumps(result, indent=1))
        return 0 if not result.get("verify", {}).get("violations") else 1
    print(f"{'line':>6} {'kind':<6} {'length mm':>11} {'time s':>9} {'peak mm/s':>10}  bound")
    for b in plan.blocks:
        print(f"{b.line:6d} {b.kind:<6} {b.length:11.4f} {b.duration:9.4f} "
              f"{b.peak_speed:10.3f}  {b.bound}")
    print(f"cycle time {plan.cycle_time:.4f} s, path {plan.path_length:.3f} mm, "
          f"{len(plan.blocks)} moves planned in {plan.planning_time * 1e3:.1f} ms")
    if args.verify:
        v = result["verify"]
        print(f"verified at {v['rate']:g} Hz: " + ("no limit exceeded" if not v["violations"]
                                                  else "; ".join(v["violations"])))
    if args.out:
        print(f"wrote {result['samples']['count']} samples at {args.samples:g} Hz to {args.out}")
    return 0 if not result.get("verify", {}).get("violations") else 1


def _verify(plan, cfg, rate: float = 8000.0) -> dict:
    """Sample the exact motion and compare each axis and the path with the limits its
    profiles limit (a trapezoid limits v and a; jerk adds j; snap all four)."""
    t, state = plan.samples(rate)
    order = min((m.move.profile.order if hasattr(m.move, "profile") else m.move.order
                 for m in plan.moves), default=4)
    names = ("v", "a", "j", "d")[:order]
    axis_lim = np.array([a.limits for a in cfg.axes]).T
    path_lim = np.array(cfg.path_limits)
    out = []
    for r, name in enumerate(names, start=1):
        comp = np.abs(state[r]).max(axis=1)
        mag = np.linalg.norm(state[r], axis=0).max()
        for i, ax in enumerate(AXES):
            if comp[i] > axis_lim[r - 1, i] * (1 + 1e-6):
                out.append(f"{ax} |{name}| {comp[i]:.6g} > {axis_lim[r - 1, i]:g}")
        if mag > path_lim[r - 1] * (1 + 1e-6):
            out.append(f"path |{name}| {mag:.6g} > {path_lim[r - 1]:g}")
    return {"rate": rate, "samples": len(t), "limited": list(names), "violations": out}


def _write_samples(plan, rate: float, out: str) -> dict:
    t, state = plan.samples(rate)
    names = ("position", "v", "a", "j", "snap")
    if out.endswith(".npz"):
        np.savez_compressed(out, t=t, **{n: state[i].T for i, n in enumerate(names)})
    else:
        header = ["t"] + [f"{n}_{a}" if n != "position" else a for n in names for a in AXES]
        with open(out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(np.column_stack([t] + [state[i, j] for i in range(5)
                                               for j in range(3)]).tolist())
    return {"count": len(t), "file": out}


def cmd_spectrum(args: argparse.Namespace) -> int:
    if args.program:
        plan = _plan(args)
        if plan is None:
            return 1
        _, state = plan.samples(args.rate)
        signals = {ax: state[2, i] for i, ax in enumerate(AXES)}
    else:
        if None in (args.order, args.dx, args.v, args.a):
            print("snapcnc spectrum: give PROGRAM, or --order --dx --v --a [--j --d]",
                  file=sys.stderr)
            return 2
        try:
            p = plan_profile(args.order, args.dx, Limits(args.v, args.a, args.j, args.d))
        except InfeasibleProfile as exc:
            print(f"snapcnc spectrum: {exc}", file=sys.stderr)
            return 2
        n = int(np.floor(p.duration * args.rate + 1e-9)) + 1
        signals = {"x": p.evaluate(np.arange(n) / args.rate)[2]}
    result, spectra = {}, {}
    for ax, a in signals.items():
        freqs, amps = amplitude_spectrum(a, args.rate)
        spectra[ax] = amps
        result[ax] = threshold_frequency(freqs, amps, args.threshold)
    if args.out:
        with open(args.out, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["f"] + list(spectra))
            w.writerows(np.column_stack([freqs] + list(spectra.values())).tolist())
    if args.json:
        print(json.dumps({"rate": args.rate, "threshold": args.threshold, "axes": result}))
        return 0
    for ax, r in result.items():
        print(f"{ax}: under {args.threshold:g} from {r['first_below']:.3f} Hz on (last bin "
              f"above {r['last_above']:.3f} Hz, crossing {r['crossing']:.2f} Hz)")
    return 0
