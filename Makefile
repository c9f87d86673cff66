# sinterflow: make calibrate | test | lint | bench | paper
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
OUT ?= results

.PHONY: install install-dev engine calibrate test test-fast lint bench clean

install:
	$(PIP) install -q -e .

install-dev:
	$(PIP) install -q -e '.[dev]'

# LIGGGHTS 3.8.0 from Debian's source package with the sintering model; cached by content hash
engine:
	sinterflow engine build

# the main job: a real calibration of virgin PA12 (Exp91D) with the shipped configuration
calibrate: install engine
	sinterflow calibrate configs/pa12_virgin.yaml --output $(OUT)/pa12_virgin --resume

# every test, the engine and slow ones included (what CI runs)
test: install-dev engine
	$(PYTHON) -m pytest -q

# the tests that need neither the engine nor much time
test-fast:
	$(PYTHON) -m pytest -q -m "not engine and not slow"

lint:
	$(PYTHON) -m ruff check sinterflow tests

bench: install engine
	$(PYTHON) -m sinterflow.bench

clean:
	rm -rf $(OUT) .pytest_cache
