"""Every example runs against a real uvicorn server, as the README shows."""

from __future__ import annotations

import json
import re
import runpy
import shutil
import subprocess
import sys

import numpy as np
import pytest

from occrisk import RiskClient

from .conftest import ROOT

EXAMPLES = sorted((ROOT / "examples").glob("*.json"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_scenario_files_are_answered(live_server, path):
    with RiskClient(base_url=live_server, timeout=120) as client:
        result = client.risk(json.loads(path.read_text()))
    series = [o.p_collision for o in result.obstacles] + [g.p_collision for g in result.grids]
    assert series
    for p in series:
        assert np.all((p.analytic >= 0) & (p.analytic <= 1))
        assert p.monte_carlo is not None and np.all((p.monte_carlo >= 0) & (p.monte_carlo <= 1))
    assert result.trajectory.p_collision.monte_carlo is not None


def test_corridor_is_the_bicycle_with_a_rectangle_and_an_uncertain_wheelbase():
    body = json.loads((ROOT / "examples" / "corridor.json").read_text())
    assert body["robot"]["motion"]["model"] == "bicycle"
    assert body["robot"]["shape"]["type"] == "rectangle"
    assert body["robot"]["parameters"]["names"] == ["wheelbase"]
    assert body["grids"] and not body.get("obstacles")


def test_planner_picks_the_fastest_safe_candidate(live_server):
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "planner.py"), "--url", live_server],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if re.match(r"^\s+\d", line)]
    planner = runpy.run_path(str(ROOT / "examples" / "planner.py"), run_name="planner")
    assert len(rows) == len(planner["SPEEDS"]) * len(planner["TURN_RATES"])
    safe = [(float(r[0]), float(r[1])) for r in rows if r[-1] == "yes"]
    assert all(float(r[3]) < 0.01 for r in rows if r[-1] == "yes")
    chosen = re.search(r"chosen: v = ([\d.]+) m/s, omega = ([-\d.]+)", out.stdout)
    assert chosen is not None
    assert float(chosen.group(1)) == max(v for v, _ in safe)


def test_the_readme_curl_commands_run(live_server):
    assert shutil.which("curl"), "the README's HTTP examples use curl"
    readme = (ROOT / "README.md").read_text()
    http = re.search(r"^## Try it\n(.*?)^## ", readme, re.M | re.S)
    assert http is not None
    blocks = re.findall(r"^```sh\n(.*?)^```", http.group(1), re.M | re.S)
    assert len(blocks) == 2
    for block in blocks:
        command = block.replace("http://127.0.0.1:8000", live_server)
        out = subprocess.run(
            ["bash", "-c", command], cwd=ROOT, capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 0, out.stderr
        body = json.loads(out.stdout)
        assert "detail" not in body and body["obstacles"]
