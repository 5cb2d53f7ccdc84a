# occrisk with compose:  docker compose up --build   (or podman-compose up --build)
# The service answers on http://127.0.0.1:${OCCRISK_PORT:-8000} only (loopback).
#
# API keys: a file with one key a line (blank lines and # comments ignored), handed to
# the container as the secret occrisk_api_keys and read through OCCRISK_API_KEYS_FILE.
# Its path is OCCRISK_API_KEYS_PATH (default ./secrets/api_keys, which .dockerignore
# keeps out of builds; keep it out of git too). The service runs as uid 10001, and
# compose mounts the file as it is: make it readable to that uid (chmod 644 in a
# private folder, or chown 10001). Keys may also come from the environment,
# comma-separated: OCCRISK_API_KEYS=key1,key2 docker compose up. With an empty file and
# no OCCRISK_API_KEYS the /v1 routes are open.
#
# Behind a TLS-intercepting proxy, build with the proxy's CA as a build secret (see the
# Dockerfile): uncomment the two pip_ca parts below.
services:
  occrisk:
    build:
      context: .
      args:
        BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
      # secrets: [pip_ca]
    image: ${OCCRISK_IMAGE:-occrisk:latest}
    ports:
      - "127.0.0.1:${OCCRISK_PORT:-8000}:8000"
    environment:
      OCCRISK_API_KEYS_FILE: /run/secrets/occrisk_api_keys
      OCCRISK_API_KEYS: ${OCCRISK_API_KEYS:-}
      # Limits (README, "Limits and the cost model"), each from this shell when set;
      # the values here are the service's defaults.
      OCCRISK_MAX_SAMPLES: ${OCCRISK_MAX_SAMPLES:-100000}
      OCCRISK_MAX_STEPS: ${OCCRISK_MAX_STEPS:-2000}
      OCCRISK_MAX_OBJECTS: ${OCCRISK_MAX_OBJECTS:-64}
      OCCRISK_MAX_CANDIDATES: ${OCCRISK_MAX_CANDIDATES:-256}
      OCCRISK_MAX_STATE_DIM: ${OCCRISK_MAX_STATE_DIM:-12}
      OCCRISK_MAX_LANDMARKS: ${OCCRISK_MAX_LANDMARKS:-256}
      OCCRISK_MAX_GRID_CELLS: ${OCCRISK_MAX_GRID_CELLS:-16000000}
      OCCRISK_MAX_WORK_SECONDS: ${OCCRISK_MAX_WORK_SECONDS:-10}
      OCCRISK_MAX_RESPONSE_NUMBERS: ${OCCRISK_MAX_RESPONSE_NUMBERS:-5000000}
      OCCRISK_MAX_BODY_BYTES: ${OCCRISK_MAX_BODY_BYTES:-67108864}
      OCCRISK_WORLD_CACHE_BYTES: ${OCCRISK_WORLD_CACHE_BYTES:-536870912}
      # Seconds a request may compute (then 503) and may take to send its body (408).
      # On SIGTERM the image's uvicorn lets requests in flight finish for up to 45 s:
      # keep OCCRISK_DEADLINE_S under 45 and stop_grace_period (60s) over it.
      OCCRISK_DEADLINE_S: ${OCCRISK_DEADLINE_S:-30}
      OCCRISK_BODY_TIMEOUT_S: ${OCCRISK_BODY_TIMEOUT_S:-30}
      # Origins allowed by CORS, comma-separated (none: closed).
      OCCRISK_CORS_ORIGINS: ${OCCRISK_CORS_ORIGINS:-}
      # Requests computing at once and waiting beyond them (default: the CPU count;
      # set both with WEB_CONCURRENCY > 1, as they count per worker process).
      # OCCRISK_MAX_CONCURRENT: "2"
      # OCCRISK_MAX_QUEUE: "2"
      WEB_CONCURRENCY: ${WEB_CONCURRENCY:-1}
      # Proxies whose X-Forwarded-For/-Proto are trusted: your reverse proxy's address.
      FORWARDED_ALLOW_IPS: ${FORWARDED_ALLOW_IPS:-127.0.0.1}
    secrets:
      - occrisk_api_keys
    stop_grace_period: 60s
    read_only: true
    tmpfs:
      - /tmp
    cap_drop:
      - ALL
    security_opt:
      - no-new-privileges:true
    restart: unless-stopped

secrets:
  occrisk_api_keys:
    file: ${OCCRISK_API_KEYS_PATH:-./secrets/api_keys}
  # pip_ca:
  #   file: /etc/ssl/certs/ca-certificates.crt
