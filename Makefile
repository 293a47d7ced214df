# gaitfit — set-up, demo, tests and benchmarks in a local .venv
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev
BYTECODE := $(VENV)/.bytecode
PYTEST_WORKERS ?= 2

.PHONY: install demo test lint bench clean

$(BIN)/python:
	@command -v $(PY) >/dev/null 2>&1 || { echo "need $(PY) on PATH (or make PY=python3)"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

# dev includes the detector (gaitfit[detect]). mediapipe pulls opencv-contrib-python, a GUI build
# (needs libGL) that overwrites the cv2/ files of opencv-python-headless: put the headless ones back.
$(DEVSTAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,detect]"
	$(BIN)/python -m pip install --quiet --force-reinstall --no-deps \
		"opencv-python-headless==$$($(BIN)/python -c 'import importlib.metadata as m; print(m.version("opencv-python-headless"))')"
	touch $@

# The package's bytecode, written ahead: an editable install leaves it to the first import, and
# where PYTHONDONTWRITEBYTECODE is set (as in many containers) every process compiled all ~110
# modules again (0.3–0.45 s a run). Stale files are rewritten whenever a source changes.
$(BYTECODE): $(STAMP) $(shell find gaitfit -name '*.py')
	$(BIN)/python -m compileall -q gaitfit
	touch $@

install: $(STAMP) $(BYTECODE)

demo: $(STAMP) $(BYTECODE)
	$(BIN)/gaitfit demo --out demo-results --force

test: $(DEVSTAMP)
	$(BIN)/python -m ruff check gaitfit tests bench tools
	$(BIN)/python -m mypy gaitfit
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile --durations=15

lint: $(DEVSTAMP)
	$(BIN)/python -m ruff check gaitfit tests bench tools

bench: $(STAMP) $(BYTECODE)
	$(BIN)/python bench/bench_keypoint_fit.py
	$(BIN)/python bench/bench_pose2sim_accuracy.py
	$(BIN)/python bench/bench_render.py
	$(BIN)/python bench/bench_synth.py
	$(BIN)/python bench/bench_segmentation.py
	$(BIN)/python bench/bench_search_rays.py
	$(BIN)/python bench/bench_analyze.py bench-analyze
	$(BIN)/python bench/bench_motion.py bench-motion
	$(BIN)/python bench/bench_outcomes.py bench-outcomes
	$(BIN)/python bench/bench_init.py bench-init
	$(BIN)/python bench/bench_calibration.py bench-calibration
	$(BIN)/python bench/bench_calibration_boards.py
	$(BIN)/python bench/bench_fuzz.py bench-fuzz
	$(BIN)/python bench/bench_rigs.py bench-rigs
	$(BIN)/python bench/bench_real_video.py bench-real-video
	$(BIN)/python bench/bench_batch.py bench-batch
	$(BIN)/python bench/bench_speed.py bench-speed --profile

clean:
	rm -rf $(VENV) demo-results bench-analyze bench-motion bench-outcomes bench-init bench-calibration bench-fuzz bench-rigs bench-real-video bench-batch bench-speed .pytest_cache .mypy_cache
