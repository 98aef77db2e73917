# Two commands do all the set-up on a fresh machine:
#   make demo   - create .venv, install, run the whole TraCS pipeline on the embedded default
#   make test   - create .venv, install, run the test suite
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first and pinned: an unpinned torch pulls a multi-GB CUDA build
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

.PHONY: install demo test lint bench
install: $(STAMP)

demo: $(STAMP)
	WANDB_MODE=$${WANDB_MODE:-offline} $(VENV)/bin/tracs demo

test: $(STAMP)
	WANDB_MODE=offline $(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check tracs_plugins backbones tools tests

bench: $(STAMP)
	# the anchors the benchmarks compare against (pyresin 0.2.0) are an optional extra
	$(PY) -m pip install --quiet -e ".[bench]"
	for b in tools/bench_*.py; do $(PY) $$b || exit 1; done
