# The two set-up commands: `make run` (install, then start the dashboard) and `make test`
# (install, then run the whole suite). Both create .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PORT ?= 8501
# The dashboard listens on loopback only; ADDRESS=0.0.0.0 serves every interface (a team on a trusted network).
ADDRESS ?= 127.0.0.1
# TEAM=1 makes it a team dashboard (viewers read-only until they sign in) whatever the address.
TEAM ?= $(CURRIGRAPH_TEAM)
# The browser tests drive Debian's chromium: playwright cannot download a browser here.
CHROMIUM := /usr/bin/chromium
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: run test check lint format bench bench-dashboard render-profile stats-bench coverage-bench fuzz-bench progress-bench savings batched-bench bench-e2e run-equivalence grid-equivalence trainer-equivalence zoo-anchor pendulum-reach suite-cpu clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: requirements.txt $(BIN)/activate
	$(BIN)/pip install --quiet -r requirements.txt
	touch $@

$(VENV)/.installed-dev: requirements-dev.txt $(VENV)/.installed
	$(BIN)/pip install --quiet -r requirements-dev.txt
	touch $@

$(CHROMIUM):
	@echo "installing Debian's chromium for the browser tests"
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get update -qq
	$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null

run: $(VENV)/.installed
	CURRIGRAPH_TEAM=$(TEAM) $(BIN)/streamlit run app.py --server.port $(PORT) --server.address $(ADDRESS)

test: $(VENV)/.installed-dev $(CHROMIUM)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=20

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

check: lint test

format: $(VENV)/.installed-dev
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.bench

bench-dashboard: $(VENV)/.installed-dev $(CHROMIUM)
	$(BIN)/python -m benchmarks.render_bench --write docs/benchmarks.md

render-profile: $(VENV)/.installed-dev $(CHROMIUM)
	$(BIN)/python -m benchmarks.render_profile --write docs/benchmarks.md

stats-bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.stats_bench

coverage-bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.coverage_bench --write docs/benchmarks.md

fuzz-bench: $(VENV)/.installed-dev
	$(BIN)/python -m benchmarks.fuzz_bench --write docs/benchmarks.md

progress-bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.progress_bench --write docs/benchmarks.md

batched-bench: $(VENV)/.installed
	$(BIN)/python -m benchmarks.batched_bench

bench-e2e: $(VENV)/.installed
	$(BIN)/python -m benchmarks.e2e_bench --write docs/benchmarks.md  # the defaults against sb3; --against batched: every stage batched

run-equivalence: $(VENV)/.installed
	$(BIN)/python -m benchmarks.run_equivalence --write docs/benchmarks.md

grid-equivalence: $(VENV)/.installed
	$(BIN)/python -m benchmarks.grid_equivalence

trainer-equivalence: $(VENV)/.installed
	$(BIN)/python -m benchmarks.trainer_equivalence --write docs/benchmarks.md

zoo-anchor: $(VENV)/.installed
	$(BIN)/python -m benchmarks.zoo_anchor --write docs/benchmarks.md

pendulum-reach: $(VENV)/.installed
	$(BIN)/python -m benchmarks.pendulum_reach --write docs/benchmarks.md

savings: $(VENV)/.installed
	$(BIN)/python -m benchmarks.savings

suite-cpu: $(VENV)/.installed-dev $(CHROMIUM)
	$(BIN)/python -m benchmarks.suite_cpu

clean:
	rm -rf $(VENV) .pytest_cache test-output
