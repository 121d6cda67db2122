# Quick start: `make demo` (set up, then run the main job on the bundled data) and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out/demo
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

.PHONY: setup demo test check bench clean system-deps

# open3d loads libusb-1.0 at import; install it from Debian's packages when it is missing
system-deps:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
		echo "installing libusb-1.0 (needed by open3d)"; \
		$(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	fi

$(STAMP): pyproject.toml | system-deps
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,realsense]'
	$(VENV)/bin/rerun analytics disable >/dev/null 2>&1 || true
	@# compile the numba kernels once (cached beside the sources), not inside a timed test or run
	$(PY) -c "from perception.warm import warm_up; warm_up(); import motion.generator as g; g.Generator([0, 0, 0], [1, 0, 0]).step(); import motion.avoidance as a; a.warm_up()"
	touch $(STAMP)

setup: system-deps $(STAMP)

demo: setup
	$(PY) -m pipeline.demo --out $(OUT)

# lint, format and type checks (configured in pyproject.toml); part of `make test`
check: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

# the tests on every CPU (one file per worker, so a file's tests keep their order; each worker's
# perception fits on one thread, the CPUs being the workers'), then the ones that measure real-time
# behaviour alone: a deadline figure taken beside other tests would be theirs
test: check
	PPC_PERCEPTION_WORKERS=1 $(PY) -m pytest -q -n auto --dist loadfile -m "not serial"
	$(PY) -m pytest -q -m serial

bench: setup
	$(VENV)/bin/ppc bench motion

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis *.egg-info
