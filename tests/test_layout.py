"""The architecture's rules, checked on the source: which package may import which."""
from __future__ import annotations

import ast

import pytest

from protocol.config import DEFAULTS, load_machine
from tests.conftest import ROOT

PROJECT = {"protocol", "motion", "services", "hardware_sim", "tui", "snapcnc"}


def _imports(package: str) -> set[tuple[str, str]]:
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            else:
                continue
            found |= {(str(path.relative_to(ROOT)), n) for n in names}
    return found


@pytest.mark.parametrize("package, forbidden", [
    ("protocol", PROJECT - {"protocol"}),           # imports nothing of the project
    ("motion", {"zenoh", "protocol", "services", "hardware_sim", "tui"}),  # a pure core
    ("hardware_sim", {"services", "motion", "tui"}),  # knows the frames from protocol alone
    ("tui", {"services", "hardware_sim"}),          # reaches the machine only over the bus
])
def test_dependencies_point_one_way(package, forbidden):
    bad = [(f, n) for f, n in _imports(package) if n.split(".")[0] in forbidden]
    assert bad == []


@pytest.mark.parametrize("core", ["services/interpreter/interpreter.py",
                                  "services/interpreter/lexer.py",
                                  "services/interpreter/arcs.py",
                                  "services/planner/planning.py",
                                  "services/blender/core.py",
                                  "services/blender/superposition.py",
                                  "services/blender/lookahead.py",
                                  "services/planner/pathcheck.py",
                                  "services/executor/stepper.py",
                                  "hardware_sim/machine.py", "hardware_sim/ring.py",
                                  "hardware_sim/plant.py", "hardware_sim/encoder.py",
                                  "motion/contour.py", "services/executor/measure.py",
                                  "motion/polyblend.py", "services/blender/polynomial.py",
                                  "services/recorder/mcapio.py",
                                  "services/recorder/report.py", "motion/laws.py",
                                  "motion/hermite.py", "motion/baselines.py"])
def test_cores_import_no_bus(core):
    tree = ast.parse((ROOT / core).read_text())
    mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not {m for m in mods if m.startswith(("zenoh", "protocol.bus"))}


def test_keys_are_spelled_only_in_protocol():
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in ("protocol", "tests", ".venv") or "site-packages" in rel.parts:
            continue
        assert "snapcnc/@v1" not in path.read_text(), rel


def test_documented_machine_file_is_the_defaults():
    assert load_machine(ROOT / "machines" / "thesis.toml").data == \
        load_machine(None).data
    assert set(DEFAULTS) == {"machine", "limits", "axes", "plant", "encoders", "bus"}
