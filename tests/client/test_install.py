"""``pip install ./client`` in a fresh virtual environment installs a working client
without the service's dependencies (FastAPI, SciPy, python-fcl, uvicorn).

This test reaches PyPI for pydantic, numpy and httpx (about 10-40 s). It runs in
``make test``; deselect it offline with ``-m "not network"``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from .conftest import ROOT, free_port

PROBE = """
import importlib.metadata as md, importlib.util, json
import occrisk
print(json.dumps({
    "all": sorted(occrisk.__all__),
    "importable": {m: importlib.util.find_spec(m) is not None
                   for m in ("fastapi", "scipy", "fcl", "uvicorn", "starlette", "occrisk_service")},
    "installed": sorted(d.metadata["Name"].lower() for d in md.distributions()),
}))
"""


@pytest.mark.network
def test_the_client_installs_alone_in_a_fresh_venv(tmp_path, live_server, scenario):
    # Build from a copy: an in-tree build would leave build/ and *.egg-info in the repo.
    source = tmp_path / "client"
    shutil.copytree(
        ROOT / "client",
        source,
        ignore=shutil.ignore_patterns("*.egg-info", "build", "__pycache__"),
    )
    venv = tmp_path / "venv"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120, env=env)
    python, occrisk = venv / "bin" / "python", venv / "bin" / "occrisk"
    pip = [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    install = subprocess.run(
        [*pip, str(source)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert install.returncode == 0, install.stdout + install.stderr

    probe = subprocess.run(
        [str(python), "-c", PROBE],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=tmp_path,
    )
    assert probe.returncode == 0, probe.stderr
    found = json.loads(probe.stdout)
    assert not any(found["importable"].values()), found["importable"]
    installed = set(found["installed"])
    assert {"occrisk", "pydantic", "numpy", "httpx"} <= installed
    assert not installed & {"fastapi", "scipy", "python-fcl", "uvicorn", "starlette"}
    import occrisk as here

    assert found["all"] == sorted(here.__all__)

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(occrisk), *args], capture_output=True, text=True, timeout=60, env=env, cwd=tmp_path
        )

    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(scenario))
    for args in (["serve"], ["assess", str(path), "--local"]):
        result = cli(*args)
        assert result.returncode == 2, result.stderr
        assert "needs the occrisk service, which is not installed here" in result.stderr
    down = cli("assess", str(path), "--url", f"http://127.0.0.1:{free_port()}", "--retries", "0")
    assert down.returncode == 3 and "cannot connect" in down.stderr
    # ... and the client-only install talks to a real service.
    remote = cli("assess", str(path), "--url", live_server)
    assert remote.returncode == 1, remote.stderr
    assert "Peak per-step collision probability" in remote.stdout
