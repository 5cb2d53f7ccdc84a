# occrisk service image.
#
#   docker build -t occrisk .                 (podman: podman build --format docker -t occrisk .)
#   docker run --rm -p 127.0.0.1:8000:8000 occrisk      or: docker compose up --build
#
# Behind a TLS-intercepting proxy, hand pip the proxy's CA as a build secret (one CA or a
# whole bundle; it is added to pip's own bundle for the install step and never stored in
# the image), and if pip needs its own configuration to reach an index, a pip.conf:
#
#   docker build --secret id=pip_ca,src=/etc/ssl/certs/ca-certificates.crt \
#                --secret id=pip_conf,src=pip.conf -t occrisk .
#
# The dependencies come from constraints.txt (every runtime package pinned with its
# hashes) before any source is copied, so a source edit rebuilds only the last layers.
# `make image-test` builds and runs this image for real (.ci/image-test).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    LANG=C.UTF-8 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_INPUT=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin

# The virtual environment is root's: the service (uid 10001) can read it, not change it.
RUN python -m venv "$VIRTUAL_ENV"

WORKDIR /app

# 1. Dependencies only (this layer changes only with constraints.txt). pip's CA and
#    configuration are build secrets: mounted for this one step, gone after it. The
#    wheels are fetched into a build cache (kept between builds, never in the image;
#    a folder rather than pip's HTTP cache, which proxies that drop caching headers
#    defeat) unless all are there already, and installed from it, hashes checked.
COPY constraints.txt ./
RUN --mount=type=secret,id=pip_ca,required=false \
    --mount=type=secret,id=pip_conf,required=false \
    --mount=type=cache,target=/var/cache/occrisk-wheels,sharing=locked \
    set -eu; \
    if [ -s /run/secrets/pip_conf ]; then export PIP_CONFIG_FILE=/run/secrets/pip_conf; fi; \
    if [ -s /run/secrets/pip_ca ]; then \
        bundle="$(mktemp)"; \
        cat "$(python -c 'import pip._vendor.certifi as c; print(c.where())')" \
            /run/secrets/pip_ca > "$bundle"; \
        export PIP_CERT="$bundle"; \
    fi; \
    wheels=/var/cache/occrisk-wheels; \
    install() { pip install --require-hashes --only-binary=:all: --no-index \
                    --find-links "$wheels" -r constraints.txt "$@"; }; \
    if ! install --quiet 2>/dev/null; then \
        pip download --quiet --require-hashes --only-binary=:all: --no-deps -d "$wheels" \
            -r constraints.txt; \
        install; \
    fi; \
    rm -f "${bundle:-}"

# 2. The two packages, without their dependencies and without the network. `pip check`
#    fails the build when constraints.txt no longer covers what pyproject.toml asks for.
COPY pyproject.toml ./
COPY client/ client/
COPY service/ service/
RUN set -eu; \
    pip install --no-deps --no-build-isolation --no-index ./client .; \
    if ! pip check; then echo "constraints.txt is stale: run .ci/image-test --lock" >&2; exit 1; fi; \
    rm -rf build client/build ./*.egg-info client/*.egg-info service/*.egg-info

ARG BASE_IMAGE
ARG VERSION=0.1.0
ARG REVISION=unknown
ARG CREATED=unknown
LABEL org.opencontainers.image.title="occrisk" \
      org.opencontainers.image.description="Collision-risk service for robot motion planners" \
      org.opencontainers.image.version="${VERSION}" \
      org.opencontainers.image.revision="${REVISION}" \
      org.opencontainers.image.created="${CREATED}" \
      org.opencontainers.image.base.name="${BASE_IMAGE}"

USER 10001:10001
EXPOSE 8000
# uvicorn reads UVICORN_HOST and UVICORN_PORT, workers from WEB_CONCURRENCY and the
# proxies whose X-Forwarded-* headers it trusts from FORWARDED_ALLOW_IPS.
ENV UVICORN_HOST=0.0.0.0 \
    UVICORN_PORT=8000 \
    WEB_CONCURRENCY=1 \
    FORWARDED_ALLOW_IPS=127.0.0.1
STOPSIGNAL SIGTERM
# The check asks /healthz where uvicorn listens: UVICORN_HOST, where 0.0.0.0 and :: mean loopback.
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; h = os.environ.get('UVICORN_HOST', ''); h = '127.0.0.1' if h in ('', '0.0.0.0', '::') else h; h = '[%s]' % h if ':' in h else h; u.build_opener(u.ProxyHandler({})).open('http://%s:%s/healthz' % (h, os.environ.get('UVICORN_PORT', '8000')), timeout=4)"]
# On SIGTERM uvicorn stops accepting and lets running requests finish for up to 45 s:
# above the request deadline (OCCRISK_DEADLINE_S, 30 s by default). Give the container
# more than that to stop (compose.yaml: stop_grace_period 60s; docker/podman stop -t 60).
# No uvicorn access log: the service writes one JSON line per request itself. Idle
# connections stay open 75 s, longer than clients keep them (httpx: 5 s, uvicorn's own
# default), so a client never reuses a connection the server is closing.
CMD ["uvicorn", "occrisk_service.api.app:create_app", "--factory", "--no-access-log", \
     "--proxy-headers", "--timeout-graceful-shutdown", "45", "--timeout-keep-alive", "75"]
