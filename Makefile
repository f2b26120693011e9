# Two commands do all set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test test-fast test-long test-vcan venv clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,plot,mdf,fmi,studies]'
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/beips run --profile LP1 --record runs/make-run --overwrite

# The socketcan-marked tests need a real SocketCAN stack: natively where the kernel has vcan, otherwise
# inside the qemu micro-VM of tools/vcan-vm (installs qemu/busybox/can-utils from Debian on first use).
test-vcan: $(STAMP)
	CI=true VCAN_VM_ACCEL=tcg PYTEST_ARGS="$(VCAN_TESTS)" bash tools/ci-vcan.sh

VCAN_TESTS ?= $(wildcard tests/integration/test_socketcan*.py)

# Both parts always run (a failing VM part does not hide the host suite's result); the last line says
# how each went, and the exit status is non-zero if either failed.
test: $(STAMP)
	@vm=0; host=0; \
	$(MAKE) --no-print-directory test-vcan || vm=$$?; \
	bash tools/ensure-chromium.sh; \
	CI=true $(PY) -m pytest -q || host=$$?; \
	echo "make test: SocketCAN tests in the VM $$([ $$vm = 0 ] && echo passed || echo FAILED), host suite $$([ $$host = 0 ] && echo passed || echo FAILED)"; \
	[ $$vm = 0 ] && [ $$host = 0 ]

# The unit lane for work in progress (under 5 minutes on 2 cores): the tests that run in one process and take
# seconds - no subprocesses, no whole-crossing runs. `make test` still runs everything.
test-fast: $(STAMP)
	CI=true $(PY) -m pytest -q -m "unit and not subprocess and not slow and not long" tests/unit

clean:
	rm -rf $(VENV) .pytest_cache

# The long scenarios (whole-crossing variants of tests the suite runs on shorter profiles), minutes each.
test-long: $(STAMP)
	CI=true $(PY) -m pytest -q --run-long -m long
