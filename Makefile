# carfuse: the two commands of the README, and a few more for developers.
#
#   make reproduce   run the whole default pipeline into results/ (+ the report)
#   make test        lint + unit/integration tests + the CI regression check (all
#                    tests, slow ones included: what CI runs)
#   make test-fast   the tests not marked slow, for the edit loop (no lint)
#
# Both first create (or reuse) the virtual environment .venv/ from the pinned
# requirements.lock, so a fresh machine needs only Python >= 3.11, pip and make.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.carfuse-installed
CORES  ?= 2
export OPENBLAS_NUM_THREADS := 1
export MPLBACKEND := Agg
# numba caches compiled kernels beside the sources; keep them out of the tree.
export NUMBA_CACHE_DIR := $(CURDIR)/.venv/numba-cache

# pytest workers (pytest-xdist). --dist loadfile keeps a test file on one worker, so
# its module-scoped fixtures (a small pipeline run, a simulated bag) are built once.
PYTEST_WORKERS ?= $(CORES)
PYTEST := $(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile

.PHONY: venv reproduce report test test-fast lint unit regression regression-accept bench bench-summary lock clean test-cluster

venv: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "carfuse needs Python >= 3.11, found " + sys.version.split()[0]'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip>=23"
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-build-isolation --no-deps -e .
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/snakemake --cores $(CORES) --profile workflow/profiles/default
	@$(MAKE) --no-print-directory results/report.html

# The report is rebuilt only when the run produced something new (so a second
# `make reproduce` does nothing), then checked: every figure embedded and non-blank.
# A report that fails its check is removed, so the next `make reproduce` builds it again.
results/report.html: results/metrics.json
	$(BIN)/snakemake --cores 1 --profile workflow/profiles/default --report results/report.html
	$(BIN)/python workflow/scripts/check_report.py results/report.html --expect-dir results/figures --expect-dir results/tables \
	  || { rm -f results/report.html; exit 1; }

lint: $(STAMP)
	$(BIN)/ruff check src tests workflow benchmarks
	$(BIN)/ruff format --check src tests workflow benchmarks
	$(BIN)/snakefmt --check Snakefile workflow/rules
	$(BIN)/snakemake --lint --cores 1

unit: $(STAMP)
	$(PYTEST)

test: lint unit

# The edit loop: everything but the tests marked slow (statistical tests over many
# seeds, end-to-end pipeline runs); CI's `make test` runs those too.
test-fast: $(STAMP)
	$(PYTEST) -m "not slow"

# The CI configuration (config/ci.yaml) in a temp work dir against
# tests/regression/baseline_metrics.json; prints the table on failure. `make test`
# runs the same check through pytest (tests/test_regression_ci.py).
regression: $(STAMP)
	$(BIN)/python -m carfuse.regression check --cores $(CORES)

# Accept the current CI metrics as the new baseline on purpose (keeps the
# seed-derived tolerances, records the commit); see tests/regression/README.md.
regression-accept: $(STAMP)
	$(BIN)/python -m carfuse.regression accept --cores $(CORES)

# The SLURM end-to-end test (issue 10): starts a single-node SLURM with
# .ci/slurm/start.sh (root; installs Debian's packages on a fresh machine), runs a
# small Monte-Carlo campaign through workflow/profiles/slurm and locally
# (tests/cluster), then stops, by process id, what start.sh started. ~3-4 min here.
test-cluster: $(STAMP)
	@.ci/slurm/start.sh || { rc=$$?; .ci/slurm/stop.sh; \
	  echo "SLURM could not be started here (start.sh exit $$rc): cluster test not run"; exit $$rc; }
	CARFUSE_CLUSTER_TEST=1 $(BIN)/python -m pytest -q tests/cluster; \
	  rc=$$?; .ci/slurm/stop.sh; exit $$rc

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# The speed figures of issue 18 in one run, each beside its baseline (~5 min here).
bench-summary: $(STAMP)
	$(BIN)/python benchmarks/bench_summary.py

lock:
	$(BIN)/python -m pip freeze --exclude-editable | grep -v '^carfuse' > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf results/*/ results/metrics.json results/report.html .snakemake
