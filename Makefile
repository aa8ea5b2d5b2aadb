# farmmap: the two commands of a fresh machine are `make map DATE=2018-05-04` and `make test`.
# Every target that runs code depends on `setup`, which is idempotent.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
FARMMAP := $(VENV)/bin/farmmap
FIELD ?= demo
DATE ?= 2018-05-04
SURVEYS ?= data/surveys
STORE ?= data/maps
# pytest-xdist workers for `make test`: two, one per core of the reference machine (2 cores, 24 GiB). The demo
# season's tests share one worker (tests/conftest.py); more workers need about 3 GiB of memory each.
TEST_WORKERS ?= 2
export DAGSTER_HOME := $(CURDIR)/data/dagster
# Debian packages whose shared libraries open3d (and VTK off screen) load at import time.
SYSTEM_PACKAGES := libusb-1.0-0 libgomp1 libgl1 libegl1 libx11-6 libxrender1
SYSTEM_LIBS := libusb-1.0.so.0 libgomp.so.1 libGL.so.1 libEGL.so.1 libX11.so.6 libXrender.so.1

.PHONY: help setup system-deps cluster-deps map simulate validate test test-cluster test-fast bench clean config refresh ui

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | column -t -s $$'\t'

# $(call apt_install,WHAT): install the packages in $$missing with apt-get as root, else say WHAT and the apt line.
apt_install = if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing system packages:$$missing"; \
	    DEBIAN_FRONTEND=noninteractive apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "$(1); install them with: sudo apt-get install$$missing" >&2; exit 1; \
	  fi; \
	fi

system-deps:  ## install the system libraries open3d loads (apt-get as root; otherwise print what is missing)
	@missing=""; i=0; libs=($(SYSTEM_LIBS)); pkgs=($(SYSTEM_PACKAGES)); \
	for lib in "$${libs[@]}"; do \
	  ldconfig -p | grep -q "$$lib" || missing="$$missing $${pkgs[$$i]}"; i=$$((i+1)); \
	done; \
	$(call apt_install,missing system libraries)

$(VENV)/.installed: pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "$(PYTHON) is required (the project targets Python 3.11)" >&2; exit 1; }
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,cluster]'
	@touch $@

cluster-deps:  ## install Postgres and Redis from Debian's packages (apt-get as root; otherwise print what is missing)
	@missing=""; \
	ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || missing="$$missing postgresql"; \
	command -v redis-server >/dev/null || missing="$$missing redis-server"; \
	$(call apt_install,test-cluster needs:$$missing)

setup: system-deps $(VENV)/.installed  ## create .venv and install farmmap with its dev extras (idempotent)
	@mkdir -p $(DAGSTER_HOME) $(SURVEYS) $(STORE)

map: setup  ## build the map of DATE (FIELD=demo simulates a missing date first)
	$(FARMMAP) map --date $(DATE) --field $(FIELD) --surveys $(SURVEYS) --store $(STORE)

DAGSTER_YAML = $(PY) -c "from pathlib import Path; from workflows.run import ensure_dagster_home; ensure_dagster_home(Path('$(DAGSTER_HOME)'))"

refresh: setup  ## run the Dagster daemon in the foreground: the READY sensor (and the nightly schedule) build, merge and publish new dates
	@$(DAGSTER_YAML)
	FARMMAP_SURVEYS=$(SURVEYS) FARMMAP_STORE=$(STORE) $(VENV)/bin/dagster-daemon run -m workflows.definitions

ui: setup  ## the Dagster UI with its daemon (dagster dev) on http://127.0.0.1:3000
	@$(DAGSTER_YAML)
	FARMMAP_SURVEYS=$(SURVEYS) FARMMAP_STORE=$(STORE) $(VENV)/bin/dagster dev -m workflows.definitions -h 127.0.0.1 -p 3000

simulate: setup  ## simulate the demo season into data/surveys
	$(FARMMAP) simulate --field $(FIELD) --out $(SURVEYS)

validate: setup  ## validate the survey of DATE
	$(FARMMAP) validate $(SURVEYS)/$(FIELD)/$(DATE)

config: setup  ## print the resolved config
	$(FARMMAP) config show --field $(FIELD)

test: setup  ## run the whole test suite (what CI runs): pytest on TEST_WORKERS processes, then the cluster test
	$(PY) -m pytest -q -m "not cluster" -n $(TEST_WORKERS) --dist loadgroup
	$(MAKE) test-cluster

test-cluster: setup cluster-deps  ## two demo dates through Postgres, Redis and two Celery workers, against the local run
	PY=$(PY) scripts/test-cluster.sh

test-fast: setup  ## the test suite without the slow end-to-end tests
	$(PY) -m pytest -q -m "not slow and not cluster" -n $(TEST_WORKERS) --dist loadgroup

BENCH_PRESET ?=
bench: setup  ## run the benchmarks, writing JSON under data/bench (BENCH_PRESET=quick for a smoke run)
	$(PY) -m bench --out data/bench $(if $(BENCH_PRESET),--preset $(BENCH_PRESET))

clean:  ## remove the data folder (surveys, work, maps, dagster home)
	rm -rf data
