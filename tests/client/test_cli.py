"""The ``occrisk`` command line: exit codes, the table, --json, --local, errors."""

from __future__ import annotations

import asyncio
import io
import json
import socket
import subprocess
import sys
import time
import tomllib

import pytest

from occrisk import cli, wire

from .conftest import ROOT, free_port


@pytest.fixture
def write(tmp_path):
    def write(body: object, name: str = "scenario.json") -> str:
        path = tmp_path / name
        path.write_text(body if isinstance(body, str) else json.dumps(body))
        return str(path)

    return write


@pytest.fixture
def safe(scenario) -> dict:
    """Nothing near the path: no sampled collision, so the verdict rests on the interval."""
    scenario["obstacles"][0]["mean"] = [3.0, 3.0]
    scenario["grids"][0]["probabilities"] = [0.0] * 60
    return scenario


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = cli.main(list(argv))
    out, err = capsys.readouterr()
    return status, out, err


def test_the_entry_point_is_declared():
    project = tomllib.loads((ROOT / "client" / "pyproject.toml").read_text())
    assert project["project"]["scripts"] == {"occrisk": "occrisk.cli:main"}
    assert set(project["project"]["dependencies"]) == {
        "pydantic>=2.6",
        "numpy>=1.26",
        "httpx>=0.27",
    }


def test_local_unsafe_table(capsys, write, scenario):
    status, out, err = run(capsys, "assess", write(scenario), "--local")
    assert status == 1, err
    assert "service   in process (--local)" in out
    assert "sampling  500 Monte Carlo trajectories, seed 7" in out
    lines = out.splitlines()
    (o1,) = [line for line in lines if line.split()[:2] == ["o1", "obstacle"]]
    (grid,) = [line for line in lines if line.split()[:2] == ["map", "grid"]]
    assert "exact" in o1 and "[" in o1 and "estimate" in grid
    assert any(line.split()[:2] == ["upper", "bound"] for line in lines)
    assert any(line.split()[:2] == ["Monte", "Carlo"] and "[" in line for line in lines)
    verdict = next(line for line in lines if line.startswith("verdict"))
    assert "UNSAFE" in verdict and "Monte Carlo exact upper 95% bound" in verdict
    assert "threshold 0.01" in verdict


def test_local_safe_exits_0(capsys, write, safe):
    status, out, _ = run(capsys, "assess", write(safe), "--local", "--threshold", "0.05")
    assert status == 0
    assert (
        "verdict   SAFE: the Monte Carlo exact upper 95% bound 0.0060 is below the threshold 0.05"
        in (out)
    )


def test_an_interval_that_straddles_the_threshold_is_unsafe_with_a_hint(capsys, write, safe):
    status, out, _ = run(capsys, "assess", write(safe), "--local", "--threshold", "0.005")
    assert status == 1
    assert "its 95% interval is not; more samples (--samples) would narrow it" in out


def test_samples_0_is_analytic_only_and_the_verdict_says_so(capsys, write, safe):
    status, out, _ = run(capsys, "assess", write(safe), "--local", "--samples", "0")
    assert status == 0
    assert "sampling  analytic only" in out
    assert "SAFE: the analytic upper bound" in out


def test_json_prints_the_response_and_keeps_the_verdict_exit_status(capsys, write, scenario):
    status, out, _ = run(
        capsys, "assess", write(scenario), "--local", "--json", "--samples", "200", "--seed", "3"
    )
    assert status == 1
    response = wire.RiskResponse.model_validate_json(out)
    assert response.monte_carlo is not None
    assert (response.monte_carlo.samples, response.monte_carlo.seed) == (200, 3)


def test_a_scenario_without_controls_has_one_state(capsys, write, safe):
    safe["controls"] = []
    status, out, _ = run(capsys, "assess", write(safe), "--local", "--threshold", "0.05")
    assert status == 0 and "states    t = 0 only (no controls)" in out


def test_seed_without_monte_carlo_is_a_usage_error(capsys, write, scenario):
    del scenario["monte_carlo"]
    status, _, err = run(capsys, "assess", write(scenario), "--local", "--seed", "1")
    assert status == 2 and "--seed needs Monte Carlo" in err


def test_a_scenario_without_monte_carlo_gets_it_from_samples(capsys, write, scenario):
    del scenario["monte_carlo"]
    status, out, _ = run(capsys, "assess", write(scenario), "--local", "--samples", "100")
    assert status == 1 and "sampling  100 Monte Carlo trajectories" in out


def test_server_side_invalid_input_exits_2_with_the_loc(capsys, write, scenario):
    scenario["robot"]["belief"]["cov"] = [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]
    status, out, err = run(capsys, "assess", write(scenario), "--local")
    assert status == 2 and out == ""
    assert "HTTP 422" in err and "body.robot.belief.cov: must be symmetric" in err


def test_client_side_invalid_input_exits_2_with_the_loc(capsys, write, scenario):
    scenario["obstacles"][0]["mean"] = [0.6]
    status, _, err = run(capsys, "assess", write(scenario), "--local")
    assert status == 2 and "body.obstacles[0].mean: List should have at least 2 items" in err


def test_over_a_limit_exits_2_naming_it(capsys, write, scenario):
    status, _, err = run(capsys, "assess", write(scenario), "--local", "--samples", "1000000000")
    assert status == 2 and "HTTP 413" in err and "max_samples" in err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "is not valid JSON: Expecting property name"),
        ("[1, 2]", "must hold a JSON object (a /v1/risk request body), not a list"),
    ],
)
def test_bad_files_exit_2(capsys, write, content, message):
    status, _, err = run(capsys, "assess", write(content), "--local")
    assert status == 2 and message in err


def test_a_missing_file_exits_2(capsys, tmp_path):
    status, _, err = run(capsys, "assess", str(tmp_path / "nope.json"), "--local")
    assert status == 2 and "cannot read the scenario" in err


def test_scenario_from_standard_input(capsys, monkeypatch, safe):
    monkeypatch.setattr(sys, "stdin", io.StringIO(json.dumps(safe)))
    status, out, _ = run(capsys, "assess", "-", "--local", "--threshold", "0.05")
    assert status == 0 and "scenario  -" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["assess", "x.json", "--threshold", "0"],
        ["assess", "x.json", "--threshold", "1.5"],
        ["assess", "x.json", "--samples", "-1"],
        ["assess", "x.json", "--local", "--url", "http://h:1"],
        ["assess"],
        [],
        ["frobnicate"],
    ],
)
def test_usage_errors_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as info:
        cli.main(argv)
    assert info.value.code == 2
    assert "usage: occrisk" in capsys.readouterr().err


def test_a_bad_url_exits_2(capsys, write, scenario):
    status, _, err = run(capsys, "assess", write(scenario), "--url", "localhost:8000")
    assert status == 2 and "base_url must be an http(s) URL" in err


def test_unreachable_server_exits_2_quickly(write, scenario):
    url = f"http://127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "occrisk", "assess", write(scenario), "--url", url]
    start = time.monotonic()
    proc = subprocess.run(
        [*command, "--timeout", "2", "--retries", "1"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2, proc.stderr
    assert time.monotonic() - start < 15
    assert f"cannot connect to the occrisk service at {url} (after 2 attempts)" in proc.stderr
    assert proc.stdout == ""


def test_against_a_running_server(capsys, live_server, write, scenario):
    status, out, _ = run(capsys, "assess", write(scenario), "--url", live_server)
    assert status == 1 and f"service   {live_server}" in out


def test_url_defaults_to_the_environment(capsys, monkeypatch, live_server, write, safe):
    monkeypatch.setenv("OCCRISK_URL", live_server)
    status, out, _ = run(capsys, "assess", write(safe), "--json", "--threshold", "0.05")
    assert status == 0 and json.loads(out)["obstacles"][0]["id"] == "o1"


def test_progress_is_shown_on_a_terminal_only():
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    async def slow() -> str:
        await asyncio.sleep(0.15)
        return "done"

    terminal, pipe = Terminal(), io.StringIO()
    shown = cli.with_progress(slow(), "computing", terminal, delay=0.02, every=0.02)
    assert asyncio.run(shown) == "done"
    assert asyncio.run(cli.with_progress(slow(), "computing", pipe, delay=0.02)) == "done"
    text = terminal.getvalue()
    assert text.startswith("\rcomputing |") and " s" in text
    assert text.endswith("\r\033[K")  # the line is cleared for the table
    assert pipe.getvalue() == ""
    with_share = Terminal()
    known = cli.with_progress(
        slow(), "computing", with_share, delay=0.02, every=0.02, fraction=lambda: 0.5
    )
    assert asyncio.run(known) == "done"
    assert " 50% " in with_share.getvalue()


def test_serve_runs_uvicorn_with_the_app_factory(monkeypatch):
    import uvicorn

    calls = []
    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: calls.append((a, k)))
    assert cli.main(["serve", "--host", "0.0.0.0", "--port", "8123", "--workers", "3"]) == 0
    assert calls == [
        (
            ("occrisk_service.api.app:create_app",),
            {
                "factory": True,
                "host": "0.0.0.0",
                "port": 8123,
                "workers": 3,
                "log_level": "info",
                "access_log": False,
                "timeout_graceful_shutdown": cli.GRACEFUL_SHUTDOWN_S,
            },
        )
    ]


@pytest.mark.parametrize("argv", [["serve"], ["assess", "-", "--local"]])
def test_without_the_service_serve_and_local_exit_2_saying_so(capsys, monkeypatch, argv):
    def missing(name: str):
        raise ModuleNotFoundError(f"No module named {name!r}", name="occrisk_service")

    monkeypatch.setattr(cli.importlib, "import_module", missing)
    monkeypatch.setattr(sys, "stdin", io.StringIO("{}"))
    status, _, err = run(capsys, *argv)
    assert status == 2
    assert "needs the occrisk service, which is not installed here" in err
    assert "'occrisk_service'" in err


def test_serve_on_a_busy_port_exits_2(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = str(busy.getsockname()[1])
        status, _, err = run(capsys, "serve", "--port", port, "--log-level", "critical")
    assert status == 2 and f"the service did not start on 127.0.0.1:{port}" in err


def test_serve_refuses_a_bad_port(capsys):
    status, _, err = run(capsys, "serve", "--port", "70000")
    assert status == 2 and "--port must be in 0..65535" in err
