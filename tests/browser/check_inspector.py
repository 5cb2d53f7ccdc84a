"""The inspector (GET /inspector) in a real headless Chromium (run by .ci/browser-test,
not by pytest).

    .venv/bin/python tests/browser/check_inspector.py [--artifacts DIR]
        [--chromium /usr/bin/chromium] [--chromedriver /usr/bin/chromedriver]

Starts ``python -m occrisk serve`` on a free 127.0.0.1 port with API keys on, drives
Debian's chromium through Debian's chromedriver with Selenium (no browser download),
and checks that

- the page and its assets are served with their content types and a CSP, and load
  nothing from another origin;
- the page opens without a key, lists the examples, and shows a run without the key
  as the service's 401;
- for the lesson's lab, every number shown (the trajectory summary and every
  per-step value) equals the service's response to the same body fetched with httpx,
  and the hover tooltips show time, value and kind; the axes of the top view are
  equal;
- sampled trajectories (``monte_carlo.return_samples``) are drawn as the response
  returns them, colliding ones with their first collision marked, and a response's
  warnings are listed;
- a 422 is shown with the field's path, and a scenario that is not JSON with its line;
- the ROS corridor's unknown cells are counted and drawn;
- the page logged no console error (the provoked 401 and 422 aside: Chromium logs
  every failed request).

Screenshots and the server's log go to ``--artifacts`` (default ``artifacts/``).
Prints each check with its time and a closing line ``browser: N passed, M failed``;
exits 1 if any check failed. Only loopback is used; every wait is bounded.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
from selenium import webdriver
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.chrome.service import Service as DriverService
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.remote.webelement import WebElement
from selenium.webdriver.support.ui import Select, WebDriverWait

# The shared checklist (tests/checklist.py): this script runs as a file, not a module.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from checklist import check as run_check
from checklist import results

ROOT = Path(__file__).resolve().parents[2]
HOST = "127.0.0.1"
KEY = "inspector-test-key"
WAIT_S = 30.0
#: Shown numbers have 4 significant digits: a relative error of at most 5e-4.
SHOWN_RTOL = 5e-4
#: The console messages Chromium logs for a request answered with this status.
FAILED_REQUEST = "the server responded with a status of {}"


# -------------------------------------------------------------------------- helpers


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


@contextmanager
def server(log: Path) -> Iterator[str]:
    """A real uvicorn (``occrisk serve``) with API keys on; its base URL."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("OCCRISK_")}
    env["OCCRISK_API_KEYS"] = KEY
    command = [sys.executable, "-m", "occrisk", "serve", "--host", HOST, "--port", str(port)]
    base = f"http://{HOST}:{port}"
    with log.open("wb") as out:
        proc = subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        with httpx.Client(timeout=2.0, trust_env=False) as client:
            while True:
                if proc.poll() is not None:
                    raise RuntimeError(f"the server exited with {proc.returncode}: see {log}")
                try:
                    if client.get(base + "/healthz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no /healthz within 60 s: see {log}")
                time.sleep(0.2)
        yield base
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


def browser(chromium: str, chromedriver: str) -> webdriver.Chrome:
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in (
        "--headless=new",
        "--no-sandbox",  # as root
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--no-first-run",
        "--window-size=1500,1300",
        "--lang=en-US",
        "--no-proxy-server",
    ):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    # Both paths given: Selenium Manager (which downloads browsers) is not consulted.
    driver = webdriver.Chrome(options=options, service=DriverService(executable_path=chromedriver))
    driver.set_page_load_timeout(WAIT_S)
    driver.set_script_timeout(WAIT_S)
    return driver


def close(shown: str, value: float, rtol: float = SHOWN_RTOL) -> bool:
    """Whether a number shown with 4 significant digits is ``value``."""
    return math.isclose(float(shown), value, rel_tol=rtol, abs_tol=1e-300)


def same(a: Any, b: Any) -> bool:
    """Equal JSON values, numbers compared as floats (``1`` and ``1.0`` alike)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float):
        return float(a) == float(b)
    return bool(a == b)


NUMBER = re.compile(r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?", re.I)


class Page:
    """The inspector page in the browser, and the service behind it."""

    def __init__(self, driver: webdriver.Chrome, base: str, artifacts: Path) -> None:
        self.driver = driver
        self.base = base
        self.artifacts = artifacts
        self.http = httpx.Client(base_url=base, timeout=120.0, trust_env=False)
        self.console: list[dict[str, Any]] = []

    def by_id(self, id_: str) -> WebElement:
        return self.driver.find_element(By.ID, id_)

    def all(self, css: str) -> list[WebElement]:
        return self.driver.find_elements(By.CSS_SELECTOR, css)

    def wait(self, what: str, cond: Callable[[], Any], timeout: float = WAIT_S) -> Any:
        try:
            return WebDriverWait(self.driver, timeout, poll_frequency=0.1).until(lambda _: cond())
        except TimeoutException:
            raise AssertionError(f"waited {timeout:g} s for {what}") from None

    def js(self, script: str, *args: Any) -> Any:
        return self.driver.execute_script(script, *args)

    def open(self) -> None:
        self.driver.get(self.base + "/inspector")
        self.wait("the example list", lambda: self.by_id("example").get_attribute("data-ready"))

    def logs(self) -> list[dict[str, Any]]:
        """The browser's console entries since the last call."""
        entries: list[dict[str, Any]] = self.driver.get_log("browser")
        self.console += entries
        return entries

    def errors_since(self, *allowed_statuses: int) -> list[str]:
        """SEVERE console entries since the last call, but those of the requests
        provoked with these statuses."""
        allowed = [FAILED_REQUEST.format(s) for s in allowed_statuses]
        return [
            e["message"]
            for e in self.logs()
            if e["level"] == "SEVERE" and not any(a in e["message"] for a in allowed)
        ]

    def example(self, name: str) -> str:
        """Choose an example; the scenario text the page then holds."""
        before = self.by_id("body").get_attribute("value")
        Select(self.by_id("example")).select_by_value(name)
        return str(
            self.wait(
                f"example {name} in the editor",
                lambda: (v := self.by_id("body").get_attribute("value")) != before and v,
            )
        )

    def set_body(self, text: str) -> None:
        """Put a scenario in the editor as a paste would."""
        self.js(
            "const t = document.getElementById('body'); t.value = arguments[0];"
            "t.dispatchEvent(new Event('input'));",
            text,
        )

    def run(self, key: str | None = None) -> None:
        """Press Run and wait for the answer (drawn, or an error shown)."""
        field = self.by_id("api-key")
        field.clear()
        if key:
            field.send_keys(key)
        rendered = self.driver.find_element(By.TAG_NAME, "body").get_attribute("data-rendered")
        self.by_id("run").click()
        self.wait(
            "the run to end",
            lambda: (
                self.by_id("run").is_enabled()
                and (
                    self.driver.find_element(By.TAG_NAME, "body").get_attribute("data-rendered")
                    != rendered
                    or self.by_id("errors").is_displayed()
                )
            ),
        )

    def post(self, text: str, key: str | None = KEY) -> httpx.Response:
        headers = {"content-type": "application/json"}
        if key:
            headers["authorization"] = f"Bearer {key}"
        return self.http.post("/v1/risk", content=text.encode(), headers=headers)

    def value(self, id_: str) -> str:
        return str(self.by_id(id_).get_attribute("data-value"))

    def hover(self, element: WebElement, dx: int = 0, dy: int = 0) -> str:
        """Move the pointer onto an element (offset from its centre); the tooltip."""
        ActionChains(self.driver).move_to_element_with_offset(element, dx, dy).perform()
        tip = self.by_id("tooltip")
        self.wait("the tooltip", tip.is_displayed, timeout=5)
        return str(tip.text)

    def pixel(self, x: float, y: float) -> tuple[int, int, int]:
        """The colour the page shows at document point (x, y) (CSS px)."""
        shot = self.driver.execute_cdp_cmd(
            "Page.captureScreenshot",
            {"format": "png", "clip": {"x": x, "y": y, "width": 1, "height": 1, "scale": 1}},
        )
        png = base64.b64decode(shot["data"])
        chunks: dict[bytes, bytes] = {}
        at = 8
        while at < len(png):
            size = int.from_bytes(png[at : at + 4], "big")
            kind = png[at + 4 : at + 8]
            chunks[kind] = chunks.get(kind, b"") + png[at + 8 : at + 8 + size]
            at += 12 + size
        width, height = int.from_bytes(chunks[b"IHDR"][:4], "big"), chunks[b"IHDR"][4:8]
        assert width == 1 and int.from_bytes(height, "big") == 1, "not a 1 x 1 capture"
        # One pixel after the row's filter byte: every PNG filter leaves it as it is
        # (no left or upper neighbour to predict from).
        raw = zlib.decompress(chunks[b"IDAT"])
        return raw[1], raw[2], raw[3]

    def screenshot(self, name: str) -> Path:
        """The whole page as a PNG in the artifacts folder."""
        height = self.js("return document.documentElement.scrollHeight")
        width = self.js("return document.documentElement.scrollWidth")
        shot = self.driver.execute_cdp_cmd(
            "Page.captureScreenshot",
            {
                "format": "png",
                "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": width, "height": height, "scale": 1},
            },
        )
        path = self.artifacts / name
        path.write_bytes(base64.b64decode(shot["data"]))
        return path


def shown_matches_api(page: Page, api: dict[str, Any]) -> list[str]:
    """Compare every number the page shows with the API's response; the mismatches."""
    bad: list[str] = []
    traj = api["trajectory"]["p_collision"]
    pairs = {
        "traj-mc": traj.get("monte_carlo"),
        "traj-mc-upper": traj.get("monte_carlo_upper_bound"),
        "traj-upper-bound": traj["upper_bound"],
        "traj-lower-bound": traj.get("lower_bound"),
        "traj-decision": traj["decision"]["value"],
    }
    for id_, want in pairs.items():
        exact, text = page.value(id_), page.by_id(id_).text
        if want is None:
            if exact != "":
                bad.append(f"#{id_} shows {exact!r}, the API has none")
            continue
        if not exact or float(exact) != want:
            bad.append(f"#{id_} data-value {exact!r} != {want!r}")
        number = NUMBER.search(text)
        if not number or not close(number.group(), want):
            bad.append(f"#{id_} shows {text!r}, the API {want!r}")
    ci = traj.get("monte_carlo_ci95")
    if ci is not None:
        shown_ci = json.loads(page.value("traj-mc-ci") or "null")
        if shown_ci != ci:
            bad.append(f"#traj-mc-ci {shown_ci} != {ci}")
        nums = [float(x) for x in NUMBER.findall(page.by_id("traj-mc-ci").text.split("%", 1)[1])]
        if len(nums) != 2 or not all(close(str(a), b) for a, b in zip(nums, ci, strict=True)):
            bad.append(f"#traj-mc-ci shows {page.by_id('traj-mc-ci').text!r}, the API {ci}")
    mc = api.get("monte_carlo")
    run = page.by_id("mc-run").text
    if mc and (f"{mc['samples']} sampled" not in run or f"seed {mc['seed']}," not in run):
        bad.append(f"#mc-run {run!r} lacks samples {mc['samples']} or seed {mc['seed']}")
    # Every per-step cell, read in one script (thousands of WebDriver calls are slow).
    cells = page.js(
        "return [...document.querySelectorAll('#steps td[data-field]')].map("
        "td => [td.closest('tr').dataset.state, td.dataset.field, td.dataset.value ?? null,"
        " td.textContent])"
    )
    expected: dict[tuple[int, str], Any] = {}
    for o in [*api["obstacles"], *api["grids"]]:
        p = o["p_collision"]
        for t, v in enumerate(p["analytic"]):
            expected[t, f"{o['id']}.analytic"] = v
        for t, v in enumerate(p.get("monte_carlo") or []):
            expected[t, f"{o['id']}.monte_carlo"] = v
        for t, v in enumerate(p.get("monte_carlo_ci95") or []):
            expected[t, f"{o['id']}.monte_carlo_ci95"] = v
    got = {(int(t), f): (v, text) for t, f, v, text in cells}
    if got.keys() != expected.keys():
        bad.append(f"per-step table: cells {sorted(set(got) ^ set(expected))[:5]} differ")
    for k, w in expected.items():
        if k not in got:
            continue
        v, text = got[k]
        if isinstance(w, list):
            nums = [float(x) for x in NUMBER.findall(text)]
            if len(nums) != 2 or not all(close(str(a), b) for a, b in zip(nums, w, strict=True)):
                bad.append(f"state {k[0]} {k[1]}: shows {text!r}, the API {w}")
        elif v is None or float(v) != w or not close(text, w):
            bad.append(f"state {k[0]} {k[1]}: {v!r} / {text!r}, the API {w!r}")
    warnings = page.by_id("warnings").text
    listed = api.get("warnings") or []
    if not listed and warnings.strip() != "no warnings":
        bad.append(f"#warnings {warnings!r}, the API has none")
    for w in listed:
        if w["code"] not in warnings or w["msg"] not in warnings:
            bad.append(f"warning {w['code']} not listed in {warnings!r}")
    return bad


def run_and_compare(page: Page, text: str) -> dict[str, Any]:
    """Run the editor's scenario ``text`` with the key, fetch the API's answer to the
    same body, and check that the page shows its numbers; that answer."""
    page.run(key=KEY)
    r = page.post(text)
    assert r.status_code == 200, f"the API: HTTP {r.status_code} {r.text[:300]}"
    assert not page.by_id("errors").is_displayed(), page.by_id("errors").text
    api: dict[str, Any] = r.json()
    bad = shown_matches_api(page, api)
    assert not bad, "; ".join(bad[:8])
    return api


# ---------------------------------------------------------------------------- checks


def run_checks(page: Page) -> None:
    lab_file = json.loads((ROOT / "examples" / "lesson_lab.json").read_text())
    state: dict[str, Any] = {}

    def assets() -> str:
        seen = []
        for path, kind in (
            ("/inspector", "text/html"),
            ("/inspector/inspector.js", "text/javascript"),
            ("/inspector/inspector.css", "text/css"),
        ):
            r = page.http.get(path)  # no key
            assert r.status_code == 200, f"GET {path}: HTTP {r.status_code}"
            assert r.headers["content-type"].startswith(kind), r.headers["content-type"]
            csp = r.headers.get("content-security-policy", "")
            assert "script-src 'self'" in csp, f"{path}: CSP {csp!r}"
            seen.append(f"{path} {kind}")
        return ", ".join(seen) + "; CSP script-src 'self'"

    def opens_without_key() -> str:
        page.open()
        names = [o.get_attribute("value") for o in page.all("#example option")]
        assert {"lesson_lab", "corridor"} <= set(names), f"examples listed: {names}"
        errors = page.errors_since()
        assert not errors, f"console errors on load: {errors}"
        return f"examples: {', '.join(n for n in names if n)}"

    def run_without_key() -> str:
        state["lab_text"] = page.example("lesson_lab")
        assert same(json.loads(state["lab_text"]), lab_file), (
            "the editor's lesson_lab differs from examples/lesson_lab.json"
        )
        page.run(key=None)
        box = page.by_id("errors")
        assert box.is_displayed(), "no error shown"
        api = page.post(state["lab_text"], key=None)
        assert api.status_code == 401, f"the API without a key: HTTP {api.status_code}"
        msg = api.json()["detail"][0]["msg"]
        assert "HTTP 401" in box.text and msg in box.text, f"shown: {box.text!r}"
        assert "header.authorization" in box.text, f"no loc in {box.text!r}"
        errors = page.errors_since(401)
        assert not errors, f"console errors: {errors}"
        return box.text.replace("\n", " | ")

    def lab_numbers() -> str:
        text = str(page.by_id("body").get_attribute("value"))
        assert text == state["lab_text"], "the editor does not hold the example"
        api = state["lab_api"] = run_and_compare(page, text)
        points = len(page.all("#prob-plot .point"))
        want = sum(
            len(o["p_collision"]["analytic"]) + len(o["p_collision"].get("monte_carlo") or [])
            for o in [*api["obstacles"], *api["grids"]]
        )
        assert points == want, f"{points} plotted points, {want} values in the response"
        states = len(page.all("#top-view circle.state"))
        assert states == len(api["belief"]["mean"]), f"{states} states drawn"
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        p = api["trajectory"]["p_collision"]
        page.screenshot("inspector.png")
        return (
            f"P(collision) MC {p['monte_carlo']:.4g}, upper bound {p['upper_bound']:.4g}, "
            f"{points} points, {len(api['times'])} states; screenshot inspector.png"
        )

    def hover() -> str:
        api = state["lab_api"]
        person = api["obstacles"][0]
        p = person["p_collision"]
        t = max(range(len(p["analytic"])), key=lambda k: p["analytic"][k])
        marker = page.driver.find_element(
            By.CSS_SELECTOR,
            f'#prob-plot circle.point[data-object="{person["id"]}"][data-state="{t}"]',
        )
        tip = page.hover(marker)
        head = re.search(r"t = (\S+) s \(state (\d+)\)", tip)
        assert head and close(head.group(1), api["times"][t]) and int(head.group(2)) == t, tip
        assert f"obstacle {person['id']}" in tip, tip
        value = re.search(rf"analytic, {p['analytic_kind']}: P = (\S+)", tip)
        assert value and close(value.group(1), p["analytic"][t]), f"{tip!r} vs {p['analytic'][t]}"
        mc = re.search(r"Monte Carlo estimate: P = (\S+), 95% \[(\S+), (\S+)\]", tip)
        want = [p["monte_carlo"][t], *p["monte_carlo_ci95"][t]]
        assert mc and all(close(a, b) for a, b in zip(mc.groups(), want, strict=True)), (
            f"{tip!r} vs Monte Carlo {want}"
        )
        assert page.all("#top-cursor > *"), "the state is not highlighted in the top view"
        # A state of the mean path: its time and mean position.
        s = len(api["times"]) // 2
        dot = page.driver.find_element(By.CSS_SELECTOR, f'#top-view circle.state[data-state="{s}"]')
        pose = page.hover(dot)
        pos = re.search(r"mean position \((\S+), (\S+)\) m", pose)
        mean = api["belief"]["mean"][s]
        assert pos and close(pos.group(1), mean[0]) and close(pos.group(2), mean[1]), pose
        # The top-right cell of the lab's grid (clear of obstacles and path).
        grid = lab_file["grids"][0]
        image = page.driver.find_element(By.CSS_SELECTOR, '#top-view image[data-grid="map"]')
        rect = image.rect
        cw, ch = rect["width"] / grid["width"], rect["height"] / grid["height"]
        cell = page.hover(image, int(rect["width"] / 2 - cw / 2), int(-rect["height"] / 2 + ch / 2))
        i, j = grid["width"] - 1, grid["height"] - 1
        pv = grid["probabilities"][j * grid["width"] + i]
        assert f"cell ({i}, {j})" in cell and re.search(rf"p = {pv:g}\b", cell), cell
        ActionChains(page.driver).move_by_offset(0, 0).perform()
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        return " | ".join(tip.splitlines()[:4]) + f" | grid {cell.splitlines()[0]}"

    def equal_axes() -> str:
        person = page.driver.find_element(By.CSS_SELECTOR, '#top-view [data-obstacle="person"]')
        w, h = person.rect["width"], person.rect["height"]
        assert abs(w - h) <= 1.0, f"the person (a circle) is drawn {w:.1f} x {h:.1f} px"
        grid = lab_file["grids"][0]
        image = page.driver.find_element(By.CSS_SELECTOR, '#top-view image[data-grid="map"]')
        gw, gh = image.rect["width"], image.rect["height"]
        px_per_m = gw / (grid["width"] * grid["resolution"])
        ratio = gh / (grid["height"] * grid["resolution"]) / px_per_m
        assert abs(ratio - 1) < 0.02, f"y pixels per metre / x pixels per metre = {ratio:.3f}"
        radius = w / 2 / px_per_m
        assert abs(radius - 0.3) < 0.02, f"the person's radius is drawn as {radius:.3f} m"
        return f"{px_per_m:.1f} px/m on both axes; the 0.3 m person drawn {radius:.3f} m"

    def samples() -> str:
        body = json.loads(state["lab_text"])
        body["monte_carlo"] = {**body["monte_carlo"], "return_samples": 20}
        text = json.dumps(body)
        page.set_body(text)
        api = run_and_compare(page, text)
        returned = (api.get("monte_carlo") or {}).get("trajectories") or []
        hits = sum(1 for s in returned if s.get("first_collision"))
        drawn = len(page.all("#top-view polyline.sample"))
        drawn_hits = len(page.all("#top-view polyline.sample.hit"))
        marks = len(page.all("#top-view .first-collision"))
        assert (drawn, drawn_hits, marks) == (len(returned), hits, hits), (
            f"drawn {drawn} samples, {drawn_hits} hits, {marks} marks; the API returned "
            f"{len(returned)}, {hits} in collision"
        )
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        if returned:
            page.screenshot("inspector-samples.png")
            return f"{len(returned)} returned, {hits} in collision: drawn and marked"
        return "the service returned no trajectories (monte_carlo.trajectories): none drawn"

    def made_up_response() -> str:
        # A response with trajectories and warnings, whatever the service returns yet.
        api = json.loads(json.dumps(state["lab_api"]))
        request = json.loads(state["lab_text"])
        means = api["belief"]["mean"]
        person = api["obstacles"][0]["id"]
        api["monte_carlo"]["trajectories"] = [
            {"states": means, "first_collision": {"state": 3, "time": api["times"][3],
                                                  "object": person}},
            {"states": [[x, y - 0.3, h] for x, y, h in means], "first_collision": None},
            {"states": [[x, y + 0.3, h] for x, y, h in means], "first_collision": None},
        ]  # fmt: skip
        api["warnings"] = [
            {"code": "start_in_collision", "msg": "the start pose is in collision",
             "loc": ["robot", "belief", "mean"]},
            {"code": "implausible_variance", "msg": "heading sigma above pi", "loc": []},
        ]  # fmt: skip
        page.js("window.occriskInspector.render(arguments[0], arguments[1])", request, api)
        drawn = len(page.all("#top-view polyline.sample"))
        hits = page.all("#top-view polyline.sample.hit")
        marks = page.all("#top-view .first-collision")
        assert (drawn, len(hits), len(marks)) == (3, 1, 1), (drawn, len(hits), len(marks))
        miss_colour = page.all("#top-view polyline.sample.miss")[0].get_attribute("stroke")
        assert hits[0].get_attribute("stroke") != miss_colour, "hits and misses share a colour"
        tip = page.hover(marks[0])
        assert f"first collision at t = {api['times'][3]:g} s (state 3) with {person}" in tip, tip
        listed = page.by_id("warnings").text
        assert "start_in_collision the start pose is in collision (at robot.belief.mean)" in (
            listed
        ), listed
        assert "implausible_variance heading sigma above pi" in listed, listed
        assert "no warnings" not in listed, listed
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        page.screenshot("inspector-made-up.png")
        return f"3 trajectories, 1 hit marked; warnings: {listed.replace(chr(10), ' | ')}"

    def threshold() -> str:
        field = page.by_id("threshold")
        assert field.get_attribute("value") == "0.01", f"default {field.get_attribute('value')}"
        decision = state["lab_api"]["trajectory"]["p_collision"]["decision"]["value"]

        def plotted(label: str) -> Callable[[], bool]:
            return lambda: label in page.by_id("prob-plot").text

        verdicts = []
        for value in (0.01, 0.99):
            field.clear()
            field.send_keys(str(value))
            label = f"threshold {value:g}"
            page.wait(label, plotted(label))
            verdict = page.by_id("traj-verdict").text
            want = "above the threshold" if decision > value else "at or below the threshold"
            assert verdict.startswith(f"{want} {value:g}"), f"decision {decision}: {verdict!r}"
            verdicts.append(verdict)
        field.clear()
        field.send_keys("0.01")
        return " | ".join(verdicts)

    def from_file() -> str:
        path = page.artifacts / "scenario-from-file.json"
        text = json.dumps(lab_file)
        path.write_text(text)
        page.by_id("file").send_keys(str(path.resolve()))
        page.wait(
            "the file in the editor", lambda: page.by_id("body").get_attribute("value") == text
        )
        path.unlink()
        return f"{len(text)} characters, as in the file"

    def invalid_field() -> str:
        body = json.loads(state["lab_text"])
        body["robot"]["motion"]["dt"] = -0.1
        text = json.dumps(body, indent=1)
        page.set_body(text)
        page.run(key=KEY)
        r = page.post(text)
        assert r.status_code == 422, f"the API: HTTP {r.status_code}"
        box = page.by_id("errors")
        assert box.is_displayed(), "no error shown"
        for item in r.json()["detail"]:
            loc = ".".join(str(p) for p in item["loc"][1:])
            assert f"{loc}: {item['msg']}" in box.text, (
                f"{loc}: {item['msg']!r} not in {box.text!r}"
            )
        assert "HTTP 422" in box.text, box.text
        errors = page.errors_since(422)
        assert not errors, f"console errors: {errors}"
        return box.text.replace("\n", " | ")

    def not_json() -> str:
        page.set_body('{\n  "robot": {"motion": },\n  "controls": []\n}')
        page.run(key=KEY)
        box = page.by_id("errors")
        assert box.is_displayed() and "not valid JSON" in box.text, box.text
        assert "line 2" in box.text, f"no line in {box.text!r}"
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        return box.text.replace("\n", " | ")

    def corridor() -> str:
        text = page.example("corridor")
        run_and_compare(page, text)
        grid = json.loads(text)["grids"][0]
        unknown = sum(1 for v in grid["occupancy"] if v == -1)
        image = page.driver.find_element(By.CSS_SELECTOR, "#top-view image[data-grid]")
        shown = int(image.get_attribute("data-unknown-cells") or -1)
        assert shown == unknown > 0, f"{shown} unknown cells drawn, {unknown} in the request"
        # The colours shown at cell centres clear of the robot's drawings: the walls of
        # rows 0 and 23, the unknown block, the 70% block at x = 4 m, y = 0.2..0.6 m
        # and its mirror image, free (row 0 is at the origin, the bottom), free space.
        page.js("window.scrollTo(0, 0)")
        rect = image.rect
        cols, rows = grid["width"], grid["height"]
        seen = []
        for i, j in ((75, 0), (75, 23), (75, 10), (72, 2), (39, 3), (39, 20), (5, 5)):
            v = grid["occupancy"][j * cols + i]
            x = rect["x"] + (i + 0.5) * rect["width"] / cols
            y = rect["y"] + (rows - j - 0.5) * rect["height"] / rows
            colour = page.pixel(x, y)
            if v == -1:
                assert max(colour) - min(colour) > 30, f"unknown cell ({i}, {j}) is grey {colour}"
            else:
                grey = 255 * (1 - v / 100)
                assert all(abs(c - grey) <= 2 for c in colour), (
                    f"cell ({i}, {j}), occupancy {v}: shown {colour}, grey {grey:.0f} expected"
                )
            seen.append(f"({i}, {j}) {v}: {colour}")
        legend = page.by_id("top-legend").text
        assert "unknown (-1) cells" in legend, legend
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        page.screenshot("inspector-corridor.png")
        return (
            f"{unknown} unknown cells; numbers equal the API's; screenshot inspector-corridor.png"
        )

    def other_examples() -> str:
        names = [o.get_attribute("value") for o in page.all("#example option")]
        done = []
        for name in [n for n in names if n and n not in ("lesson_lab", "corridor")]:
            text = page.example(name)
            api = run_and_compare(page, text)
            done.append(f"{name} P = {api['trajectory']['p_collision']['decision']['value']:.3g}")
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        return ", ".join(done) or "no other example"

    def start_in_collision() -> str:
        # The robot starts on the person: whatever warnings the service gives, the page
        # lists exactly those.
        body = json.loads(state["lab_text"])
        body["robot"]["belief"]["mean"] = [*lab_file["obstacles"][0]["mean"], 0.0]
        text = json.dumps(body)
        page.set_body(text)
        api = run_and_compare(page, text)
        errors = page.errors_since()
        assert not errors, f"console errors: {errors}"
        codes = [w["code"] for w in api.get("warnings") or []]
        return f"warnings listed as the API gives them: {codes or 'none'}"

    def rotated_grid() -> str:
        # A grid turned by 0.5 rad (ROS's [x, y, yaw] origin) with one occupied cell. The
        # person, a circle of 0.3 m at (1.2, 0.78), gives the world-to-page mapping.
        body = json.loads(state["lab_text"])
        cols, rows, h, yaw, origin = 10, 4, 0.2, 0.5, (2.5, -1.0)
        cells = [0] * (cols * rows)
        cells[3 * cols + 8] = 100
        body["grids"] = [
            {"id": "turned", "origin": [*origin, yaw], "resolution": h, "width": cols,
             "height": rows, "occupancy": cells}
        ]  # fmt: skip
        text = json.dumps(body)
        page.set_body(text)
        run_and_compare(page, text)
        page.js("window.scrollTo(0, 0)")
        person = page.driver.find_element(By.CSS_SELECTOR, '#top-view [data-obstacle="person"]')
        box = person.rect
        scale = box["width"] / 0.6  # px per m
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

        def shown(x: float, y: float) -> tuple[int, int, int]:
            return page.pixel(cx + scale * (x - 1.2), cy - scale * (y - 0.78))

        def centre(i: int, j: int, turn: float) -> tuple[float, float]:
            u, v = (i + 0.5) * h, (j + 0.5) * h  # in the grid's frame
            return (
                origin[0] + math.cos(turn) * u - math.sin(turn) * v,
                origin[1] + math.sin(turn) * u + math.cos(turn) * v,
            )

        turned = centre(8, 3, yaw)
        dark = shown(*turned)
        assert max(dark) <= 2, f"the occupied cell at {turned} is shown {dark}"
        unturned = shown(*centre(8, 3, 0.0))
        assert min(unturned) > 200, f"where the cell would be without yaw: {unturned}"
        free = shown(*centre(4, 1, yaw))
        assert min(free) >= 253, f"a free cell of the grid is shown {free}"
        page.screenshot("inspector-rotated-grid.png")
        return f"occupied cell at ({turned[0]:.3f}, {turned[1]:.3f}) m shown {dark}"

    def offline() -> str:
        urls = page.js("return performance.getEntriesByType('resource').map(e => e.name)")
        urls.append(page.driver.current_url)
        origin = urlsplit(page.base)
        foreign = [u for u in urls if urlsplit(u)[:2] != origin[:2] and not u.startswith("data:")]
        assert not foreign, f"requests to other origins: {foreign}"
        return f"{len(urls)} requests, all to {page.base}"

    def console() -> str:
        page.logs()
        severe = [e for e in page.console if e["level"] == "SEVERE"]
        provoked = [
            e
            for e in severe
            if FAILED_REQUEST.format(401) in e["message"]
            or FAILED_REQUEST.format(422) in e["message"]
        ]
        other = [e["message"] for e in severe if e not in provoked]
        assert not other, f"console errors: {other}"
        return f"{len(page.console)} console entries, {len(provoked)} of them the provoked 401/422"

    def check(name: str, fn: Callable[[], str | None]) -> bool:
        if page.driver.current_url.startswith("http"):
            page.logs()  # what an earlier check left
        return run_check(name, fn)

    check("GET /inspector and its assets without a key: content types, CSP", assets)
    if not check("the page opens without a key and lists the examples", opens_without_key):
        return
    check("lesson_lab without the key: the 401 is shown with its loc", run_without_key)
    if check("lesson_lab with the key: every number shown equals the API's", lab_numbers):
        check("hover: time, value and kind; the state highlighted; a grid cell", hover)
        check("the top view has equal axes", equal_axes)
        check("monte_carlo.return_samples: the returned trajectories drawn", samples)
        check("a response with trajectories and warnings: drawn and listed", made_up_response)
        check("the threshold: default 0.01, drawn and held against the decision", threshold)
        check("a start in collision: the service's warnings are listed", start_in_collision)
        check("a grid turned by its yaw is drawn turned", rotated_grid)
        check("a 422 is shown with each field's path and message", invalid_field)
    check("a scenario opened from a file", from_file)
    check("a scenario that is not JSON is shown with its line", not_json)
    check("corridor (ROS occupancy): unknown cells drawn, numbers equal", corridor)
    check("every other example: the numbers shown equal the API's", other_examples)
    check("nothing loaded from another origin (works offline)", offline)
    check("no console errors (besides the provoked 401 and 422)", console)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--artifacts", type=Path, default=ROOT / "artifacts")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    parser.add_argument("--chromedriver", default="/usr/bin/chromedriver")
    args = parser.parse_args()
    args.artifacts.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    try:
        with server(args.artifacts / "inspector-server.log") as base:
            driver = browser(args.chromium, args.chromedriver)
            try:
                page = Page(driver, base, args.artifacts)
                run_checks(page)
            finally:
                driver.quit()
    except Exception as exc:  # the server or the browser did not start
        results.append(("set up the server and the browser", False, 0.0, repr(exc)))
        print(f"FAIL  set up the server and the browser  {exc!r}")
    failed = sum(1 for r in results if not r[1])
    print(f"\nbrowser checks took {time.monotonic() - t0:.1f} s; artifacts in {args.artifacts}")
    print(f"browser: {len(results) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
