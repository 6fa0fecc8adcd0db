# Two commands on a fresh machine: `make run` (set up and run the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: run test test-fast test-setup bench docs clean

# make run's install: amsipd and the viz extra (the run writes run.mcap); make test's adds the
# test extra (pinocchio, pybullet, MuJoCo, Optuna, Dask and the rest, which make run does not
# use). Python >= 3.11's own pip installs an editable pyproject project (no pip upgrade first).
# --no-compile: pip's byte-compiling of every module it installs, one after another, cost 16 s
# of the install's CPU; make run's five processes compile what they import when they first
# import it. make test's hundreds would do it again each where PYTHONDONTWRITEBYTECODE is set
# (3 s of CPU a process): its set-up byte-compiles the venv once, on every core (a module that
# does not compile, such as a package's test fixture, is left as pip leaves it)
$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --no-compile -e '.[viz]'
	touch $@

# The test extra as a requirements list (amsipd's own requirements with it, so that pip keeps them
# met) rather than `-e '.[test]'`: that would build and reinstall amsipd itself, its console script
# and its import hook, under the warm-up that runs beside this step (test-setup)
$(VENV)/.installed-test: $(VENV)/.installed
	$(PY) -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
	print('\n'.join(p['dependencies'] + p['optional-dependencies']['test']))" > $(VENV)/test-requirements.txt
	$(PY) -m pip install -q --no-compile -r $(VENV)/test-requirements.txt
	-$(PY) -m compileall -q -j 0 $(VENV)/lib > /dev/null
	touch $@

# numba's cache, built once in the set-up (the first start would otherwise compile before READY),
# again when a kernel source changes (amsipd/core/jit.py keys the cache by them) or what the
# warm-up calls does. Each warm-up compiles in two processes at once, one core each (numba
# compiles in the calling thread; amsipd/core/jit.py locks its cache saves, so processes may share
# one cache: amsipd/runtime/warm.py). make run warms the planar arm's kernels only; make test the
# DH chain's and a URDF arm's too (the general chain, docs/robots.md), which its daemons run, and
# for both the kernels that only the tools and the tests call (--tools)
KERNELS := amsipd/core/jit.py amsipd/core/kernels.py amsipd/core/chain_kernels.py amsipd/core/task_kernels.py \
	amsipd/core/linalg_kernels.py amsipd/core/index_kernels.py amsipd/core/clearance_kernels.py \
	amsipd/core/bands.py amsipd/preview/control_kernel.py \
	amsipd/runtime/shm.py amsipd/perception/extract.py amsipd/perception/geometry.py
$(VENV)/.warm-run: $(VENV)/.installed $(KERNELS) amsipd/runtime/warm.py
	$(VENV)/bin/amsipd warm-up --config config/planar4_sim.yaml
	touch $@

$(VENV)/.warm-test: $(VENV)/.installed $(VENV)/.warm-run $(KERNELS) amsipd/runtime/warm.py
	$(VENV)/bin/amsipd warm-up --tools --config config/pa10_sim.yaml
	$(VENV)/bin/amsipd warm-up --tools --config config/panda_sim.yaml
	touch $@

# make test's set-up, two things at once: the test extra's install and byte-compiling (pip, then
# compileall on both cores) beside the warm-ups, which need amsipd only
SETUP_TEST := $(VENV)/.installed-test $(VENV)/.warm-test
test-setup:
	@$(MAKE) -q $(SETUP_TEST) 2> /dev/null || \
	$(MAKE) --no-print-directory -j 2 --output-sync=target $(SETUP_TEST)

# the daemon on the simulated planar arm: the paper's whole path (50 s, 53 s with the slowing
# into its corners) in real time
run: $(VENV)/.installed $(VENV)/.warm-run
	$(VENV)/bin/amsipd run --config config/planar4_sim.yaml --duration 56 --out out/run --progress

# the whole suite (what .ci/run runs) on both cores: the timed integration tests (the daemon, the
# CAN rig: cycle timing checked) one after another on one worker, since they share the CPU their
# timing needs; the unit-level tests on the other, with the untimed daemon tests one after
# another (checked by outcomes; a daemon takes no more CPU than a unit-level test) and those that
# run no real-time loop (tests/conftest.py: the xdist groups);
# test-fast: the unit-level tests only, for the inner loop, on both cores. Both after the
# warm-up: the first daemon of a run on a cold cache compiled for a minute inside a timed test
test: test-setup
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -n 2 --dist loadgroup

test-fast: test-setup
	AMSIPD_TEST_TIER=fast $(PY) -m pytest -n 2 --dist loadgroup -m 'not slow and not integration'

# every bench's JSON report under out/bench/ (bench/README.md: which of them docs/bench/ keeps)
bench: $(VENV)/.installed-test
	$(PY) bench/bench_index.py --report out/bench/bench_index.json
	$(PY) bench/bench_vision.py --plot out/bench/vision.png --report out/bench/bench_vision.json
	$(PY) bench/bench_loop.py --minutes 10 --plot out/bench/loop_stalls_10min.png --out out/bench/bench_loop.json
	$(PY) bench/bench_camera.py --out out/bench/camera --report out/bench/bench_camera.json
	$(PY) bench/bench_can.py --seconds 30 --rates 33,100,max --long remote:33:300 --out out/bench/bench_can.json
	$(PY) bench/bench_can_floor.py --report out/bench/bench_can_floor.json
	$(PY) bench/bench_viz.py --report out/bench/bench_viz.json
	$(PY) bench/bench_viz_daemon.py --seconds 80 --interleave 1 --report out/bench/bench_viz_daemon.json

# the documentation site (mkdocs.yml; the docs extra, which the test extra holds) into site/
docs: $(VENV)/.installed-test
	$(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) build *.egg-info
