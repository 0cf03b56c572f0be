# Two entry points (see README): `make demo` runs the end-to-end job, `make test` the test suite.
# Both create or refresh the local virtual environment first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEMO_OUT ?= build/demo
# The training stage fine-tunes the pretrained checkpoint shipped in the package (tacmamba/pretrained) on generated
# recordings written as a recording folder, through the same `train --data` a user runs on their own recordings.
# The full-size run is `python -m tacmamba train --task button --out DIR` (TrainConfig defaults) or `bench-accuracy`.
DEMO_TRAIN_FLAGS ?= --init default --stage1-steps 20 --readout-steps 150 --short-steps 100 --episodes 64

.PHONY: venv toolchain test demo lint bench clean lerobot-python lerobot-env lerobot-check

venv: $(STAMP)

# The system tools the stages and tests need: the Arm cross compiler (the generated C kernel, timed on an
# emulated Cortex-M), QEMU (the STM32F405 board image) and Chromium (the monitor page's browser test).
# Installed with apt where this runs as root on a Debian-like system; elsewhere the stages that need them
# say which packages are missing, and their tests skip naming them.
SYSTEM_PACKAGES := gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm chromium
toolchain:
	@if command -v arm-none-eabi-gcc >/dev/null 2>&1 && command -v qemu-system-arm >/dev/null 2>&1 \
	  && command -v chromium >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing $(SYSTEM_PACKAGES) with apt-get"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    $(SYSTEM_PACKAGES) >/dev/null; \
	else echo "warning: arm-none-eabi-gcc / qemu-system-arm / chromium missing and apt-get is not usable here;" \
	  "install $(SYSTEM_PACKAGES) (the stages and tests that need them then run instead of skipping)"; fi

# torch goes in first and pinned: the CPU wheel lies on this machine's disk, while an
# unpinned `torch` pulled in by a dependency would download a multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check torch==2.13.0
	$(PY) -m pip install -q --disable-pip-version-check -e '.[dev,sweep-cluster,browser-test]'
	touch $(STAMP)

test: venv toolchain
	$(PY) -m pytest -q -n auto --durations=15

# LeRobot's own reader on our datasets (optional): lerobot[dataset]==0.6.1 needs Python >= 3.12 and brings its own
# torch (for 3.12 PyPI has only the CUDA build: 5.4 GB, ~3 min here), so it gets its own environment.
# `make lerobot-check` builds the datasets with this project's CLIs and reads them with LeRobot; `make test` runs the
# same check (tests/lerobot_reader) when .venv-lerobot exists and skips, naming this target, when it does not.
PYTHON312 ?= $(firstword $(wildcard $(HOME)/.pyenv/versions/3.12*/bin/python) $(shell command -v python3.12 2>/dev/null))
LEROBOT_VENV := .venv-lerobot
LEROBOT_STAMP := $(LEROBOT_VENV)/.installed

lerobot-python:
	@test -n "$(PYTHON312)" && "$(PYTHON312)" -c 'import sys; assert sys.version_info[:2] >= (3, 12)' \
	  || { echo "no Python >= 3.12 found (set PYTHON312=/path/to/python3.12)" >&2; exit 1; }

lerobot-env: $(LEROBOT_STAMP)

$(LEROBOT_STAMP): | lerobot-python
	test -x $(LEROBOT_VENV)/bin/python || $(PYTHON312) -m venv $(LEROBOT_VENV)
	$(LEROBOT_VENV)/bin/python -m pip install -q --disable-pip-version-check 'lerobot[dataset]==0.6.1'
	touch $(LEROBOT_STAMP)

lerobot-check: venv lerobot-env
	$(LEROBOT_VENV)/bin/python tests/lerobot_reader/check_lerobot_reader.py --main-python $(PY)

lint: venv
	$(PY) -m ruff check .

# The end-to-end job on built-in defaults, one stage per line, each reading the previous stage's files:
# geometry -> FEM, and data -> encoder -> export -> firmware -> host.
demo: venv toolchain
	$(PY) -m tacmamba demo --out $(DEMO_OUT)/encoder
	$(PY) -m fingertip_cad build --out $(DEMO_OUT)/cad
	$(PY) -m fem report --cad $(DEMO_OUT)/cad --out $(DEMO_OUT)/fem --quiet
	$(PY) -m tacmamba data generate --episodes 12 --labelled 4 --ticks 3000 --seed 7 --out $(DEMO_OUT)/recordings --overwrite --quiet
	$(PY) -m tacmamba train --data $(DEMO_OUT)/recordings --out $(DEMO_OUT)/train --overwrite --quiet $(DEMO_TRAIN_FLAGS)
	$(PY) -m encoder_export --checkpoint $(DEMO_OUT)/train/encoder.ckpt --out $(DEMO_OUT)/export --overwrite
	$(PY) -m firmware_sim run --image $(DEMO_OUT)/export/tacmamba.fwimg --profile cortex-m4f-168 --out $(DEMO_OUT)/firmware --overwrite
	$(PY) -m firmware_sim budget --image $(DEMO_OUT)/export/tacmamba.fwimg --d-models 8,16,32 --n-layers 1,2 --out $(DEMO_OUT)/firmware_budget --overwrite
	@# the closed loop through the firmware on the emulated STM32F405 when QEMU and the Arm toolchain are here,
	@# else through a replay of the frames the simulated firmware wrote
	@if command -v qemu-system-arm >/dev/null 2>&1 && command -v arm-none-eabi-gcc >/dev/null 2>&1; then \
	  $(PY) -m vla_adapter demo --device qemu --image $(DEMO_OUT)/export/tacmamba.fwimg --out $(DEMO_OUT)/host; \
	else \
	  $(PY) -m vla_adapter demo --wire $(DEMO_OUT)/firmware/states.tacwire --out $(DEMO_OUT)/host; \
	fi
	$(PY) -m vla_adapter lerobot-export --task button --episodes 10 --out $(DEMO_OUT)/lerobot_button --overwrite
	@echo "demo outputs are in $(DEMO_OUT)/"

bench: venv
	$(PY) benchmarks/step_latency.py
	$(PY) benchmarks/export_latency.py --export-dir reports/encoder_export
	$(PY) benchmarks/firmware_kernel_parity.py
	$(PY) benchmarks/fem_report.py
	$(PY) benchmarks/fingertip_cad_build.py

clean:
	rm -rf build
