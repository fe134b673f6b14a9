# trackfuse: `make demo` and `make test` each set up .venv first (once), then run.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
WHEELS := $(wildcard /opt/wheels)
PIP_FLAGS := -c constraints.txt $(if $(WHEELS),--find-links $(WHEELS),)

.PHONY: install demo test test-slow bench bench-peers lint format clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip setuptools wheel
	$(BIN)/pip install -q $(PIP_FLAGS) torch==2.13.0
	$(BIN)/pip install -q $(PIP_FLAGS) -e '.[dev,cluster]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/trackfuse demo --out runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --out runs/bench
	$(BIN)/python -m benchmarks.memory --minutes 30 --out runs/bench
	$(BIN)/python -m benchmarks.sim_stats > runs/bench/sim_stats.json
	$(BIN)/python -m benchmarks.phone_paths --minutes 30 --out runs/bench

# The peer trackers (roboflow trackers 2.6.1) live in their own venv: they pull GUI OpenCV.
bench-peers:
	bash benchmarks/setup_peers.sh

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) runs build *.egg-info
