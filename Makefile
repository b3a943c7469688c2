# Two commands for a fresh machine: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

CHROMIUM := /usr/bin/chromium

.PHONY: demo test bench install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

# README.md: the package metadata (src/saa.egg-info/PKG-INFO) carries a copy of it
$(STAMP): $(BIN)/python pyproject.toml README.md
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# the live monitor's browser test drives Debian's chromium through Playwright (no browser download)
$(CHROMIUM):
	apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium

demo: $(STAMP)
	$(BIN)/saa demo --out demo_out

test: $(STAMP) $(CHROMIUM)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/saa bench

clean:
	rm -rf $(VENV) demo_out
