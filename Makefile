# flowdir: every install step lives here and in pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
HOST   ?= 127.0.0.1
PORT   ?= 8000

.PHONY: run test fuzz bench lint install dev chromium demo clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

# Stamp files: reinstall only when pyproject.toml changes.
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[web,batch]'
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed
dev: $(VENV)/.installed-dev

# The main job: the web app on http://$(HOST):$(PORT).
run: install
	$(BIN)/flowdir serve --host $(HOST) --port $(PORT)

# Browser tests drive Debian's chromium; install it when it is missing.
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  echo "installing chromium with apt-get"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium >/dev/null; }

test: dev chromium
	$(BIN)/python -m pytest -q

# The web API fuzzed from its OpenAPI schema, 500 cases per operation (make test runs 20).
fuzz: dev
	FLOWDIR_FUZZ_EXAMPLES=$${FLOWDIR_FUZZ_EXAMPLES:-500} $(BIN)/python -m pytest -q -p no:randomly tests/test_web_fuzz.py

# About 20 minutes; bench/video_memory.py (a 10-minute 1080p clip, another 20) runs apart.
bench: dev
	$(BIN)/python bench/motion_bench.py
	$(BIN)/python bench/accuracy.py
	$(BIN)/python bench/video_bench.py
	$(BIN)/python bench/web_load.py
	$(BIN)/python bench/web_video_bench.py
	$(BIN)/python bench/batch_bench.py

lint: dev
	$(BIN)/ruff check src tests bench scripts

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache .ruff_cache
