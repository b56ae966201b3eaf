# Every target creates .venv/ on first use and installs into it exactly what requirements.lock
# pins (hashes checked, the toolchain included): uv first, by pip, with its pin from the lock; uv
# then makes the environment the lock's, flexhil itself editable. The dependencies' .pyc files
# are made once (target compiled), on every core, their own test suites left out.
VENV   := .venv
PY     := $(VENV)/bin/python
UV     := $(VENV)/bin/uv
HIL    := $(VENV)/bin/hil
STAMP  := $(VENV)/.installed-stamp
PYC    := $(VENV)/.bytecode-stamp
LOCK   := requirements.lock
LOCKED := --generate-hashes --allow-unsafe --strip-extras --all-build-deps --no-emit-index-url \
          --no-emit-find-links --extra test --extra compile --extra lock --extra install

.PHONY: setup compiled run test test-fast test-hil lint bench docs lock canary clean

$(STAMP): pyproject.toml $(LOCK)
	python3 -m venv $(VENV)
	awk '/^uv==/ {on = 1} on {print} on && !/\\$$/ {exit}' $(LOCK) > $(VENV)/uv-pin.txt
	$(PY) -m pip install -q --no-compile --require-hashes --no-deps -r $(VENV)/uv-pin.txt
	$(UV) pip sync -q --require-hashes --python $(PY) $(LOCK)
	rm -f $(PYC)
	$(UV) pip install -q --no-deps --no-build-isolation --python $(PY) -e .
	$(UV) pip check -q --python $(PY)
	touch $(STAMP)

## requirements.lock anew from pyproject.toml's ranges, at the newest versions they allow
## (then commit it with the change to pyproject.toml that needed it)
lock:
	test -x $(VENV)/bin/pip-compile || $(MAKE) $(STAMP)
	$(VENV)/bin/pip-compile -q --upgrade $(LOCKED) -o $(LOCK) pyproject.toml

## the per-tick modules compiled (protocol.compiled); a no-op while the build matches the source,
## and the pure-Python modules run if it cannot be made. The dependencies' .pyc files are made
## meanwhile, once (the build's first half runs on one core), then the project's own (an editable
## install has none, and a host with PYTHONDONTWRITEBYTECODE never writes them)
PACKAGES := controller emulator protocol rig tests benchmarks
PURELIB   = $$($(PY) -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
compiled: $(STAMP)
	test -f $(PYC) || { $(PY) -m compileall -q -j 0 -x '/tests?/' $(PURELIB) > /dev/null; \
	                    touch $(PYC); } & \
	$(PY) -m protocol.compiled; wait
	$(PY) -m compileall -q -j 0 $(PACKAGES)

setup: $(STAMP) compiled

## main job: a HIL run of the default scenario, writing runs/paper-nominal-<time>/report.html
run: $(STAMP) compiled
	$(HIL) run paper-nominal

## the whole test suite (what CI runs): ruff, the tests that do not measure real time on both
## cores (pytest-xdist; the tests that start a rig one at a time), then the real-time and HIL
## regression tests with the machine to themselves; -rR names every rerun, --durations the
## slowest tests (where the time goes)
PARALLEL := -m "not hil and not realtime" -n 2 --dist loadgroup
SLOWEST  := --durations=12
test: $(STAMP) compiled
	$(PY) -m ruff check .
	$(PY) -m pytest -q -rR $(SLOWEST) $(PARALLEL)
	$(PY) -m pytest -q -rR $(SLOWEST) -m "hil or realtime"

## everything but the HIL regression scenarios
test-fast: $(STAMP) compiled
	$(PY) -m ruff check .
	$(PY) -m pytest -q -rR $(PARALLEL)
	$(PY) -m pytest -q -rR -m "realtime and not hil"

## the HIL regression suite alone: every scenario over the real bus and link in real time
test-hil: $(STAMP) compiled
	$(PY) -m pytest -q -rR -m hil

lint: $(STAMP)
	$(PY) -m ruff check .

## docs/scenarios.md and the generated parts of docs/controller-under-test.md, from the code
docs: $(STAMP)
	$(PY) -m rig.docs

bench: $(STAMP) compiled
	$(HIL) bench clock
	$(HIL) bench flood
	$(PY) benchmarks/estimators.py
	$(PY) benchmarks/link.py
	$(PY) benchmarks/sil_speed.py

## the newest versions the ranges allow, in a throwaway venv (the lock untouched): what differs
## from the lock, the compiled self-check, the SIL scenarios (~4 min; before `make lock`)
canary:
	bash .ci/canary

clean:
	rm -rf $(VENV) runs .compiled
