# ukf_orientation developer entry points.
#
# Hard rule: every process that creates a ROS context runs with DDS discovery
# limited to this machine. Everything started from this Makefile inherits it.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_STATIC_PEERS :=
# Default domain for demos; tests set their own (see test/conftest.py).
export ROS_DOMAIN_ID ?= 77

PYTHON ?= python3
VENV := .venv
# The stamp lives inside the venv: deleting .venv also forces a reinstall.
STAMP := $(VENV)/.install.stamp
DATA_ROOT ?= ../shared/data/ese650

.PHONY: all .venv test demo bench sample-bag clean ese650-cam picture board-calibration

all: test

.venv: $(STAMP)

# Re-run whenever the pins or the packaging change.
# --use-pep517: without it pip falls back to `setup.py develop` whenever the
# `wheel` package happens to be installed, and setup.cfg's [develop]
# script_dir would then put the console script in .venv/lib/ukf_orientation/
# instead of .venv/bin/. --no-build-isolation builds with the pinned
# setuptools; --no-deps + pip check: requirements.txt must already satisfy
# setup.py's install_requires (nothing unpinned sneaks in).
# editable_mode=compat: a plain .pth path entry instead of setuptools' default
# import-hook finder, which sits on sys.meta_path and would shadow any other
# copy of ukf_orientation, even one put first on PYTHONPATH (e.g. a colcon
# install/ tree used by `ros2 run`, see test/test_colcon.py).
$(STAMP): requirements.txt setup.py setup.cfg package.xml Makefile
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -r requirements.txt
	$(VENV)/bin/pip install --no-build-isolation --use-pep517 --no-deps \
		--config-settings editable_mode=compat -e .
	$(VENV)/bin/pip check
	# The numba kernels compiled now, into their __pycache__ (10-30 s once): a node's or a
	# command's first start then loads them in a fraction of a second instead of
	# compiling them (the nodes would filter with the numpy path meanwhile).
	$(VENV)/bin/python -m ukf_orientation.core.jit_cache \
		ukf_orientation.core.filter.kernel_loader:compile_kernel
	$(VENV)/bin/python -m ukf_orientation.core.jit_cache \
		ukf_orientation.core.panorama.kernel_loader:compile_kernels
	touch $@

test: .venv
	$(VENV)/bin/python -m pytest -q test

# The ESE650 board's calibration (config/ese650_calibration.yaml, which the ese650 profile
# names): `calibrate` fitted on the public IMU + Vicon sets 1-6 under DATA_ROOT; the file's
# header names the command and the recordings, its fitted_on their fingerprints.
BOARD_SETS := 1,2,3,4,5,6

board-calibration: .venv
	@test -d "$(DATA_ROOT)/vicon" || { echo "no $(DATA_ROOT)/vicon: set DATA_ROOT=..."; exit 2; }
	$(VENV)/bin/ukf-orientation calibrate $(DATA_ROOT) --sets $(BOARD_SETS) \
		-o config/ese650_calibration.yaml

# The embedded default data: a simulated set (IMU + Vicon + camera, 60 s, with one
# frozen-gyro fault), made once by `ukf-orientation simulate` (deterministic: seed 1).
DEMO_DATA := out/demo-data
DEMO_OUT := out/demo
DEMO_SIM_ARGS := --set 1 --seed 1 --duration 60 --fault

$(DEMO_DATA)/cam/cam1.mat: | $(STAMP)
	$(VENV)/bin/ukf-orientation simulate $(DEMO_DATA) $(DEMO_SIM_ARGS)

# The recorded IMU + Vicon sets with a camera stream rendered from their Vicon tracks
# (camera files plus copies of the sets' IMU and Vicon files, under out/, never in git).
ESE650_CAM := out/ese650-cam

ese650-cam: .venv
	@test -d "$(DATA_ROOT)/vicon" || { echo "no $(DATA_ROOT)/vicon: set DATA_ROOT=..."; exit 2; }
	@for f in $(DATA_ROOT)/vicon/viconRot*.mat; do \
		n=$$(basename $$f .mat | sed 's/viconRot//'); \
		test -f $(ESE650_CAM)/cam/cam$$n.mat && continue; \
		$(VENV)/bin/ukf-orientation simulate $(ESE650_CAM) --camera-only --from-vicon $$f -q \
			|| exit 1; \
	done
	@echo "camera streams for the recorded sets: $(ESE650_CAM) (run/stitch it with --set N)"

demo: .venv $(DEMO_DATA)/cam/cam1.mat
	$(VENV)/bin/ukf-orientation run $(DEMO_DATA) --set 1 --out $(DEMO_OUT)
	@echo "== accuracy on the simulated set (Vicon = the simulated truth)"
	$(VENV)/bin/ukf-orientation evaluate $(DEMO_DATA)
	@if [ -d "$(DATA_ROOT)/imu" ]; then \
		echo "== accuracy on the recorded sets in $(DATA_ROOT)"; \
		$(VENV)/bin/ukf-orientation evaluate $(DATA_ROOT); \
	else echo "(no recorded data at $(DATA_ROOT): set DATA_ROOT=... to score the real sets)"; fi
	@echo "outputs: $(DEMO_OUT)/orientation.csv (stamp,qx,qy,qz,qw) and $(DEMO_OUT)/panorama.png;"
	@echo "         the world the camera saw: $(DEMO_DATA)/texture.png"

bench: .venv
	$(VENV)/bin/python benchmarks/bench_filter.py

# The README's picture (docs/demo-panorama.png): the demo's panorama above the world it
# shows, made from `make demo`'s outputs (run that first; this target runs it if needed).
picture: .venv
	@test -f $(DEMO_OUT)/panorama.png || $(MAKE) demo
	$(VENV)/bin/python tools/demo_picture.py $(DEMO_OUT)/panorama.png \
		$(DEMO_DATA)/texture.png docs/demo-panorama.png

# The sample bag bags/sample: a 10 s simulated set (IMU, Vicon, 10 camera frames), converted.
sample-bag: .venv
	bags/make_sample.sh

clean:
	rm -rf $(VENV) build install log .pytest_cache *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
