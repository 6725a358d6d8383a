# sdhs: every target sets itself up from nothing (a Python >= 3.11 with venv is all it needs).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.sdhs-installed
BENCH_STAMP := $(VENV)/.sdhs-bench-installed

.PHONY: run test bench clean setup

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $@

setup: $(STAMP)

## run the paper's docking scenario (the main job) and print where the results are
run: $(STAMP)
	$(VENV)/bin/sdhs run paper --out results/paper

CHROMIUM := /usr/bin/chromium

# headless Chromium and its driver for the monitor's browser tests (Debian packages; needs root)
$(CHROMIUM):
	apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium chromium-driver

SERIAL := realtime or browser or timing

## the whole test suite: the tests that time nothing on both cores, then those that do, alone
test: $(STAMP) $(CHROMIUM)
	$(PY) -m pytest -q -n 2 --dist loadfile -m "not ($(SERIAL))"; a=$$?; \
	$(PY) -m pytest -q -m "$(SERIAL)"; b=$$?; \
	test $$a -eq 0 -a $$b -eq 0

## benchmarks (prints ratios against references measured in the same run)
bench: $(BENCH_STAMP)
	command -v cyclictest >/dev/null || (apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y rt-tests)
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV) results .pytest_cache
