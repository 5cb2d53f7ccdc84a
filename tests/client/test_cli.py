"""The ``occrisk`` command line: exit codes, the table, --json, --local, errors."""

from __future__ import annotations

import asyncio
import copy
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


def test_unreachable_server_exits_3_quickly(write, scenario):
    url = f"http://127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "occrisk", "assess", write(scenario), "--url", url]
    start = time.monotonic()
    proc = subprocess.run(
        [*command, "--timeout", "2", "--retries", "1"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == cli.UNREACHABLE == 3, proc.stderr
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
                "timeout_keep_alive": cli.KEEP_ALIVE_S,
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


# ------------------------------------------------------- exit statuses and --json errors


def test_the_exit_statuses_are_distinct_and_documented(capsys):
    assert (cli.SAFE, cli.UNSAFE, cli.ERROR, cli.UNREACHABLE) == (0, 1, 2, 3)
    for argv in (["--help"], ["assess", "--help"], ["plot", "--help"]):
        with pytest.raises(SystemExit):
            cli.main(argv)
        text = " ".join(capsys.readouterr().out.split())
        assert "3 service unreachable (connection failed or timed out)" in text
    assert "3 the service could not be reached" in " ".join((cli.__doc__ or "").split())


def test_a_read_timeout_exits_3(capsys, write, scenario):
    # A socket that listens but never answers: the request is sent, no reply comes.
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        url = f"http://127.0.0.1:{silent.getsockname()[1]}"
        status, out, err = run(
            capsys, "assess", write(scenario), "--url", url, "--timeout", "0.5", "--retries", "0"
        )
    assert status == cli.UNREACHABLE and out == ""
    assert "occrisk: error:" in err and "read timeout of 0.5 s expired" in err
    assert "--local computes without one" in err


def test_json_unreachable_is_one_json_object_on_stdout(capsys, write, scenario):
    url = f"http://127.0.0.1:{free_port()}"
    status, out, err = run(
        capsys, "assess", write(scenario), "--url", url, "--retries", "0", "--json"
    )
    assert status == 3 and err == ""
    error = json.loads(out)
    assert error["error"] == "OccriskConnectionError"
    assert error["exit_status"] == 3 and error["status_code"] is None
    assert f"cannot connect to the occrisk service at {url}" in error["message"]
    assert error["detail"] == [
        {"loc": [], "msg": error["message"], "type": "OccriskConnectionError"}
    ]
    assert "--local" in error["hint"]


def test_json_invalid_scenario_carries_the_services_detail(capsys, write, scenario):
    scenario["robot"]["belief"]["cov"] = [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]
    status, out, err = run(capsys, "assess", write(scenario), "--local", "--json")
    assert status == 2 and err == ""
    error = json.loads(out)
    assert (error["error"], error["status_code"], error["exit_status"]) == (
        "InvalidRequestError",
        422,
        2,
    )
    (item,) = error["detail"]
    assert item["loc"] == ["body", "robot", "belief", "cov"]
    assert item["msg"].startswith("must be symmetric")
    assert error["hint"] is None


@pytest.mark.parametrize(
    ("argv", "loc", "message"),
    [
        (["assess", "{missing}", "--local", "--json"], ["scenario"], "cannot read the scenario"),
        (["assess", "{bad}", "--local", "--json"], ["scenario"], "is not valid JSON"),
        (["assess", "x.json", "--json", "--threshold", "0"], ["argv"], "must be in (0, 1]"),
        (["assess", "--json"], ["argv"], "the following arguments are required: scenario"),
        (["assess", "x.json", "--js", "--url", "ftp://h"], ["--url"], "http(s) URL"),
        (["assess", "{ok}", "--local", "--json", "--samples", "0", "--seed", "1"], ["--seed"], ""),
    ],
)
def test_json_usage_errors_are_json_too(capsys, tmp_path, write, scenario, argv, loc, message):
    names = {
        "{missing}": str(tmp_path / "missing.json"),
        "{bad}": write("{nope", "bad.json"),
        "{ok}": write(scenario),
    }
    status, out, err = run(capsys, *[names.get(a, a) for a in argv])
    assert status == 2 and err == ""
    error = json.loads(out)
    assert error["error"] == "UsageError" and error["exit_status"] == 2
    assert error["detail"][0]["loc"] == loc and message in error["message"]


def fake_local(monkeypatch, answer: wire.RiskResponse) -> list[dict]:
    """Make ``--local`` answer ``answer``; the requests it was given."""
    from occrisk.results import RiskResult

    seen: list[dict] = []

    class Local:
        def __init__(self, **_: object) -> None:
            pass

        def risk(self, request: dict) -> RiskResult:
            seen.append(copy.deepcopy(request))
            return RiskResult.from_wire(answer)

    monkeypatch.setattr(cli, "LocalRiskClient", Local)
    return seen


@pytest.fixture
def warned(risk_body) -> wire.RiskResponse:
    response = wire.RiskResponse.model_validate_json(risk_body)
    response.warnings = [
        wire.ScenarioWarning(
            code="start_in_collision", msg="P = 1 at t = 0", loc=["robot", "belief"]
        ),
        wire.ScenarioWarning(code="no_loc", msg="about the whole request", loc=[]),
    ]
    return response


@pytest.mark.parametrize("extra", [[], ["--json"]])
def test_warnings_are_printed_to_stderr(capsys, monkeypatch, write, scenario, warned, extra):
    fake_local(monkeypatch, warned)
    status, out, err = run(capsys, "assess", write(scenario), "--local", *extra)
    assert status == 1
    assert err.splitlines() == [
        "warning: start_in_collision: P = 1 at t = 0 (at robot.belief)",
        "warning: no_loc: about the whole request",
    ]
    if extra:
        assert json.loads(out)["warnings"][0]["code"] == "start_in_collision"


# -------------------------------------------------------------------------------- plot


@pytest.mark.parametrize(("suffix", "magic"), [(".png", b"\x89PNG"), (".svg", b"<?xml")])
def test_plot_writes_the_image_of_its_suffix(capsys, tmp_path, write, scenario, suffix, magic):
    target = tmp_path / f"risk{suffix}"
    status, out, err = run(capsys, "plot", write(scenario), "-o", str(target), "--local")
    assert status == 0, err
    assert target.read_bytes().startswith(magic)
    assert out.strip() == (
        f"wrote {target} (unsafe at threshold 0.01; computed in process (--local))"
    )


def test_plot_writes_a_pdf_and_asks_for_the_samples(
    capsys, monkeypatch, tmp_path, write, scenario, warned
):
    seen = fake_local(monkeypatch, warned)
    target = tmp_path / "risk.pdf"
    argv = ["plot", write(scenario), "-o", str(target), "--local", "--samples", "7", "--seed", "5"]
    status, _, err = run(capsys, *argv)
    assert status == 0 and target.read_bytes().startswith(b"%PDF")
    assert seen[0]["monte_carlo"] == {"samples": 500, "seed": 5, "return_samples": 7}
    assert "warning: start_in_collision" in err


@pytest.mark.parametrize(
    ("monte_carlo", "count", "expected"),
    [
        ({"samples": 500}, None, {"samples": 500, "return_samples": cli.PLOT_SAMPLES}),
        ({"samples": 10}, None, {"samples": 10, "return_samples": 10}),
        ({"samples": 10, "return_samples": 4}, None, {"samples": 10, "return_samples": 4}),
        ({"samples": 10, "return_samples": 4}, 0, {"samples": 10, "return_samples": 0}),
        (None, None, None),
        (None, 0, None),
    ],
)
def test_plot_sample_count(monte_carlo, count, expected):
    scenario = {} if monte_carlo is None else {"monte_carlo": dict(monte_carlo)}
    cli.ask_for_samples(scenario, count)
    assert scenario.get("monte_carlo") == expected


def test_plot_samples_without_monte_carlo_is_a_usage_error(capsys, tmp_path, write, scenario):
    del scenario["monte_carlo"]
    argv = ["plot", write(scenario), "-o", str(tmp_path / "r.png"), "--local", "--samples", "5"]
    status, _, err = run(capsys, *argv)
    assert status == 2 and "--samples draws sampled trajectories, which need Monte Carlo" in err


def test_plot_refuses_an_unknown_format_before_computing(
    capsys, monkeypatch, tmp_path, write, scenario
):
    seen = fake_local(monkeypatch, wire.RiskResponse.model_construct())
    status, _, err = run(capsys, "plot", write(scenario), "-o", str(tmp_path / "r.jpg"), "--local")
    assert status == 2 and seen == []
    assert "--output must end in .png, .svg, .pdf (the image format), got 'r.jpg'" in err


def test_plot_without_matplotlib_names_the_extra(capsys, monkeypatch, tmp_path, write, scenario):
    def missing(name: str):
        raise ImportError(f"occrisk.plot needs matplotlib [{name}]")

    monkeypatch.setattr(cli.importlib, "import_module", missing)
    status, _, err = run(capsys, "plot", write(scenario), "-o", str(tmp_path / "r.png"), "--local")
    assert status == 2
    assert (
        '`occrisk plot` needs matplotlib, which is not installed here: pip install "occrisk[plot]"'
        in err
    )


def test_plot_to_an_unwritable_place_exits_2(capsys, tmp_path, write, scenario):
    target = tmp_path / "no" / "such" / "dir" / "r.png"
    status, _, err = run(capsys, "plot", write(scenario), "-o", str(target), "--local")
    assert status == 2 and f"cannot write {target}" in err


def test_plot_with_the_service_unreachable_exits_3(capsys, tmp_path, write, scenario):
    url = f"http://127.0.0.1:{free_port()}"
    argv = ["plot", write(scenario), "-o", str(tmp_path / "r.png"), "--url", url, "--retries", "0"]
    status, out, err = run(capsys, *argv)
    assert status == 3 and out == "" and "cannot connect" in err
    assert not (tmp_path / "r.png").exists()


def test_plot_against_a_running_server(capsys, live_server, tmp_path, write, scenario):
    target = tmp_path / "risk.png"
    status, out, err = run(capsys, "plot", write(scenario), "-o", str(target), "--url", live_server)
    assert status == 0, err
    assert target.read_bytes().startswith(b"\x89PNG") and live_server in out


def test_plot_needs_an_output(capsys, write, scenario):
    with pytest.raises(SystemExit) as info:
        cli.main(["plot", write(scenario), "--local"])
    assert info.value.code == 2
    assert "the following arguments are required: -o/--output" in capsys.readouterr().err


def test_bound_and_estimators_from_the_command_line(capsys, write, scenario):
    status, out, err = run(
        capsys,
        "assess",
        write(scenario),
        "--local",
        "--bound",
        "hunter",
        "--samples",
        "256",
        "--estimator",
        "plain",
        "--estimator",
        "importance",
    )
    assert status in (0, 1), err
    lines = out.splitlines()
    (upper,) = [line for line in lines if line.split()[:2] == ["upper", "bound"]]
    assert "Hunter bound" in upper  # the obstacle is near for several states
    (row,) = [line for line in lines if line.split()[:1] == ["importance"]]
    assert "256 samples" in row and "effective" in row
    cells = row.replace("[", " ").replace("]", " ").replace(",", " ").split()
    value, lo, hi = (float(x) for x in cells[1:4])
    assert 0 <= lo <= value <= hi <= 1
    assert "sampling  256 Monte Carlo trajectories" in out


def test_an_estimator_needs_monte_carlo(capsys, write, scenario):
    scenario.pop("monte_carlo")
    status, _, err = run(capsys, "assess", write(scenario), "--local", "--estimator", "importance")
    assert status == 2 and "--estimator needs Monte Carlo" in err
