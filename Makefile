# One venv for everything; `setup` is idempotent and shared by every other target.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo scripted-demo test lint bench clean

$(STAMP): setup.py
	@if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  if ! ldconfig -p | grep -q 'libEGL_mesa.so.0' || ! ldconfig -p | grep -q 'libOSMesa.so'; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null; \
	  fi; \
	fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first and pinned: 2.13.0 is the local CPU build (another version pulls a multi-GB CUDA build).
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

# The main job: collect -> fusion -> SAC (+ baselines) -> evaluate -> outputs/quick/report.md (~1 h on 2 cores, resumable).
demo: setup
	$(BIN)/robosuite-peg pipeline --preset quick --out outputs/quick

scripted-demo: setup
	$(BIN)/python examples/scripted_demo.py --episodes 3 --out outputs/demo

test: setup
	$(BIN)/python -m pytest -q tests

lint: setup
	$(BIN)/ruff check robosuite_peg tests examples benchmarks

bench: setup
	$(BIN)/python benchmarks/env_speed.py
	$(BIN)/python benchmarks/controller_speed.py
	$(BIN)/python benchmarks/collect_speed.py
	$(BIN)/python benchmarks/fusion_speed.py

clean:
	rm -rf $(VENV) outputs
