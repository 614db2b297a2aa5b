# armcal: `make demo` runs a full automated calibration on the simulated cell,
# `make test` the whole test suite, `make lint` ruff and mypy. All create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint lock test-interop test-interop-ur test-interop-ur-official test-v4l2 bench bench-mrcal venv clean

venv: $(STAMP)

# The venv installs exactly the versions in constraints.txt (the lock), tools and the build
# backend included: pip and setuptools first, then armcal without build isolation, so the
# setuptools that builds it is the locked one too. pyproject.toml keeps open ranges for users.
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -c constraints.txt pip setuptools
	$(BIN)/pip install --quiet --disable-pip-version-check -c constraints.txt --no-build-isolation -e '.[test]'
	touch $(STAMP)

# Refresh the lock on purpose: resolve pyproject.toml's ranges afresh in a scratch venv and
# write every installed version to constraints.txt. Commit the result with a reason.
LOCK_VENV := .cache/lock-venv
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install --quiet --disable-pip-version-check --upgrade pip setuptools
	$(LOCK_VENV)/bin/pip install --quiet --disable-pip-version-check --no-build-isolation '.[test]'
	{ echo "# The lock: exact versions \`make venv\` installs (refresh with \`make lock\`, docs/development.md)."; \
	  echo "# Made by $$($(LOCK_VENV)/bin/python --version) on $$(date -u +%Y-%m-%d)."; \
	  $(LOCK_VENV)/bin/pip freeze --all --exclude armcal | LC_ALL=C sort -f; } > constraints.txt
	rm -rf $(LOCK_VENV)

demo: $(STAMP)
	$(BIN)/armcal run --cell cell_config/cells/sim-edv6007.yaml --session sessions/demo-$$(date +%Y%m%d-%H%M%S) --yes

# The whole suite on TEST_WORKERS xdist workers (docs/development.md, "Tests"). --dist loadgroup:
# the tests that share one recorded run (marked xdist_group) go to one worker, which records
# it once. `.venv/bin/python -m pytest -q` runs the same tests in one process.
TEST_WORKERS ?= 2
# Bytecode (and pytest's rewritten test modules) cached under .cache/pycache, also where the
# environment sets PYTHONDONTWRITEBYTECODE, as the development machine does: otherwise every
# worker's collection and every test's child process (`armcal run` in a subprocess) compiles
# every module again (docs/development.md, "Tests").
TEST_PYCACHE := $(CURDIR)/.cache/pycache
# The tests' temporary folders on a RAM disk (/dev/shm) when it has 2 GB free (the suite writes
# about 400 MB), one folder per user and checkout, removed after a run that passed (kept for a
# look after one that failed): the recorded sessions fsync every move and frame, which a test
# can never check (no power is lost) and which cost a disk seconds of wall time per run.
# Elsewhere pytest's default (the system's temporary folder).
TEST_BASETEMP := $(shell d=/dev/shm; [ -d $$d ] && [ "$$(df -Pk $$d | awk 'NR==2 {print $$4}')" -gt 2097152 ] 2>/dev/null && echo "$$d/armcal-test-$$(id -u)-$$(printf %s '$(CURDIR)' | cksum | cut -d' ' -f1)")

test: $(STAMP)
	PYTHONDONTWRITEBYTECODE= PYTHONPYCACHEPREFIX=$(TEST_PYCACHE) $(BIN)/python -m pytest -q -n $(TEST_WORKERS) \
	  --dist loadgroup $(if $(TEST_BASETEMP),--basetemp=$(TEST_BASETEMP)) $(if $(TEST_BASETEMP),&& rm -rf '$(TEST_BASETEMP)')

# ruff (lint + import order) over the packages, the tests and the benchmarks, and mypy (types)
# over the packages; settings in pyproject.toml. mypy needs the installed module names (armcal.drivers, ...), which the editable install
# provides only through an import hook mypy cannot follow: it checks a tree of symlinks
# .cache/lint/armcal/<package> -> <package> instead. Both run; the target fails if either does.
LINT_PATHS := calibration drivers tools cell_config
RUFF_PATHS := $(LINT_PATHS) tests benchmarks
LINT_TREE  := .cache/lint

lint: $(STAMP)
	@rm -rf $(LINT_TREE) && mkdir -p $(LINT_TREE)/armcal
	@for d in $(LINT_PATHS); do ln -s ../../../$$d $(LINT_TREE)/armcal/$$d; done
	@status=0; \
	echo "== ruff check $(RUFF_PATHS)"; \
	$(BIN)/ruff check $(RUFF_PATHS) || status=1; \
	echo "== mypy $(foreach d,$(LINT_PATHS),armcal.$(d)) (the folders $(LINT_PATHS); paths below are armcal/<folder>/...)"; \
	(cd $(LINT_TREE) && ../../$(BIN)/mypy --config-file ../../pyproject.toml $(foreach d,$(LINT_PATHS),-p armcal.$(d))) || status=1; \
	exit $$status

# Third-party clients against the simulators: mbpoll (Debian package `mbpoll`) on the Modbus
# one, ur-rtde (PyPI, a compiled wheel; test-only, so installed here at its pinned version and
# kept out of pyproject.toml and the lock) on the simulated UR. test-interop-ur runs the UR part alone.
UR_RTDE := ur-rtde==1.6.5

test-interop: $(STAMP)
	$(BIN)/pip install --quiet --disable-pip-version-check -c constraints.txt '$(UR_RTDE)'
	$(BIN)/python -m pytest -q -m 'interop or interop_ur'

test-interop-ur: $(STAMP)
	$(BIN)/pip install --quiet --disable-pip-version-check -c constraints.txt '$(UR_RTDE)'
	$(BIN)/python -m pytest -q -m interop_ur

# UR's own RTDE client is on no registry: ARMCAL_UR_RTDE_CLIENT names a checkout (docs/ur.md).
# Refused in one line without it, so the target never passes by skipping its tests.
test-interop-ur-official: $(STAMP)
	@test -f "$(ARMCAL_UR_RTDE_CLIENT)/rtde/rtde.py" || { echo "make test-interop-ur-official: ARMCAL_UR_RTDE_CLIENT='$(ARMCAL_UR_RTDE_CLIENT)' does not name a checkout of UR's RTDE_Python_Client_Library (expected rtde/rtde.py in it; docs/ur.md)" >&2; exit 2; }
	$(BIN)/python -m pytest -q -m interop_ur_official

# Boots a stock Debian kernel with the vivid virtual camera under qemu and runs the v4l2
# backend's tests inside it. Needs qemu-system-x86, busybox-static, kmod, v4l-utils and xz-utils
# (docs/v4l2-vm.md); tools/v4l2vm/setup.sh downloads and unpacks the kernel package itself.
test-v4l2: $(STAMP)
	bash tools/v4l2vm/run.sh

# The mrcal comparison needs the system python's python3-mrcal: its own target, bench-mrcal.
MRCAL_BENCH := benchmarks/mrcal_peer.py benchmarks/mrcal_side.py

bench: $(STAMP)
	@for b in $(filter-out $(MRCAL_BENCH),$(wildcard benchmarks/*.py)); do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# armcal's joint estimate vs mrcal (Debian's python3-mrcal under /usr/bin/python3, benchmark-only)
# on the same detected corners of truth-known renders (docs/benchmarks.md, "Against mrcal").
bench-mrcal: $(STAMP)
	$(BIN)/python benchmarks/mrcal_peer.py --camera-only

clean:
	rm -rf $(VENV) .venv-bench build *.egg-info $(LINT_TREE)

# armcal vs FIGAROH on the same synthetic data (docs/identification-benchmarks.md). FIGAROH and
# Pinocchio are benchmark-only: they live in their own venv, never in armcal's runtime.
BENCH_VENV  := .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.installed
.PHONY: bench-peers

$(BENCH_STAMP): pyproject.toml
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/pip install --quiet --upgrade pip "setuptools>=69"
	$(BENCH_VENV)/bin/pip install --quiet -e . "figaroh==1.0.2" "pin==4.1.0"
	$(BENCH_VENV)/bin/python -c "import pinocchio, figaroh.calibration.base_calibration"
	touch $(BENCH_STAMP)

bench-peers: $(BENCH_STAMP)
	$(BENCH_VENV)/bin/python benchmarks/figaroh_peer.py
	$(BENCH_VENV)/bin/python benchmarks/real_datasets.py
