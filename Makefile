# SwarmScan — the two commands a newcomer needs:
#   make demo   plan, fly, reconstruct, evaluate and report on the embedded simulator
#   make test   lint and run the test suite
# Both install what they need first: Debian packages for headless rendering, a virtualenv, the packages.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DEB_PACKAGES := libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri
DEMO_OUT ?= runs/demo
DEMO_SCENARIO ?= small

.PHONY: setup system-deps demo test lint bench clean

system-deps:
	@missing=""; for p in $(DEB_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  SUDO=""; [ "$$(id -u)" = 0 ] || SUDO=sudo; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/pip install -q -c constraints.txt -e '.[all]'
	touch $@

setup: system-deps $(VENV)/.installed

demo: setup
	$(BIN)/swarmscan demo --scenario $(DEMO_SCENARIO) --out $(DEMO_OUT)

lint: setup
	$(BIN)/ruff check src tests bench

test: setup
	$(BIN)/ruff check src tests bench
	$(BIN)/python -m pytest -q

# benches that work on a flight or a recording you name (see each one's docstring): not run by `make bench`
BENCH_ON_INPUT := bench/bench_after_flight.py bench/bench_consensus_offsets.py bench/bench_corrections.py \
	bench/bench_error_by_segment.py \
	bench/bench_localizer_replay.py
# benches that fly many flights into a folder you name (hours): not run by `make bench` either
BENCH_LONG := bench/bench_seeds.py

bench: setup
	@for b in bench/bench_*.py; do \
	  case " $(BENCH_ON_INPUT) " in *" $$b "*) echo "== $$b: needs a run folder or recording, skipped"; continue;; esac; \
	  case " $(BENCH_LONG) " in *" $$b "*) echo "== $$b: flies many flights into --out, skipped"; continue;; esac; \
	  echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis build src/*.egg-info
