# Every target creates the virtual environment from pyproject.toml when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
BASE_STAMP := $(VENV)/.installed-base
STAMP := $(VENV)/.installed

.PHONY: venv warm pyc test test-soak test-envelope demo lint typecheck bench clean

# Byte-compile the project's modules into their __pycache__ (gitignored): with
# PYTHONDONTWRITEBYTECODE set, as on these machines, every process would compile them from
# source again, about 0.2-0.3 s of each FC, plant and tool start. Up to date, it takes 0.1 s.
PYC := $(BIN)/python -m compileall -q common fc sim_plant groundstation missions tests bench fuzz

# The project and its run-time dependencies, then every numba kernel compiled and cached: what
# `make demo` needs, and no more, so that a fresh clone flies it soon.
$(BASE_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip >/dev/null
	$(BIN)/python -m pip install -e .
	$(PYC)
	$(BIN)/python -c "import matplotlib.font_manager"  # its font list, built once (fc-list)
	$(BIN)/python -m groundstation.warm
	touch $(BASE_STAMP)

# The test and cluster extras on top.
$(STAMP): $(BASE_STAMP)
	$(BIN)/python -m pip install -e '.[test,cluster]'
	touch $(STAMP)

venv: $(STAMP)

# Compile the numba kernels again, from scratch (the install does it once). An edit to a
# kernel's own file recompiles it on use, but numba's cache checks only that file: a kernel
# whose callee's file changed keeps the old callee until its cache is cleared, as here.
warm: $(BASE_STAMP)
	$(PYC)
	find common fc sim_plant groundstation missions tests bench fuzz -name '*.nbi' -delete \
		-o -name '*.nbc' -delete
	$(BIN)/python -m groundstation.warm

pyc: $(BASE_STAMP)
	$(PYC)

# Three pytest-xdist workers on two cores: most process tests wait on a lockstep partner or the
# wall clock, so three keep both cores busy; worksteal evens out the long tail.
# TEST_WORKERS=0 runs the suite in one process.
TEST_WORKERS ?= 3

test: $(STAMP)
	$(PYC)
	$(BIN)/python -m pytest -q -m "not envelope and not soak" -n $(TEST_WORKERS) --dist worksteal \
		--durations=10

# The three-minute soak in real time: its own step in CI (.ci/run), with its own budget.
test-soak: $(STAMP)
	$(PYC)
	$(BIN)/python -m pytest -q -m soak --durations=3

test-envelope: $(STAMP)
	$(PYC)
	$(BIN)/python -m pytest -q -m envelope

demo: $(BASE_STAMP)
	$(PYC)
	$(BIN)/python -m groundstation.sitl.demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m pip install -e '.[bench]'
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) build *.egg-info
