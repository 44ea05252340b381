# drake-mm developer entry points. Every target creates .venv when it is missing.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.drake-mm-installed
# pytest-xdist processes for the test targets (CI has 2 cores; 6.6 min there for `make test`).
WORKERS ?= 2

.PHONY: demo test test-all test-other-cpu check bench bench-sweep reliability clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	# The CPU build of torch first (pinned exactly, so pip takes the wheel on disk when present);
	# the project's range admits it, so installing the project adds nothing heavier.
	$(PY) -m pip install -q "torch==2.13.0"
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)  ## the main job: shipped policy vs the four baselines on paired scenes + recordings
	$(VENV)/bin/drake-mm evaluate --methods ours,ours-3j,pbp,mdi,mni,mnmm --episodes 100 --seed 1 \
		--workers 2 --out out/demo/evaluation
	$(VENV)/bin/drake-mm show-policy --seed 1 --html out/demo/policy.html
	$(VENV)/bin/drake-mm show-plan --method mnmm --seed 1 --html out/demo/mnmm.html
	$(VENV)/bin/drake-mm show --base-pose -0.95 0 0 --html out/demo/scene.html
	$(VENV)/bin/drake-mm compare-episode --methods ours,mnmm --seed 1 --html out/demo/compare.html

test: $(STAMP)  ## the default test suite (excludes tests marked slow), on WORKERS processes
	.ci/ensure-chromium
	$(PY) -m pytest -q -n $(WORKERS)

test-all: $(STAMP)  ## every test, slow ones included
	.ci/ensure-chromium
	$(PY) -m pytest -q -n $(WORKERS) -m ""

test-other-cpu: $(STAMP)  ## the default suite with the numerics of another x86-64 CPU (no AVX2/FMA)
	NPY_DISABLE_CPU_FEATURES=X86_V3 ATEN_CPU_CAPABILITY=default OPENBLAS_CORETYPE=Nehalem \
		GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA $(PY) -m pytest -q -p no:randomly -m "not slow and not browser"

check: $(STAMP)  ## lint, format check and type check
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check drake_mm optimization rl tests benchmarks examples
	$(VENV)/bin/mypy

bench: $(STAMP)  ## benchmarks, printed as ratios against the references
	$(PY) benchmarks/run_all.py

bench-sweep: $(STAMP)  ## sweep throughput: 1 and 2 Ray trials vs one train run
	$(PY) benchmarks/sweep_throughput.py

reliability: $(STAMP)  ## fault, fuzz and bad-input tests by group -> RELIABILITY.md
	$(PY) benchmarks/reliability.py

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
