# sinterflow: make calibrate | test | lint | bench | paper
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
OUT ?= results

.PHONY: install install-dev engine engine-serial mpi-packages render-packages calibrate test test-fast lint bench clean

install:
	$(PIP) install -q -e .

install-dev:
	$(PIP) install -q -e '.[dev]'

# LIGGGHTS 3.8.0 from Debian's source package with the sintering model, serial and OpenMPI binaries;
# each cached by content hash.  OpenMPI (Debian's libopenmpi-dev, openmpi-bin) is installed where missing.
MPI_PACKAGES = libopenmpi-dev openmpi-bin
engine: engine-serial mpi-packages
	sinterflow engine build --mpi

# the serial binary alone (all that pair runs and calibrations use)
engine-serial:
	sinterflow engine build

mpi-packages:
	@if ! command -v mpicxx >/dev/null || ! command -v mpirun >/dev/null; then \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	        apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(MPI_PACKAGES); \
	    else \
	        echo "OpenMPI is missing: install $(MPI_PACKAGES) (e.g. sudo apt-get install $(MPI_PACKAGES))" >&2; exit 1; \
	    fi; \
	fi

# a software Vulkan driver for OVITO's headless rendering (the [render] extra), where no Vulkan driver is installed
RENDER_PACKAGES = libvulkan1 mesa-vulkan-drivers
render-packages:
	@if ! ldconfig -p | grep -q 'libvulkan\.so\.1' || ! ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1; then \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	        apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $(RENDER_PACKAGES); \
	    else \
	        echo "Vulkan is missing: install $(RENDER_PACKAGES) (e.g. sudo apt-get install $(RENDER_PACKAGES))" >&2; exit 1; \
	    fi; \
	fi

# the main job: a real calibration of virgin PA12 (Exp91D) with the shipped configuration
calibrate: install engine-serial
	sinterflow calibrate configs/pa12_virgin.yaml --output $(OUT)/pa12_virgin --resume

# every test, the engine and slow ones included (what CI runs)
test: install-dev engine render-packages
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

# ---------------------------------------------------------------------------------------------------------------
# make paper: the paper's results end to end, as small file targets (make -j2 paper runs two at a time).
# Re-running with nothing changed does nothing; a changed config re-runs what depends on it; an interrupted
# campaign resumes (calibrations continue with --resume).  A reduced campaign for tests:
#   make paper PAPER=/tmp/p PAPER_CAL=pa12_virgin PAPER_SIM=pa12_aged2 CAL_OPTS="--num-samples 8 --max-iterations 2"
PAPER ?= results/paper
NECK_DATA ?= data/neck_growth
# the longest targets first (the aged PA12 calibrations, then the reference ones), so that make -j2 does not end
# with one long calibration on one core while the other has nothing left to do
PAPER_CAL ?= pa12_aged1 pa12_virgin ps_r30 ps_r60
PAPER_SIM ?= pa12_aged2 peek_450pf pek_hp3
PAPER_FORMULATIONS ?= reference consistent
PAPER_PREDICT ?= $(filter-out %exp91D.csv,$(wildcard $(NECK_DATA)/raw/PA12_virgin_*.csv))
CAL_JOBS ?= 1
CAL_OPTS ?=
TIMED = $(PYTHON) -m sinterflow.timing $(PAPER)/timings.csv $@ --

CAL_TARGETS := $(foreach c,$(PAPER_CAL),$(foreach f,$(PAPER_FORMULATIONS),$(PAPER)/cal/$(c)-$(f)/calibration.json))
SIM_TARGETS := $(foreach c,$(PAPER_SIM),$(PAPER)/sim/$(c)/summary.json)
# the paper's own Table 4/5 parameters in this engine, beside each calibration
SIMPAPER_TARGETS := $(foreach c,$(PAPER_CAL),$(PAPER)/sim/$(c)-paper/summary.json)
FRENKEL_TARGETS := $(foreach c,$(PAPER_CAL),$(PAPER)/frenkel/$(c).json)
PREDICT_TARGETS := $(if $(filter pa12_virgin,$(PAPER_CAL)),$(foreach f,$(PAPER_FORMULATIONS),$(PAPER)/predict/pa12_virgin-$(f)/prediction.json))

.PHONY: paper paper-clean
paper: $(PAPER)/report.md
	@echo "[paper] report: $(PAPER)/report.md"

define CAL_RULE
$(PAPER)/cal/$(1)-$(2)/calibration.json: configs/$(1).yaml data/materials.yaml
	$$(TIMED) sinterflow calibrate $$< --output $$(@D) --formulation $(2) --jobs $(CAL_JOBS) --quiet --resume --restart-if-changed $(CAL_OPTS)
endef
$(foreach c,$(PAPER_CAL),$(foreach f,$(PAPER_FORMULATIONS),$(eval $(call CAL_RULE,$(c),$(f)))))

$(PAPER)/sim/%/summary.json: configs/%.yaml data/materials.yaml
	$(TIMED) sinterflow simulate $< --output $(@D)

$(PAPER)/sim/%-paper/summary.json: configs/%.yaml data/materials.yaml
	$(TIMED) sinterflow simulate $< --output $(@D) --formulation reference

$(PAPER)/frenkel/%.json: configs/%.yaml
	$(TIMED) sinterflow fit-frenkel --config $< --method both --output $@

$(PAPER)/predict/pa12_virgin-%/prediction.json: $(PAPER)/cal/pa12_virgin-%/calibration.json
	$(TIMED) sinterflow predict $(<D) $(PAPER_PREDICT) --output $(@D) --jobs $(CAL_JOBS)

$(PAPER)/report.md: $(CAL_TARGETS) $(SIM_TARGETS) $(SIMPAPER_TARGETS) $(FRENKEL_TARGETS) $(PREDICT_TARGETS)
	$(TIMED) sinterflow report $(PAPER)

paper-clean:
	rm -rf $(PAPER)
