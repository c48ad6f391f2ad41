"""LinuxCNC's own programs (../shared/corpus, skipped when absent): interpreted exactly, or
rejected naming the unsupported feature; every interp-bad program rejected."""
from __future__ import annotations

import collections
from pathlib import Path

import pytest

from gcode.errors import GCodeError
from gcode.interpreter import Interpreter, Options
from tests.conftest import CORPUS

LINUXCNC = CORPUS / "linuxcnc"
pytestmark = pytest.mark.skipif(not LINUXCNC.is_dir(), reason="corpus not present")

REQUIRED = ["nc_files/arcspiral.ngc", "nc_files/tort.ngc", "nc_files/3dtest.ngc",
            "nc_files/plasmatest.ngc", "trajectory-planner/performance/contour.ngc",
            "trajectory-planner/performance/Cereal.ngc",
            "trajectory-planner/performance/LHchips4.ngc",
            "trajectory-planner/performance/stellabee1.ngc"]
# spiral test programs whose radii differ by 55-90 %: LinuxCNC's own radius check rejects them
RADIUS_CHECKED = {"trajectory-planner/diagnostic/bad_spirals_1.ngc",
                  "trajectory-planner/diagnostic/bad_spirals_comp.ngc",
                  "trajectory-planner/diagnostic/bad_spirals_lathe.ngc",
                  "trajectory-planner/diagnostic/spiral_aggressive.ngc"}
# interp-bad programs that use a feature snapcnc rejects before LinuxCNC's own check
EXPECTED_FEATURE = {
    "Cannot put an a in canned cycle": "rotary and extra axes",
    "All axes missing with motion code": "probing",
}


def _programs() -> list[Path]:
    if not LINUXCNC.is_dir():
        return []
    return sorted(p for p in LINUXCNC.rglob("*.ngc") if "interp-bad" not in p.parts)


def _outcome(path: Path) -> tuple[str, str]:
    text = path.read_text(errors="replace")
    try:
        for _ in Interpreter(text, Options(file=str(path))).blocks():
            pass
    except GCodeError as exc:
        return ("unsupported" if exc.code == "unsupported" else "error"), exc.message
    return "ok", ""


@pytest.mark.parametrize("rel", REQUIRED)
def test_required_plain_programs_interpret(rel):
    assert _outcome(LINUXCNC / rel) == ("ok", "")


def test_every_program_interprets_or_names_an_unsupported_feature():
    counts, features, errors = collections.Counter(), collections.Counter(), []
    for path in _programs():
        kind, message = _outcome(path)
        counts[kind] += 1
        rel = str(path.relative_to(LINUXCNC))
        if kind == "unsupported":
            assert "is not supported by snapcnc" in message
            features[message.split(" is not supported")[0]] += 1
        elif kind == "error":
            errors.append((rel, message))
    assert {rel for rel, _ in errors} == RADIUS_CHECKED, errors
    assert all(m.startswith("Radius to end of arc differs") for _, m in errors)
    assert counts["ok"] >= 280  # 284 on the 2.10.0~pre1 corpus (see docs/results.md)


def _bad() -> list[Path]:
    return sorted((LINUXCNC / "interp-bad").glob("*.ngc")) if LINUXCNC.is_dir() else []


@pytest.mark.parametrize("path", _bad(), ids=lambda p: p.name)
def test_interp_bad_programs_are_rejected_with_the_expected_kind(path):
    text = path.read_text()
    first = text.splitlines()[0]
    expected = first[1:] if first.startswith(";") else first.strip().strip("()")
    with pytest.raises(GCodeError) as err:
        for _ in Interpreter(text, Options(file=path.name)).blocks():
            pass
    if expected in EXPECTED_FEATURE:
        assert err.value.code == "unsupported"
        assert EXPECTED_FEATURE[expected] in err.value.message
    else:
        assert err.value.message == expected
