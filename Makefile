# auvplan: `make serve` sets up and starts the service, `make test` sets up and runs the checks.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
AUVPLAN_HOST ?= 127.0.0.1
AUVPLAN_PORT ?= 8000
# One BLAS/OpenMP thread per process: solves run in worker processes, one per core.
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: venv serve test lint typecheck pytest docker-lint docker-test container-test audit reproduce bench bench-speed clean

# The runtime dependencies only (what `make serve` needs), then the development tools on top.
$(BIN)/.runtime: pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null || { echo "need $(PYTHON) (set PYTHON=...)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade "pip==26.3"
	$(BIN)/pip install --quiet -c constraints.txt -e .
	touch $@

$(BIN)/.installed: $(BIN)/.runtime
	$(BIN)/pip install --quiet -c constraints.txt -e ".[dev]"
	touch $@

venv: $(BIN)/.installed

serve: $(BIN)/.runtime
	$(BIN)/uvicorn service.main:app --host $(AUVPLAN_HOST) --port $(AUVPLAN_PORT)

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: venv
	$(BIN)/mypy

docker-lint: venv
	$(BIN)/hadolint Dockerfile scripts/containers/proxy/Dockerfile scripts/containers/postgres/Dockerfile

# The generator of the generated-client test, in a venv of its own (it pins an older httpx)
CLIENT_BIN := .venv-client/bin
$(CLIENT_BIN)/.installed: tests/tools/openapi-client-requirements.txt
	$(PYTHON) -m venv .venv-client
	$(CLIENT_BIN)/pip install --quiet -r tests/tools/openapi-client-requirements.txt
	touch $@

pytest: venv $(CLIENT_BIN)/.installed
	$(BIN)/pytest

test: lint typecheck docker-lint pytest

# The benchmark (a script, not a test): its own venv with the peers (rockit) on top of the
# project; `make bench BENCH_ARGS=--quick` for a short run. Writes bench/results.json.
BENCH_BIN := bench/.venv/bin
$(BENCH_BIN)/.installed: pyproject.toml constraints.txt bench/requirements.txt
	$(PYTHON) -m venv bench/.venv
	$(BENCH_BIN)/pip install --quiet --upgrade "pip==26.3"
	$(BENCH_BIN)/pip install --quiet -c constraints.txt -e . -r bench/requirements.txt
	touch $@

bench: venv $(BENCH_BIN)/.installed
	$(BENCH_BIN)/python bench/run.py $(BENCH_ARGS)

# The speed of a request over HTTP against its baselines (bench/speed.py; the project's venv)
bench-speed: venv
	$(BIN)/python bench/speed.py $(BENCH_ARGS)

# The integration suite against the service in containers (docker-compose.yml: the API, a Dask
# scheduler and a Dask worker), torn down afterwards also on failure. container-test: podman
# (installed with apt-get where missing; the base image built locally where no registry serves
# it). docker-test: docker compose v2, docker-compose v1 or podman-compose, whichever works.
container-test: venv $(CLIENT_BIN)/.installed
	bash scripts/containers/test.sh podman

docker-test: venv $(CLIENT_BIN)/.installed
	bash scripts/containers/test.sh auto

# Known vulnerabilities in the pinned dependencies (needs PyPI's JSON API or OSV reachable)
audit: venv
	$(BIN)/pip-audit -r constraints.txt --no-deps --disable-pip --progress-spinner off

# Plans the paper's cases and rewrites docs/paper-reproduction.md and docs/img/*.png
reproduce: venv
	$(BIN)/python scripts/reproduce_paper.py

clean:
	rm -rf $(VENV) .venv-client .pytest_cache .mypy_cache .ruff_cache
