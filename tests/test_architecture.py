"""Imports flow one way: api -> engine; the engine uses numpy, scipy and (in one
adapter) fcl only; nothing imports api; the client needs no service dependency."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENGINE = ROOT / "service" / "occrisk_service" / "engine"
CLIENT = ROOT / "client" / "occrisk"


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            names.add("." * node.level + (node.module or ""))
    return names


def top_level(name: str) -> str:
    return name.split(".")[0] if not name.startswith(".") else "."


@pytest.mark.parametrize("path", sorted(ENGINE.glob("*.py")), ids=lambda p: p.name)
def test_engine_imports_only_numerics(path):
    allowed = {"numpy", "scipy", "__future__", ".", *sys.stdlib_module_names}
    if path.name == "fcl_adapter.py":
        allowed.add("fcl")
    imports = imported_modules(path)
    bad = {m for m in imports if top_level(m) not in allowed}
    assert not bad, f"{path.name} imports {bad}"
    assert not any(m.startswith("..") for m in imports), "the engine must not import api"


def test_only_the_adapter_imports_fcl():
    users = [
        p.name for p in ENGINE.glob("*.py") if "fcl" in {top_level(m) for m in imported_modules(p)}
    ]
    assert users == ["fcl_adapter.py"]


@pytest.mark.parametrize("path", sorted(CLIENT.glob("*.py")), ids=lambda p: p.name)
def test_client_needs_no_service_dependency(path):
    forbidden = {"fastapi", "scipy", "fcl", "occrisk_service", "uvicorn", "starlette"}
    bad = {m for m in imported_modules(path) if top_level(m) in forbidden}
    assert not bad, f"{path.name} imports {bad}"


def test_nothing_imports_api():
    for path in (ROOT / "service").rglob("*.py"):
        if "api" in path.relative_to(ROOT / "service" / "occrisk_service").parts:
            continue
        assert not any("api" in m.split(".") for m in imported_modules(path)), path
