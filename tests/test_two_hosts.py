"""The machine split across two hosts (two network namespaces joined by veth, through
``snapcnc router``) runs a program exactly as on one host: ``examples/two_hosts.py``.
Skipped where network namespaces cannot be made (not root, no ``ip``)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from tests.conftest import EXAMPLES, ROOT

pytestmark = pytest.mark.integration


def _can_make_namespaces() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    name = f"snccheck{os.getpid()}"
    ok = subprocess.run(["ip", "netns", "add", name], capture_output=True).returncode == 0
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return ok


@pytest.mark.skipif(not _can_make_namespaces(), reason="cannot make network namespaces")
def test_two_hosts_through_a_router_run_exactly_as_one(tmp_path):
    program = tmp_path / "away.ngc"  # lines, an arc, a rapid; ends away from zero
    program.write_text((EXAMPLES / "zigzag.ngc").read_text().replace("M2", "")
                       + "G1 X20 Y10 F3000\nG2 X30 Y0 I5 J-5\nG0 X12.5 Y-7.25 Z3\nM30\n")
    res = subprocess.run([sys.executable, str(ROOT / "examples" / "two_hosts.py"),
                          str(program), "--speed", "0", "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert out["same"] and out["differences"] == {} and out["completed"]
    assert out["frames_sent"] > 0 and out["final_steps"] == [2000, -1160, 480]
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not [n for n in names.split() if n.startswith("snc")]  # both deleted
