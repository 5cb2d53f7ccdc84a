"""Checks of the service image in real containers (run by .ci/image-test, not by pytest).

    python3 tests/image/check_image.py --image IMAGE [--image-root DIR] [--pip-ca FILE]

Needs podman, configured through the environment (CONTAINERS_CONF,
CONTAINERS_STORAGE_CONF, as .ci/image-test sets them), and Python's standard library
only. Every container runs with the host's network on a free loopback port, and is
removed by its id at the end whatever happens. Prints each check with its time, the
timings of the phases and a closing line ``image: N passed, M failed``; exits 1 if any
check failed.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

# The shared checklist (tests/checklist.py): this script runs as a file, not a module.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from checklist import check, results

UID = "10001"
#: `podman stop -t`: above uvicorn's --timeout-graceful-shutdown, as compose's
#: stop_grace_period is.
STOP_TIMEOUT = 60
KEYS = ("k1", "k2")
FILE_KEY = "k3-from-file"
ROOT = Path(__file__).resolve().parents[2]


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None  # a 3xx is the answer to check, not a place to go


_opener = urllib.request.build_opener(urllib.request.ProxyHandler({}), _NoRedirect())
_containers: list[str] = []
_secrets: list[str] = []
phases: list[tuple[str, float]] = []


# -- helpers ---------------------------------------------------------------------------------


def podman(*args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess:
    out = subprocess.run(
        ["podman", *args], capture_output=True, text=True, timeout=timeout, check=False
    )
    if check and out.returncode != 0:
        raise RuntimeError(f"podman {' '.join(args[:2])}: {out.stderr.strip() or out.stdout}")
    return out


def cleanup() -> None:
    """Remove the containers and secrets this run made, by id."""
    while _containers:
        podman("rm", "-f", "-t", "0", _containers.pop(), check=False)
    while _secrets:
        podman("secret", "rm", _secrets.pop(), check=False)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Response:
    def __init__(self, status: int, headers: dict[str, str], body: bytes) -> None:
        self.status, self.headers, self.body = status, headers, body

    def json(self) -> Any:
        return json.loads(self.body)


def http(
    method: str,
    url: str,
    body: Any = None,
    headers: dict[str, str] | None = None,
    timeout: float = 30,
) -> Response:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers=dict(headers or {}))
    if data is not None:
        req.add_header("content-type", "application/json")
    try:
        with _opener.open(req, timeout=timeout) as r:
            return Response(r.status, {k.lower(): v for k, v in r.headers.items()}, r.read())
    except urllib.error.HTTPError as e:
        return Response(e.code, {k.lower(): v for k, v in e.headers.items()}, e.read())


class Container:
    def __init__(self, name: str, image: str, env: dict[str, str], *extra: str) -> None:
        self.name = name
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {"UVICORN_HOST": "127.0.0.1", "UVICORN_PORT": str(self.port), **env}
        args = ["run", "-d", "--network", "host", "--stop-timeout", str(STOP_TIMEOUT)]
        for k, v in env.items():
            args += ["-e", f"{k}={v}"]
        out = podman(*args, *extra, image)
        self.id = out.stdout.strip().splitlines()[-1]
        _containers.append(self.id)

    def running(self) -> bool:
        out = podman("inspect", "--format", "{{.State.Running}}", self.id, check=False)
        return out.stdout.strip() == "true"

    def logs(self) -> str:
        out = podman("logs", self.id, check=False)
        return out.stdout + out.stderr

    def exec(self, *cmd: str) -> str:
        return podman("exec", self.id, *cmd).stdout.strip()

    def inspect(self) -> dict[str, Any]:
        return json.loads(podman("inspect", self.id).stdout)[0]

    def wait_healthy(self, limit: float = 90) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < limit:
            if not self.running():
                raise AssertionError(f"{self.name} exited:\n{self.logs()[-3000:]}")
            try:
                if http("GET", self.url + "/healthz", timeout=2).status == 200:
                    return time.monotonic() - t0
            except OSError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"{self.name}: no /healthz in {limit} s:\n{self.logs()[-3000:]}")


class Phase:
    def __init__(self, name: str) -> None:
        self.name = name

    def __enter__(self) -> None:
        print(f"\n-- {self.name}")
        self.t0 = time.monotonic()

    def __exit__(self, *exc: object) -> None:
        phases.append((self.name, time.monotonic() - self.t0))


def trajectory_probability(r: Response) -> float:
    assert r.status == 200, f"HTTP {r.status}: {r.body[:300]!r}"
    p = r.json()["trajectory"]["p_collision"]
    mc = p["monte_carlo"]
    assert isinstance(mc, float) and 0.0 <= mc <= 1.0, f"monte_carlo = {mc!r}"
    for key in ("upper_bound", "lower_bound"):
        assert p.get(key) is None or 0.0 <= p[key] <= 1.0, f"{key} = {p[key]!r}"
    return mc


def image_config(image: str) -> dict[str, Any]:
    return json.loads(podman("image", "inspect", image).stdout)[0]


# -- the checks ------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> None:
    scenario = json.loads(Path(args.example).read_text())
    long_scenario = dict(scenario)
    long_scenario["controls"] = [[1.0, 0.2]] * 60
    long_scenario["monte_carlo"] = {"samples": 100_000, "seed": 7}

    config = image_config(args.image)
    cfg = config.get("Config", {})

    with Phase("image configuration"):

        def user() -> str:
            assert cfg.get("User") == f"{UID}:{UID}", f"USER {cfg.get('User')!r}"
            return cfg["User"]

        def healthcheck() -> str:
            hc = config.get("Healthcheck") or cfg.get("Healthcheck") or {}
            assert hc.get("Test"), f"no HEALTHCHECK in {sorted(config)}"
            for key in ("StartPeriod", "Retries", "Interval", "Timeout"):
                assert hc.get(key), f"HEALTHCHECK without {key}: {hc}"
            return f"start period {hc['StartPeriod'] / 1e9:g} s, retries {hc['Retries']}"

        def labels() -> str:
            oci = {k: v for k, v in (cfg.get("Labels") or {}).items() if k.startswith("org.")}
            for key in ("title", "version", "revision", "created", "base.name"):
                assert f"org.opencontainers.image.{key}" in oci, f"no label {key}: {oci}"
            return ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in oci.items())

        def command() -> str:
            cmd = cfg.get("Cmd") or []
            assert "--timeout-graceful-shutdown" in cmd, cmd
            # Idle connections outlive clients' 5 s keep-alive (no reuse of a closing one).
            assert float(cmd[cmd.index("--timeout-keep-alive") + 1]) > 5.0, cmd
            env = dict(e.split("=", 1) for e in cfg.get("Env", []))
            for key in ("WEB_CONCURRENCY", "FORWARDED_ALLOW_IPS", "VIRTUAL_ENV"):
                assert key in env, f"no {key} in the image's environment"
            leaked = [k for k in env if k in ("PIP_CERT", "PIP_CONFIG_FILE", "PIP_INDEX_URL")]
            assert not leaked, f"build settings left in the image: {leaked}"
            return " ".join(cmd)

        check("image runs as USER 10001:10001", user)
        check("HEALTHCHECK with --start-period and --retries", healthcheck)
        check("OCI labels", labels)
        check("uvicorn command, WEB_CONCURRENCY, FORWARDED_ALLOW_IPS", command)
        if args.rebuild_cached:

            def rebuild() -> None:
                assert args.rebuild_cached == "yes", "the dependency layer was rebuilt"

            check("a source edit rebuilds without reinstalling dependencies", rebuild)
        if args.image_root:
            root = Path(args.image_root)
            check("no build secret left in the image", lambda: no_secrets(args, root))

    with Phase("start containers and wait for /healthz"):
        secret = f"occrisk-image-test-keys-{os.getpid()}"
        keys_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"{secret}.txt"
        keys_file.write_text(f"# API keys, one a line\n{FILE_KEY}\n")
        podman("secret", "create", secret, str(keys_file))
        _secrets.append(secret)
        keys_file.unlink()
        hardened = (
            "--read-only", "--tmpfs", "/tmp", "--cap-drop", "ALL",
            "--security-opt", "no-new-privileges",
        )  # fmt: skip
        open_ = Container("open", args.image, {"OCCRISK_MAX_WORK_SECONDS": "20"}, *hardened)
        keyed = Container(
            "keys-env",
            args.image,
            {
                "OCCRISK_API_KEYS": ",".join(KEYS),
                "OCCRISK_MAX_WORK_SECONDS": "20",
                "WEB_CONCURRENCY": "2",
                "FORWARDED_ALLOW_IPS": "192.0.2.1",
            },
            *hardened,
        )
        filed = Container(
            "keys-file",
            args.image,
            {"OCCRISK_API_KEYS_FILE": f"/run/secrets/{secret}"},
            "--secret",
            secret,
        )
        for c in (open_, keyed, filed):
            check(f"{c.name} container answers /healthz", lambda c=c: f"{c.wait_healthy():.1f} s")

    with Phase("requests, user, healthcheck"):

        def risk() -> str:
            t0 = time.monotonic()
            mc = trajectory_probability(http("POST", open_.url + "/v1/risk", scenario))
            return f"P(collision) = {mc:.4f} in {time.monotonic() - t0:.2f} s"

        def uid() -> str:
            ids = open_.exec("sh", "-c", "id -u; id -g").split()
            assert ids == [UID, UID], f"id -u, id -g: {ids}"
            status = open_.exec("cat", "/proc/1/status")
            uids = re.search(r"^Uid:\s+(.*)$", status, re.M)
            assert uids and set(uids.group(1).split()) == {UID}, f"PID 1 Uid: {uids}"
            return f"uid {ids[0]}, gid {ids[1]}, PID 1 uid {UID}"

        def podman_healthcheck() -> str:
            out = podman("healthcheck", "run", open_.id, check=False)
            assert out.returncode == 0, f"rc {out.returncode}: {out.stdout}{out.stderr}"
            state = open_.inspect()["State"]
            health = state.get("Health") or state.get("Healthcheck") or {}
            assert health.get("Status") == "healthy", f"health: {health}"
            return health["Status"]

        def proxy_headers() -> str:
            # A trailing-slash redirect names the scheme the server believes in.
            h = {"x-forwarded-proto": "https", "x-forwarded-for": "203.0.113.9"}
            trusted = http("GET", open_.url + "/healthz/", headers=h).headers.get("location")
            assert trusted == open_.url.replace("http:", "https:") + "/healthz", trusted
            ignored = http("GET", keyed.url + "/healthz/", headers=h).headers.get("location")
            assert ignored == keyed.url + "/healthz", f"an untrusted proxy's header: {ignored}"
            return (
                "X-Forwarded-Proto from 127.0.0.1 trusted; not with FORWARDED_ALLOW_IPS=192.0.2.1"
            )

        def workers() -> str:
            n = keyed.exec(
                "python",
                "-c",
                "import os; print(sum(b'spawn_main' in open(f'/proc/{p}/cmdline', 'rb').read()"
                " for p in os.listdir('/proc') if p.isdigit() and int(p) != os.getpid()))",
            )
            assert n == "2", f"{n} uvicorn worker processes with WEB_CONCURRENCY=2"
            return f"{n} workers"

        def inspector() -> str:
            # The page and its assets are package data: a wheel without them would 404.
            sizes = []
            for path, kind in (
                ("/inspector", "text/html"),
                ("/inspector/inspector.js", "text/javascript"),
                ("/inspector/inspector.css", "text/css"),
            ):
                r = http("GET", keyed.url + path)
                assert r.status == 200, f"GET {path} (keys on): {r.status}"
                assert r.headers["content-type"].startswith(kind), r.headers["content-type"]
                sizes.append(len(r.body))
            return f"page and assets served, open with keys on ({sum(sizes)} bytes)"

        check("POST /v1/risk examples/lesson_lab.json: 200, P in [0, 1]", risk)
        check("GET /inspector and its assets", inspector)
        check("the service runs as uid 10001", uid)
        check("podman healthcheck run: healthy", podman_healthcheck)
        check("proxy headers trusted from FORWARDED_ALLOW_IPS", proxy_headers)
        check("workers from WEB_CONCURRENCY", workers)

    with Phase("API keys"):

        def keys_env() -> str:
            r = http("POST", keyed.url + "/v1/risk", scenario)
            assert r.status == 401, f"no key: HTTP {r.status}, not 401"
            auth = r.headers.get("www-authenticate", "")
            assert auth.startswith("Bearer"), f"WWW-Authenticate: {auth!r}"
            r = http("POST", keyed.url + "/v1/risk", scenario, {"authorization": "Bearer nope"})
            assert r.status == 401, f"a wrong key: HTTP {r.status}, not 401"
            for key in KEYS:
                h = {"authorization": f"Bearer {key}"}
                trajectory_probability(http("POST", keyed.url + "/v1/risk", scenario, h))
            r = http("GET", keyed.url + "/v1/models")
            assert r.status == 401, f"GET /v1/models without a key: HTTP {r.status}"
            return "401 + WWW-Authenticate: Bearer without a key, 200 with k1 and k2"

        def open_routes() -> str:
            for route in ("/healthz", "/readyz", "/metrics"):
                r = http("GET", keyed.url + route)
                assert r.status == 200, f"GET {route} without a key: HTTP {r.status}"
            return "/healthz, /readyz, /metrics"

        def keys_file() -> str:
            r = http("POST", filed.url + "/v1/risk", scenario)
            assert r.status == 401, f"no key: HTTP {r.status}, not 401"
            h = {"authorization": f"Bearer {FILE_KEY}"}
            trajectory_probability(http("POST", filed.url + "/v1/risk", scenario, h))
            return "401 without, 200 with the key of OCCRISK_API_KEYS_FILE (a podman secret)"

        check("OCCRISK_API_KEYS=k1,k2: /v1 needs Authorization: Bearer", keys_env)
        check("with keys, /healthz, /readyz and /metrics stay open", open_routes)
        check("OCCRISK_API_KEYS_FILE from a secret", keys_file)

    with Phase("podman stop during a long request"):

        def timeouts() -> str:
            cmd = cfg.get("Cmd") or []
            graceful = float(cmd[cmd.index("--timeout-graceful-shutdown") + 1])
            compose = re.search(r"stop_grace_period:\s*(\d+)s", (ROOT / "compose.yaml").read_text())
            assert compose, "no stop_grace_period in compose.yaml"
            grace = float(compose.group(1))
            deadline = open_.exec(
                "python",
                "-c",
                "from occrisk_service.service.settings import Settings as S;"
                " print(getattr(S(), 'deadline_s', 'none'))",
            )
            assert deadline != "none", "the service has no request deadline (deadline_s)"
            assert float(deadline) < graceful < min(STOP_TIMEOUT, grace), (
                f"deadline {deadline} s, graceful shutdown {graceful} s, "
                f"stop timeout {STOP_TIMEOUT} s, compose stop_grace_period {grace} s"
            )
            return (
                f"deadline {float(deadline):g} s < graceful shutdown {graceful:g} s"
                f" < stop timeout {STOP_TIMEOUT} s, stop_grace_period {grace:g} s"
            )

        def stop_during_request(c: Container, headers: dict[str, str] | None = None) -> str:
            done: dict[str, Any] = {}

            def post() -> None:
                try:
                    url = c.url + "/v1/risk"
                    done["response"] = http("POST", url, long_scenario, headers, timeout=120)
                except Exception as exc:
                    done["error"] = exc
                done["t"] = time.monotonic()

            t0 = time.monotonic()
            worker = threading.Thread(target=post, daemon=True)
            worker.start()
            time.sleep(1.0)
            assert worker.is_alive(), f"the long request ended within 1 s: {done}"
            t_stop = time.monotonic()
            stop = podman("stop", "-t", str(STOP_TIMEOUT), c.id, timeout=STOP_TIMEOUT + 30)
            t_stopped = time.monotonic()
            worker.join(60)
            assert "error" not in done, f"the request failed: {done.get('error')!r}"
            assert "response" in done, "no answer"
            mc = trajectory_probability(done["response"])
            assert done["t"] > t_stop, "the request was not in flight at SIGTERM"
            state = c.inspect()["State"]
            assert state.get("ExitCode") == 0, f"exit code {state.get('ExitCode')}: {stop.stderr}"
            logs = c.logs()
            assert "Waiting for connections to close" in logs or "Shutting down" in logs, logs
            return (
                f"SIGTERM at {t_stop - t0:.1f} s, answer 200 (P = {mc:.4f}) at"
                f" {done['t'] - t0:.1f} s, container exited 0 at {t_stopped - t0:.1f} s"
            )

        check("request deadline < graceful shutdown < stop timeout", timeouts)
        check(
            "podman stop during a long request: it finishes with 200",
            lambda: stop_during_request(open_),
        )
        check(
            "the same with WEB_CONCURRENCY=2 (and a key)",
            lambda: stop_during_request(keyed, {"authorization": f"Bearer {KEYS[1]}"}),
        )

    with Phase("remove the containers"):
        cleanup()


def no_secrets(args: argparse.Namespace, root: Path) -> str:
    """No file of the build's secrets is in the image: /run/secrets is empty, and no
    certificate of the pip CA bundle that is not in the image's own bundles is in any file."""
    leftovers = [p for p in (root / "run" / "secrets").glob("*")] if root.is_dir() else []
    assert not leftovers, f"left in /run/secrets: {leftovers}"
    if not args.pip_ca:
        return "/run/secrets empty (no pip CA given)"

    def certs(text: str) -> set[str]:
        pem = r"-----BEGIN CERTIFICATE-----(.*?)-----END CERTIFICATE-----"
        blocks = re.findall(pem, text, re.S)
        return {"".join(b.split()) for b in blocks}

    own: set[str] = set()
    for bundle in [root / "etc/ssl/certs/ca-certificates.crt", *root.glob("opt/venv/**/*.pem")]:
        own |= certs(bundle.read_text(errors="replace"))
    foreign = certs(Path(args.pip_ca).read_text()) - own
    # The middle 48 characters of each certificate: what a copy of it must contain.
    needles = [c[len(c) // 2 : len(c) // 2 + 48].encode() for c in foreign]
    found: list[str] = []
    files = 0
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if not (Path(dirpath) / d).is_symlink()]
        for name in filenames:
            path = Path(dirpath) / name
            if path.is_symlink() or not path.is_file() or path.stat().st_size > 64 << 20:
                continue
            files += 1
            data = path.read_bytes()
            # A PEM file wraps its base64 at 64 characters: compare without newlines.
            if b"-----BEGIN" in data:
                data = data.replace(b"\n", b"")
                found += [str(path.relative_to(root)) for n in needles if n in data]
    assert not found, f"the build's CA is in the image: {sorted(set(found))}"
    return f"/run/secrets empty; none of the {len(foreign)} host-only CAs in {files} files"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", required=True)
    parser.add_argument("--example", default=str(ROOT / "examples" / "lesson_lab.json"))
    parser.add_argument("--image-root", default="", help="the image mounted (podman image mount)")
    parser.add_argument("--pip-ca", default="", help="the CA bundle given to the build")
    parser.add_argument("--rebuild-cached", default="", help="yes/no from .ci/image-test")
    args = parser.parse_args()
    atexit.register(cleanup)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    t0 = time.monotonic()
    try:
        run(args)
    except Exception as exc:
        results.append(("the checks ran to the end", False, 0.0, repr(exc)))
        print(f"FAIL  the checks ran to the end: {exc!r}")
    finally:
        cleanup()
    print("\n-- check phases")
    for name, dt in phases:
        print(f"   {name:<44} {dt:7.1f} s")
    print(f"   {'all checks':<44} {time.monotonic() - t0:7.1f} s")
    failed = [name for name, ok, _, _ in results if not ok]
    for name in failed:
        print(f"FAILED: {name}")
    print(f"image: {len(results) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
