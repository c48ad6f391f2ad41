"""The architecture's rules, checked on the source: one table of which layer may import
which, pure layers that do no I/O, and no import cycles.

A *layer* is a folder, or a module named apart from its folder (the protocol's I/O: the
bus, the process runtime, the router, the recording files; the codec the process
adapters share; each process's adapter). A module belongs to the longest layer name that
prefixes it. A dependency is an ``import``, a ``from … import`` (relative ones
resolved), an ``importlib.import_module``/``__import__`` of a constant name, or a
``"-m", "<module>"`` pair in a command line (a subprocess into that module); running the
``snapcnc`` command itself is what any user or script may do, so it is not a dependency.
"""
from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

from protocol.config import DEFAULTS, load_machine
from tests.conftest import ROOT

PROTOCOL_IO = {"protocol.bus", "protocol.runtime"}
# layer -> the layers it may import besides itself (the standard library and third-party
# packages are checked only in pure layers, below)
MAY_IMPORT: dict[str, set[str]] = {
    "protocol": set(),  # the wire: message types, keys, frames, configuration
    "protocol.bus": {"protocol", "protocol.runtime"},  # the one zenoh adapter
    "protocol.runtime": {"protocol"},
    "protocol.router": {"protocol"} | PROTOCOL_IO,
    "protocol.recording": {"protocol"},  # the MCAP files
    "motion": set(),  # motion math
    "gcode": {"protocol"},  # the G-code language
    "planning": {"protocol", "motion", "gcode"},
    "execution": {"protocol", "motion"},
    "hardware_sim": {"protocol"},  # knows the frames from protocol alone
    "services.codec": {"protocol", "motion", "gcode"},
    "services.interpreter": {"protocol", "motion", "gcode", "services.codec"} | PROTOCOL_IO,
    "services.planner": {"protocol", "motion", "planning", "services.codec"} | PROTOCOL_IO,
    "services.blender": {"protocol", "motion", "planning", "services.codec"} | PROTOCOL_IO,
    "services.executor": {"protocol", "motion", "execution", "services.codec"} | PROTOCOL_IO,
    "services.recorder": {"protocol", "protocol.recording"} | PROTOCOL_IO,
    "services.hardware_sim": {"protocol", "hardware_sim"} | PROTOCOL_IO,
    "services": set(),  # the package itself: one adapter per process
    "tui": {"protocol"} | PROTOCOL_IO,  # reaches the machine only over the bus
    "snapcnc": {"protocol", "protocol.recording", "protocol.router", "motion", "gcode",
                "planning", "execution", "services.codec", "tui"} | PROTOCOL_IO,  # the CLI
}
PURE = {"motion", "gcode", "planning", "execution", "hardware_sim", "services.codec"}
IMPURE_MODULES = {"os", "sys", "io", "pathlib", "shutil", "tempfile", "socket", "select",
                  "signal", "subprocess", "threading", "multiprocessing", "asyncio",
                  "concurrent", "logging", "zenoh"}
IMPURE_CALLS = {"open", "print", "input", "breakpoint", "exec", "eval", "__import__"}
PACKAGES = ("protocol", "motion", "gcode", "planning", "execution", "hardware_sim",
            "services", "tui", "snapcnc")


def module_name(rel: str) -> str:
    parts = list(Path(rel).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> str | None:
    names = [n for n in MAY_IMPORT if module == n or module.startswith(n + ".")]
    return max(names, key=len) if names else None


def dependencies(rel: str, source: str) -> list[tuple[int, str]]:
    """(line, module) for every dependency of one file (see the module text)."""
    here = module_name(rel).split(".")
    package = here if rel.endswith("__init__.py") else here[:-1]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([base] if base else []))
            found.append((node.lineno, base))
            found += [(node.lineno, f"{base}.{a.name}") for a in node.names]
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "__import__") and node.args and \
                    isinstance(node.args[0], ast.Constant):
                found.append((node.lineno, str(node.args[0].value)))
        elif isinstance(node, (ast.List, ast.Tuple)):
            words = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
            found += [(node.lineno, str(b)) for a, b in zip(words, words[1:])
                      if a == "-m" and isinstance(b, str) and b != "snapcnc"]
    return found


def project_sources(root: Path = ROOT) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text()
            for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))}


def layer_violations(sources: dict[str, str]) -> list[str]:
    """Every dependency against the table, and every I/O in a pure layer: ``file:line: why``."""
    bad = []
    for rel, source in sources.items():
        layer = layer_of(module_name(rel))
        if layer is None:
            bad.append(f"{rel}: in no layer of the table")
            continue
        for line, dep in dependencies(rel, source):
            top = dep.split(".")[0]
            if top in PACKAGES:
                target = layer_of(dep)
                if target != layer and target not in MAY_IMPORT[layer]:
                    bad.append(f"{rel}:{line}: {layer} may not import {dep} ({target})")
            elif layer in PURE and top in IMPURE_MODULES:
                bad.append(f"{rel}:{line}: the pure layer {layer} imports {dep}")
        if layer in PURE:
            for node in ast.walk(ast.parse(source)):
                if isinstance(node, ast.Call):
                    f = node.func
                    name = getattr(f, "id", None) or \
                        (f"{f.value.id}.{f.attr}" if isinstance(f, ast.Attribute) and
                         isinstance(f.value, ast.Name) else None)
                    if name in IMPURE_CALLS or name == "time.sleep":
                        bad.append(f"{rel}:{node.lineno}: the pure layer {layer} calls {name}")
    return bad


def import_cycles(sources: dict[str, str]) -> list[list[str]]:
    """The project's module import graph's cycles (one per strongly connected group)."""
    modules = {module_name(rel): rel for rel in sources}
    graph = defaultdict(set)
    for mod, rel in modules.items():
        for _, dep in dependencies(rel, sources[rel]):
            while dep and dep not in modules:
                dep = dep.rpartition(".")[0]
            if dep and dep != mod and not mod.startswith(dep + "."):  # a package's own
                graph[mod].add(dep)                                    # __init__ is no cycle
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))
    for v in sorted(modules):
        if v not in index:
            visit(v)
    return out


def test_every_layer_imports_only_what_the_table_allows_and_pure_layers_do_no_io():
    assert layer_violations(project_sources()) == []


def test_no_import_cycles():
    assert import_cycles(project_sources()) == []


def _with(sources, rel, text):
    out = dict(sources)
    out[rel] = sources[rel] + "\n" + text + "\n"
    return out


@pytest.mark.parametrize("rel, text, says", [
    ("planning/blend.py", "from protocol import bus", "planning may not import protocol.bus"),
    ("motion/fir.py", "import importlib\nimportlib.import_module('zenoh')",
     "motion imports zenoh"),
    ("tui/panels.py", "from motion import profiles", "tui may not import motion"),
    ("gcode/lexer.py", "def f():\n    with open('x') as fh:\n        return fh.read()",
     "calls open"),
    ("gcode/lexer.py", "def g():\n    print('x')", "calls print"),
    ("planning/stream.py", "from protocol.bus import Node", "may not import protocol.bus"),
    ("tui/app.py", "import subprocess, sys\n"
     "def h():\n    subprocess.run([sys.executable, '-m', 'services.executor'])",
     "tui may not import services.executor"),
    ("services/planner/service.py", "from services.executor import service",
     "services.planner may not import services.executor"),
    ("planning/planner.py", "from execution import stepper", "may not import execution"),
    ("execution/stepper.py", "import threading", "imports threading"),
    ("hardware_sim/plant.py", "from motion import steps", "may not import motion"),
])
def test_the_rules_catch_each_violation(rel, text, says):
    """Each violation the structure review applied turns the check red, by itself."""
    found = layer_violations(_with(project_sources(), rel, text))
    assert len(found) >= 1 and all(rel in f for f in found) and any(says in f for f in found)


def test_the_cycle_check_finds_a_cycle():
    sources = _with(project_sources(), "motion/fir.py", "from motion import lookahead")
    assert ["motion.fir", "motion.lookahead"] in import_cycles(sources)


def test_every_project_folder_is_in_the_table():
    folders = {p.parent.name for p in ROOT.glob("*/__init__.py")} - {"tests", "benchmarks"}
    assert folders == set(PACKAGES)


def test_keys_are_spelled_only_in_protocol():
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in ("protocol", "tests", ".venv") or "site-packages" in rel.parts:
            continue
        assert "snapcnc/@v1" not in path.read_text(), rel


def test_documented_machine_file_is_the_defaults():
    assert load_machine(ROOT / "machines" / "thesis.toml").data == \
        load_machine(None).data
    assert set(DEFAULTS) == {"machine", "limits", "axes", "homing", "plant", "encoders", "bus"}
