# Two commands do all set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test test-vcan venv clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,plot]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/beips run --profile LP1 --record runs/make-run

# The socketcan-marked tests need a real SocketCAN stack: natively where the kernel has vcan, otherwise
# inside the qemu micro-VM of tools/vcan-vm (installs qemu/busybox/can-utils from Debian on first use).
test-vcan: $(STAMP)
	CI=true VCAN_VM_ACCEL=tcg PYTEST_ARGS="$(VCAN_TESTS)" bash tools/ci-vcan.sh

VCAN_TESTS ?= $(wildcard tests/test_socketcan*.py)

test: $(STAMP) test-vcan
	CI=true $(PY) -m pytest -q

clean:
	rm -rf $(VENV) .pytest_cache
