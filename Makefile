# The two commands: `make demo` and `make test`. Both create .venv from the lock when it is
# missing or older than the lock (README, "Installing").
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LOCK := requirements/all.lock.txt
NODE_LOCK := requirements/node.lock.txt
LOCKED := $(VENV)/.locked
STAMP := $(VENV)/.installed

# `make lock` keeps every pin that still satisfies pyproject.toml; UPGRADE moves some forward:
# `make lock UPGRADE=numpy` (one or more names) or `make lock UPGRADE=all`.
UPGRADE ?=
ifeq ($(UPGRADE),all)
UPGRADE_FLAGS := --upgrade
else
UPGRADE_FLAGS := $(foreach name,$(UPGRADE),--upgrade-package $(name))
endif
COMPILE := $(BIN)/uv pip compile --universal --python-version 3.11 --generate-hashes \
	--custom-compile-command "make lock" --quiet

.PHONY: demo test lint typecheck unit check-lock lock bench clean

# The environment is made anew whenever the lock changes, so that it holds exactly the lock:
# pip installs the hashed pins with --no-deps, and nothing else comes from the index.
$(LOCKED): $(LOCK)
	@if [ -d $(VENV) ]; then echo "$(LOCK) changed: making $(VENV) anew from it"; fi
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r $(LOCK)
	touch $@

# The project itself, built with the locked setuptools (no isolated build downloading another).
$(STAMP): $(LOCKED) pyproject.toml
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(BIN)/dojo demo

lint: $(STAMP)
	$(BIN)/ruff check .

typecheck: $(STAMP)
	$(BIN)/mypy

check-lock: $(STAMP)
	$(BIN)/python tools/check_lock.py

unit: $(STAMP)
	$(BIN)/pytest

test: lint typecheck check-lock unit

# Each lock is written to a copy (uv keeps the copy's pins as preferences) and replaces the
# lock only when it differs, so an unchanged lock does not make .venv anew.
lock: $(STAMP)
	cp $(LOCK) $(LOCK).new
	$(COMPILE) $(UPGRADE_FLAGS) --all-extras pyproject.toml requirements/build.in -o $(LOCK).new
	cmp -s $(LOCK).new $(LOCK) && rm $(LOCK).new || mv $(LOCK).new $(LOCK)
	cp $(NODE_LOCK) $(NODE_LOCK).new
	$(COMPILE) -c $(LOCK) pyproject.toml requirements/build.in -o $(NODE_LOCK).new
	cmp -s $(NODE_LOCK).new $(NODE_LOCK) && rm $(NODE_LOCK).new || mv $(NODE_LOCK).new $(NODE_LOCK)
	@echo "$(LOCK) and $(NODE_LOCK) are up to date; run make test (it installs a changed lock)"

bench: $(STAMP)
	$(BIN)/dojo bench studio

clean:
	rm -rf $(VENV) .mypy_cache .pytest_cache .ruff_cache
