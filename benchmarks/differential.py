"""``python -m benchmarks.differential``: snapcnc's interpreter against LinuxCNC's own
(``rs274`` of the Debian package ``linuxcnc-uspace``), program by program — the canonical
motion of each (every rapid, feed, arc and dwell, in machine millimetres) compared, and
what each refuses.

Both get the same inputs: the program, a tool table (tools 1–20; rs274 reads it in its
machine's inches, snapcnc in mm), a fresh parameter file, block delete on, and the same
subroutine path (the program's folder, then the corpus's subroutine libraries).  rs274
prints its canonical calls in program coordinates at 4 decimals, with the offsets as calls
of their own: they are applied here as LinuxCNC's canon applies them (G92, the XY
rotation, the work offset, the tool's), so a difference is one of motion, not of
bookkeeping.  Points agree when within 3e-4 program units (the rounding of the 4 printed
decimals of a point and its offsets).

The results, counted honestly (every file falls in exactly one row): docs/results.md
"LinuxCNC's programs, move by move".
"""
from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

from gcode.blocks import Arc, Dwell, Line
from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from gcode.tools import Tool, format_file
from protocol.config import subroutine_reader

RS274 = shutil.which("rs274")
CORPUS = Path(__file__).resolve().parents[2] / "shared" / "corpus" / "linuxcnc"
LIBRARIES = ("nc_files/ngcgui_lib", "nc_files/ngcgui_lib/utilitysubs",
             "nc_files/remap-subroutines", "nc_files/remap_lib/common_nc_subs")
CANON = re.compile(r"^\s*\d+ N\S*\s+([A-Z_0-9]+)\((.*)\)\s*$")
INCH = 25.4
POINT_TOLERANCE = 3e-4  # program units
TIMEOUT_S = 120.0
TOOLS = {n: Tool(n, n, {"z": 2.54 * n}, 0.254 * n) for n in range(1, 21)}  # mm


@dataclass(frozen=True)
class Motion:
    """One canonical motion: ``kind`` rapid, feed, arc or dwell; points in machine mm."""
    kind: str
    end: tuple[float, ...] = ()
    center: tuple[float, ...] = ()
    normal: tuple[float, ...] = ()  # an arc's: it turns counterclockwise about it
    turns: int = 0
    seconds: float = 0.0
    tolerance: float = POINT_TOLERANCE  # mm: the rounding of what rs274 printed

    def agrees(self, other: "Motion") -> bool:
        tol = max(self.tolerance, other.tolerance)
        if self.kind != other.kind:
            return False
        if self.kind == "dwell":
            return abs(self.seconds - other.seconds) <= 1e-4
        if not _near(self.end, other.end, tol):
            return False
        return self.kind != "arc" or (_near(self.center, other.center, tol)
                                      and _near(self.normal, other.normal, 1e-6)
                                      and self.turns == other.turns)

    def describe(self) -> str:
        if self.kind == "dwell":
            return f"dwell {self.seconds:g} s"
        where = " ".join(f"{a}{v:.4f}" for a, v in zip("XYZ", self.end))
        return where and f"{self.kind} to {where}" + (
            f" about {' '.join(f'{v:.4f}' for v in self.center)} ({self.turns} turns "
            f"about {' '.join(f'{v:+.3f}' for v in self.normal)})"
            if self.kind == "arc" else "")


def _near(a, b, tol: float) -> bool:
    return all(abs(x - y) <= tol + 1e-9 * abs(x) for x, y in zip(a, b))


class Canon:
    """LinuxCNC's canon as rs274 prints it, turned into machine motion: the offsets and
    units as they were when each call came (``rotate_and_offset``)."""

    PLANES = {"CANON_PLANE_XY": (0, 1, 2), "CANON_PLANE_XZ": (2, 0, 1),
              "CANON_PLANE_YZ": (1, 2, 0)}  # ARC_FEED's first, second and axis coordinates

    def __init__(self) -> None:
        self.k = 1.0  # mm per program unit
        self.g5x = [0.0] * 3
        self.g92 = [0.0] * 3
        self.rotation = 0.0
        self.tool = [0.0] * 3
        self.plane = self.PLANES["CANON_PLANE_XY"]
        self.here = (0.0, 0.0, 0.0)
        self.motions: list[Motion] = []

    def machine(self, p: list[float]) -> tuple[float, float, float]:
        x, y, z = (p[i] * self.k + self.g92[i] for i in range(3))
        if self.rotation:
            c, s = math.cos(math.radians(self.rotation)), math.sin(math.radians(self.rotation))
            x, y = x * c - y * s, x * s + y * c
        return tuple(v + self.g5x[i] + self.tool[i] for i, v in enumerate((x, y, z)))

    def call(self, name: str, args: str) -> None:
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d*)?(?:e[-+]?\d+)?", args)]
        if name == "USE_LENGTH_UNITS":
            self.k = INCH if "INCHES" in args else 1.0
        elif name == "SET_G5X_OFFSET":
            self.g5x = [v * self.k for v in nums[1:4]]
        elif name == "SET_G92_OFFSET":
            self.g92 = [v * self.k for v in nums[:3]]
        elif name == "SET_XY_ROTATION":
            self.rotation = nums[0]
        elif name == "USE_TOOL_LENGTH_OFFSET":
            self.tool = [v * self.k for v in nums[:3]]
        elif name == "SELECT_PLANE":
            self.plane = self.PLANES.get(args.strip(), self.plane)
        elif name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED"):
            self.here = self.machine(nums[:3])
            self.motions.append(Motion("rapid" if name == "STRAIGHT_TRAVERSE" else "feed",
                                       self.here, tolerance=POINT_TOLERANCE * self.k))
        elif name == "ARC_FEED":
            first, second, axis = self.plane
            end, center = [0.0] * 3, [0.0] * 3
            end[first], end[second], end[axis] = nums[0], nums[1], nums[5]
            center[first], center[second] = nums[2], nums[3]
            here = self._program(self.here)
            center[axis] = here[axis]
            self.here = self.machine(end)
            normal = [0.0] * 3
            normal[axis] = math.copysign(1.0, nums[4])
            if self.rotation:
                c = math.cos(math.radians(self.rotation))
                s = math.sin(math.radians(self.rotation))
                normal[0], normal[1] = normal[0] * c - normal[1] * s, normal[0] * s + normal[1] * c
            self.motions.append(Motion("arc", self.here, self.machine(center), tuple(normal),
                                       abs(int(nums[4])), tolerance=POINT_TOLERANCE * self.k))
        elif name == "DWELL":
            self.motions.append(Motion("dwell", seconds=nums[0]))

    def _program(self, m) -> list[float]:
        x, y, z = (m[i] - self.g5x[i] - self.tool[i] for i in range(3))
        if self.rotation:
            c, s = math.cos(math.radians(self.rotation)), math.sin(math.radians(self.rotation))
            x, y = x * c + y * s, -x * s + y * c
        return [(v - self.g92[i]) / self.k for i, v in enumerate((x, y, z))]


@dataclass
class Outcome:
    motions: list[Motion]
    error: str | None  # the message it stopped with (None: it ran to its end)
    code: str | None = None  # snapcnc's error code ("unsupported": a feature refused)

    def __post_init__(self) -> None:
        """Straight moves shorter than the printing's rounding dropped (rs274 prints a
        move of 1e-9 in, and one to where it is; snapcnc drops only a move of length 0)."""
        kept, here = [], (0.0, 0.0, 0.0)
        for m in self.motions:
            if m.kind in ("rapid", "feed") and _near(m.end, here, m.tolerance):
                continue
            kept.append(m)
            here = m.end or here
        self.motions = kept


def rs274(program: Path, tools: dict[int, Tool], dirs: list[Path]) -> Outcome:
    """rs274 on ``program`` (run in its folder, its own HOME, a fresh parameter file)."""
    with tempfile.TemporaryDirectory(prefix="snapcnc-rs274-") as tmp:
        t = Path(tmp)
        (t / "p.var").write_text("")
        inch = {n: replace(tool, offsets={a: v / INCH for a, v in tool.offsets.items()},
                           diameter=tool.diameter / INCH) for n, tool in tools.items()}
        (t / "tools.tbl").write_text(format_file(inch))
        (t / "x.ini").write_text("[RS274NGC]\nPARAMETER_FILE = " + str(t / "p.var") +
                                 "\nSUBROUTINE_PATH = " + ":".join(map(str, dirs)) + "\n")
        try:
            res = subprocess.run([RS274, "-g", "-b", "-i", str(t / "x.ini"), "-t",
                                  str(t / "tools.tbl"), str(program.resolve())],
                                 capture_output=True, text=True, timeout=TIMEOUT_S,
                                 cwd=program.parent, env={"HOME": tmp, "PATH": "/usr/bin:/bin"},
                                 errors="replace")
        except subprocess.TimeoutExpired:
            return Outcome([], f"(no end within {TIMEOUT_S:g} s)")
    canon = Canon()
    for m in map(CANON.match, res.stdout.splitlines()):
        if m:
            canon.call(m.group(1), m.group(2))
    said = [line for line in res.stderr.splitlines() if line.strip() not in ("executing", "")]
    return Outcome(canon.motions, (said[0] if said else "error") if res.returncode else None)


def snapcnc(program: Path, tools: dict[int, Tool], dirs: list[Path]) -> Outcome:
    """snapcnc's interpreter on ``program``, with the same tool table and subroutine path."""
    text = program.read_text(encoding="utf-8", errors="replace")
    interp = Interpreter(text, Options(file=program.name, tools=tools, only_listed_tools=True,
                                       subroutine_file=subroutine_reader(dirs)))
    motions: list[Motion] = []
    try:
        for b in interp.blocks():
            if isinstance(b, Arc):
                motions.append(Motion("arc", b.end, b.center, b.normal, b.turns))
            elif isinstance(b, Line):
                motions.append(Motion(b.kind, b.end))
            elif isinstance(b, Dwell):
                motions.append(Motion("dwell", seconds=b.seconds))
    except GCodeError as exc:
        return Outcome(motions, exc.message, exc.code)
    return Outcome(motions, None)


def compare(program: Path, corpus: Path) -> dict:
    """One program's row: how both ended and where their motion first differs."""
    dirs = [program.parent] + [corpus / d for d in LIBRARIES if (corpus / d).is_dir()]
    theirs, ours = rs274(program, TOOLS, dirs), snapcnc(program, TOOLS, dirs)
    n = min(len(theirs.motions), len(ours.motions))
    first = next((i for i in range(n) if not theirs.motions[i].agrees(ours.motions[i])), None)
    if first is None and theirs.error is None and ours.error is None \
            and len(theirs.motions) != len(ours.motions):
        first = n
    row = {"program": str(program.relative_to(corpus)), "linuxcnc_error": theirs.error,
           "snapcnc_error": ours.error, "snapcnc_code": ours.code,
           "motions": [len(theirs.motions), len(ours.motions)],
           "agree": n if first is None else first, "first_difference": None}
    if first is not None:
        row["first_difference"] = [ms[first].describe() if first < len(ms) else "(none)"
                                   for ms in (theirs.motions, ours.motions)]
    row["outcome"] = outcome(row)
    return row


def outcome(row: dict) -> str:
    """The row's category: whether both ran, and whether their motion agrees."""
    theirs, ours, differs = row["linuxcnc_error"], row["snapcnc_error"], row["first_difference"]
    if theirs is None and ours is None:
        return "both run: motion differs" if differs else "both run: motion agrees"
    before = " (motion before differs)" if differs else ""
    if theirs is not None and ours is not None:
        if differs:
            return "both refuse: motion before differs"
        if _same(theirs, ours):
            return "both refuse: same message"
        return "both refuse: snapcnc names a feature it does not support first" if \
            row.get("snapcnc_code") == "unsupported" else "both refuse: another message"
    if ours is not None:
        return "LinuxCNC runs, snapcnc refuses: " + (
            "a feature it does not support" if row.get("snapcnc_code") == "unsupported"
            else "an error") + before
    if "no percent sign or program end" in theirs:
        return "snapcnc runs (with a warning), LinuxCNC refuses: no M2, M30 or %" + before
    return "snapcnc runs, LinuxCNC refuses" + before


def _same(a: str, b: str) -> bool:
    return a.strip().lower() in b.lower() or b.strip().lower() in a.lower()


def programs(corpus: Path) -> list[Path]:
    return sorted(p for p in corpus.rglob("*") if p.suffix.lower() in (".ngc", ".nc")
                  and p.is_file())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.differential", description=__doc__
                                 .split("\n\n")[0])
    ap.add_argument("--corpus", type=Path, default=CORPUS, help="the folder of programs "
                    f"(default {CORPUS})")
    ap.add_argument("--json", action="store_true", help="every row as JSON")
    ap.add_argument("programs", nargs="*", type=Path, help="only these (within the corpus)")
    args = ap.parse_args(argv)
    if RS274 is None:
        print("rs274 is not installed (apt-get install linuxcnc-uspace)", file=sys.stderr)
        return 2
    files = [p.resolve() for p in args.programs] or programs(args.corpus)
    start, rows = time.monotonic(), []
    for i, p in enumerate(files, 1):
        rows.append(compare(p, args.corpus.resolve()))
        if sys.stderr.isatty():
            print(f"\r{i}/{len(files)} {p.name[:40]:40}", end="", file=sys.stderr)
    if sys.stderr.isatty():
        print("\r" + " " * 60 + "\r", end="", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    counts = Counter(r["outcome"] for r in rows)
    agreed = sum(r["agree"] for r in rows)
    print(f"{len(rows)} programs, {agreed} motions agreeing before any difference or error, "
          f"{time.monotonic() - start:.0f} s\n")
    print("| outcome | programs |\n| --- | --- |")
    for name, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        print(f"| {name} | {n} |")
    refused = Counter(r["snapcnc_error"] for r in rows
                      if r["outcome"].startswith("LinuxCNC runs"))
    first = Counter(r["snapcnc_error"] for r in rows if "names a feature" in r["outcome"])
    print("\nLinuxCNC runs, snapcnc refuses — why:\n")
    for why, n in refused.most_common():
        print(f"- {n} × {why}")
    print("\nBoth refuse, snapcnc naming a feature it does not support first:\n")
    for why, n in first.most_common():
        print(f"- {n} × {why}")
    for title, pick in (("snapcnc runs, LinuxCNC refuses", "snapcnc runs, LinuxCNC"),
                        ("motion differs", "differs"), ("another message", "another")):
        chosen = [r for r in rows if pick in r["outcome"]]
        if chosen:
            print(f"\n{title}:\n")
        for r in chosen:
            print(f"- {r['program']}: LinuxCNC {r['linuxcnc_error'] or 'runs'}; snapcnc "
                  f"{r['snapcnc_error'] or 'runs'}" + (
                      f"; motion {r['agree'] + 1}: {r['first_difference'][0]} against "
                      f"{r['first_difference'][1]}" if r["first_difference"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
