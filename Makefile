# legdrop: `make demo` runs the demo, `make test` the test suite, `make
# test-bench` the long checks (campaigns through the real nodes, the colcon install).
# Both call `make setup` first, which creates .venv and installs everything
# into it (no root needed); it does nothing when nothing changed.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
PACKAGES := src/legdrop_daq src/legdrop_analysis src/legdrop_sim
SETUP_STAMP := $(VENV)/.legdrop-setup
SETUP_INPUTS := Makefile requirements.txt \
	$(foreach p,$(PACKAGES),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)

.PHONY: setup demo test test-bench clean firmware firmware-toolchain

setup: $(SETUP_STAMP)

$(SETUP_STAMP): $(SETUP_INPUTS)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --use-pep517 $(foreach p,$(PACKAGES),-e $(p))
	@touch $@
	@echo "setup: $(VENV) is ready"

demo: setup
	$(PY) scripts/demo.py

# Two worker processes (this machine's cores), each taking a whole test file
# at a time: a file's fixtures (a bag, a campaign) are built once. Each
# worker holds its own ROS_DOMAIN_ID. TEST_WORKERS=0 runs it in one process.
TEST_WORKERS ?= 2

test: setup
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

# The long checks (tests marked campaign, left out of `make test`): the
# emulated bench's campaigns through the real nodes, composition tables over
# simulated campaigns (the paper's through the pipeline), the colcon install, the noisy many-drop means.
test-bench: setup
	$(PY) -m pytest -m campaign $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) build install log .pytest_cache $(FIRMWARE_DIR)/build

# The Arduino force firmware and its simavr harness (src/legdrop_daq/firmware).
# Installs Debian's AVR toolchain, the Arduino core, simavr and avrdude with
# apt (as root, or through sudo): never part of `make setup`.
FIRMWARE_DIR := src/legdrop_daq/firmware
FIRMWARE_PACKAGES := gcc-avr binutils-avr avr-libc arduino-core-avr libsimavr-dev avrdude
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

firmware: firmware-toolchain
	$(MAKE) -C $(FIRMWARE_DIR)

firmware-toolchain:
	@missing=$$(for p in $(FIRMWARE_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		echo "firmware: installing" $$missing; \
		$(SUDO) apt-get update -qq && \
		$(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi
