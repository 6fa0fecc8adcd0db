# Two commands on a fresh machine: `make run` (set up and run the main job) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: run test test-fast bench docs clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $@

# numba's cache, built once in the set-up (the first start would otherwise compile before READY),
# again when a kernel source changes (amsipd/core/jit.py keys the cache by them)
KERNELS := amsipd/core/jit.py amsipd/core/kernels.py amsipd/core/chain_kernels.py amsipd/core/task_kernels.py amsipd/core/bands.py amsipd/preview/control_kernel.py \
	amsipd/runtime/shm.py amsipd/perception/extract.py amsipd/perception/geometry.py
$(VENV)/.warm: $(VENV)/.installed $(KERNELS)
	$(VENV)/bin/amsipd warm-up --config config/planar4_sim.yaml
	$(VENV)/bin/amsipd warm-up --config config/pa10_sim.yaml  # the DH chain's
	$(VENV)/bin/amsipd warm-up --config config/panda_sim.yaml  # a URDF arm's kernels (the general chain, docs/robots.md)
	touch $@

# the daemon on the simulated planar arm: the paper's whole path (50 s, 53 s with the slowing
# into its corners) in real time
run: $(VENV)/.installed $(VENV)/.warm
	$(VENV)/bin/amsipd run --config config/planar4_sim.yaml --duration 56 --out out/run --progress

# the whole suite (what .ci/run runs) on both cores: the integration tests (the daemon, the CAN
# rig, the unit sandbox) one after another on one worker, since they share /dev/shm and the CPU
# their timing needs, the unit-level tests on the other (tests/conftest.py: the xdist group);
# test-fast: the unit-level tests only, for the inner loop, on both cores. Both after the
# warm-up: the first daemon of a run on a cold cache compiled for a minute inside a timed test
test: $(VENV)/.installed $(VENV)/.warm
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -n 2 --dist loadgroup

test-fast: $(VENV)/.installed $(VENV)/.warm
	AMSIPD_TEST_TIER=fast $(PY) -m pytest -n 2 --dist loadgroup -m 'not slow and not integration'

# every bench's JSON report under out/bench/ (bench/README.md: which of them docs/bench/ keeps)
bench: $(VENV)/.installed
	$(PY) bench/bench_index.py --report out/bench/bench_index.json
	$(PY) bench/bench_vision.py --plot out/bench/vision.png --report out/bench/bench_vision.json
	$(PY) bench/bench_loop.py --minutes 10 --plot out/bench/loop_stalls_10min.png --out out/bench/bench_loop.json
	$(PY) bench/bench_camera.py --out out/bench/camera --report out/bench/bench_camera.json
	$(PY) bench/bench_can.py --seconds 30 --rates 33,100,max --long remote:33:300 --out out/bench/bench_can.json
	$(PY) bench/bench_can_floor.py --report out/bench/bench_can_floor.json
	$(PY) bench/bench_viz.py --report out/bench/bench_viz.json
	$(PY) bench/bench_viz_daemon.py --seconds 80 --interleave 1 --report out/bench/bench_viz_daemon.json

# the documentation site (mkdocs.yml; the docs extra) into site/
docs: $(VENV)/.installed
	$(VENV)/bin/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) build *.egg-info
