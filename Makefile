# Set-up and the README's commands. Every target creates the environment when it is missing and
# is a no-op for the set-up when nothing changed (the stamp file tracks pyproject.toml).
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
export PYOPENGL_PLATFORM ?= egl
export WANDB_MODE ?= offline

.PHONY: setup system-deps test train bench

setup: system-deps $(STAMP)

# open3d imports only when the system library libusb-1.0 is present.
system-deps:
	@if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then \
		echo "installing libusb-1.0-0 (needed by open3d)"; \
		$(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

# Lint and format check, then the suite and the package's doctests (pyproject.toml's testpaths).
test: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest -n 2 --dist loadgroup

train: setup
	$(PY) train.py experiment=nocs

bench: setup
	$(PY) -m benchmarks.run
