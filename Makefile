# occrisk: `make run` serves the API, `make test` runs lint, types and the whole suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
HOST ?= 127.0.0.1
PORT ?= 8000

.PHONY: run test lint typecheck pytest bench clean image-test

$(STAMP): pyproject.toml client/pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e './client[ros,plot]' -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/occrisk serve --host $(HOST) --port $(PORT)

lint: $(STAMP)
	$(BIN)/ruff check service client tests bench examples
	$(BIN)/ruff format --check service client tests bench examples

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest -n 2 -q

test: lint typecheck pytest

# Build the Docker image with podman and test it in real containers (as root; .ci/image-test).
image-test:
	bash .ci/image-test

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
