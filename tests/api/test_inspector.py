"""GET /inspector: the page and its assets, served by the service itself.

The page is drawn and its numbers checked in a real browser by
``tests/browser/check_inspector.py`` (``.ci/browser-test``); these tests check what a
browser is sent: content types, security headers, no external URL (the page works
offline), that it is open when API keys are on, the examples it offers, and that the
assets are package data (the image installs the package, not the work tree).
"""

from __future__ import annotations

import glob
import re
import tomllib
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import urljoin

import pytest
from fastapi.testclient import TestClient

from occrisk_service.api import examples
from occrisk_service.api.app import create_app
from occrisk_service.api.routers.inspector import ASSETS
from occrisk_service.service.settings import Settings

from .conftest import lab_request

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "service" / "occrisk_service"
FOLDER = PACKAGE / "api" / "inspector"
URLS = {name: "/inspector" if name == "index.html" else f"/inspector/{name}" for name in ASSETS}
#: The SVG namespace is a name, not a place the page loads anything from.
NAMESPACES = {"http://www.w3.org/2000/svg"}


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.script_text: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))
        self._in_script = tag == "script"

    def handle_endtag(self, tag: str) -> None:
        self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script and data.strip():
            self.script_text.append(data)


def parse_page(html: str) -> _Tags:
    tags = _Tags()
    tags.feed(html)
    return tags


@pytest.mark.parametrize("name", sorted(URLS))
def test_served_with_its_content_type_and_security_headers(client, name):
    r = client.get(URLS[name])
    assert r.status_code == 200
    media = r.headers["content-type"].split(";")[0]
    assert (
        media
        == {"html": "text/html", "js": "text/javascript", "css": "text/css"}[name.rsplit(".", 1)[1]]
    )
    assert "charset=utf-8" in r.headers["content-type"]
    assert r.content == (FOLDER / name).read_bytes()
    csp = dict(p.strip().split(" ", 1) for p in r.headers["content-security-policy"].split(";"))
    assert csp["default-src"] == "'none'"
    assert csp["script-src"] == "'self'"  # no inline script, no eval, no other origin
    assert csp["connect-src"] == "'self'"
    assert r.headers["x-content-type-options"] == "nosniff"


def test_every_file_of_the_folder_is_served_and_nothing_else(client):
    files = {p.name for p in FOLDER.iterdir() if p.is_file()}
    assert files == set(URLS)
    for name in ("app.py", "inspector.py", "index.htm", "__init__.py"):
        r = client.get(f"/inspector/{name}")
        assert r.status_code == 404, name
        assert r.json()["detail"][0]["loc"] == ["path", "asset"], name
    for path in ("/inspector/..%2Frouters%2Finspector.py", "/inspector/%2E%2E/app.py"):
        assert client.get(path).status_code == 404, path


@pytest.mark.parametrize("name", sorted(URLS))
def test_no_external_url(name):
    # The page must work on an offline robot network: nothing from a CDN or any
    # other host, and no protocol-relative URL either.
    text = (FOLDER / name).read_text()
    found = set(re.findall(r"""(?:https?:)?//[A-Za-z0-9][\w.-]*\.[A-Za-z]{2,}[^\s"'`)]*""", text))
    assert found <= NAMESPACES, found
    assert "@import" not in text


def test_the_page_needs_no_inline_script_or_style():
    # The CSP forbids them; the browser would refuse the page's own code.
    tags = parse_page((FOLDER / "index.html").read_text())
    assert not tags.script_text
    scripts = [a for t, a in tags.tags if t == "script"]
    assert scripts and all(a.get("src") for a in scripts)
    for tag, attrs in tags.tags:
        assert "style" not in attrs, tag
        assert not [a for a in attrs if a.startswith("on")], (tag, attrs)
    assert not [t for t, _ in tags.tags if t == "style"]


def test_what_the_page_references_is_served(client):
    tags = parse_page(client.get("/inspector").text)
    refs = [a[k] for _, a in tags.tags for k in ("src", "href") if a.get(k)]
    local = [r for r in refs if r and not r.startswith(("data:", "#"))]
    assert len(local) >= 3  # the script, the stylesheet, the API docs
    for ref in local:
        url = urljoin("http://testserver/inspector", ref)
        assert client.get(url).status_code == 200, url


def test_open_when_api_keys_are_on():
    keyed = TestClient(create_app(Settings(api_keys="k1")), raise_server_exceptions=False)
    assert keyed.post("/v1/risk", json=lab_request()).status_code == 401
    for url in [*URLS.values(), "/inspector/examples", "/inspector/examples/lesson_lab"]:
        assert keyed.get(url).status_code == 200, url


def test_examples_are_the_openapi_examples(client):
    listed = client.get("/inspector/examples").json()["examples"]
    offered = examples.risk()
    assert [e["name"] for e in listed] == list(offered)
    for e in listed:
        assert e["summary"] == offered[e["name"]]["summary"]
        r = client.get(f"/inspector/examples/{e['name']}")
        assert r.status_code == 200
        assert r.json() == examples.scenario(e["name"])


def test_an_unknown_example_is_a_404_naming_it(client):
    r = client.get("/inspector/examples/nope")
    assert r.status_code == 404
    item = r.json()["detail"][0]
    assert item["loc"] == ["path", "example"]
    assert "'nope'" in item["msg"] and "lesson_lab" in item["msg"]


def test_the_inspector_is_not_in_the_api_schema(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert not [p for p in paths if p.startswith("/inspector")]


def test_the_assets_are_package_data():
    # An installed (not editable) package has only what package-data names: the
    # image would serve a 500 for a file left out.
    with (ROOT / "pyproject.toml").open("rb") as f:
        patterns = tomllib.load(f)["tool"]["setuptools"]["package-data"]["occrisk_service"]
    packaged = {Path(p) for pattern in patterns for p in glob.glob(str(PACKAGE / pattern))}
    assert {FOLDER / name for name in URLS} <= packaged
