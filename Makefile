# One venv for everything; `setup` is idempotent and shared by every other target.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo scripted-demo test test-all test-fast lint bench clean

# Re-run when the metadata (pyproject.toml: ranges, extras) or the lock (constraints.txt: exact versions) changes.
$(STAMP): pyproject.toml setup.py constraints.txt
	@if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  if ! ldconfig -p | grep -q 'libEGL_mesa.so.0' || ! ldconfig -p | grep -q 'libOSMesa.so'; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 >/dev/null; \
	  fi; \
	fi
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first and pinned: 2.13.0 is the local CPU build (another version pulls a multi-GB CUDA build).
	$(BIN)/pip install -q torch==2.13.0
	# The library's ranges, resolved to the exact versions of the lock; [ray] for --engine ray (ray==2.60.0), [onnx] for
	# export-policy, [lerobot] for export --format lerobot (pyarrow, av; LeRobot's own loader gets a venv of its own:
	# tests/test_lerobot_export.py).
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,ray,onnx,lerobot]"
	# Venvs made before the lock also hold opencv-python-headless, a second distribution writing cv2:
	# remove it, then restore robosuite's opencv-python over the files the two shared.
	@if $(BIN)/pip show -q opencv-python-headless >/dev/null 2>&1; then \
	  $(BIN)/pip uninstall -q -y opencv-python-headless && \
	  $(BIN)/pip install -q -c constraints.txt --force-reinstall --no-deps opencv-python; \
	fi
	touch $(STAMP)

setup: $(STAMP)

# The main job: collect -> fusion -> SAC (+ baselines) -> evaluate -> outputs/quick/report.md (~1 h on 2 cores, resumable).
demo: setup
	$(BIN)/robosuite-peg pipeline --preset quick --out outputs/quick

scripted-demo: setup
	$(BIN)/python examples/scripted_demo.py --episodes 3 --out outputs/demo

# What CI runs (.ci/run): every tier but the heavy one (<= 20 min on 2 idle cores).
test: setup
	$(BIN)/python -m pytest -q -m "not heavy" tests

# Everything: also the benchmark smoke runs, the Ray node-kill test and the wheel install.
test-all: setup
	$(BIN)/python -m pytest -q tests

# The quick loop (< 2 min on 2 cores): no slow tests, no Ray cluster.
test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow and not ray" tests

lint: setup
	$(BIN)/ruff check robosuite_peg tests examples benchmarks

bench: setup
	$(BIN)/python benchmarks/env_speed.py
	$(BIN)/python benchmarks/controller_speed.py
	$(BIN)/python benchmarks/collect_speed.py
	$(BIN)/python benchmarks/fusion_speed.py

clean:
	rm -rf $(VENV) outputs
