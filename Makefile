# Two commands on a fresh machine (python3 >= 3.11 and make):
#   make run    set up, build the FMUs and SSPs, calibrate if needed, run the paper's
#               self-sensing runs, print Table IV, write data and figures to results/table/
#   make test   set up, build, run the test suite
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= results

.PHONY: setup fmus run test bench clean calibrate docs

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	touch $@

# The FMUs and SSPs are rebuilt only when something they are built from changed (about 6 s).
SOURCES := build_fmus.py $(shell find src/deasense -type f \( -name '*.py' -o -name '*.c' -o -name '*.h' -o -name '*.ssd' -o -name '*.ssv' \) 2>/dev/null)

fmus: fmus/.built

fmus/.built: $(VENV)/.installed $(SOURCES)
	$(PY) build_fmus.py
	@touch $@

run: fmus
	$(PY) -m deasense.cli table --out $(OUT)

calibrate: fmus
	$(PY) -m deasense.cli calibrate --out $(OUT)
	$(PY) build_fmus.py --ssp

test: fmus
	$(PY) -m pytest -q

# The Sphinx site into docs/_build/html; warnings (a broken cross-reference too) are errors.
docs: fmus $(VENV)/.docs-installed
	$(PY) -m sphinx -W --keep-going -n -q -b html docs docs/_build/html

$(VENV)/.docs-installed: $(VENV)/.installed pyproject.toml
	$(PY) -m pip install -q -e ".[test,docs]"
	touch $@

bench: setup
	$(PY) benchmarks/run_all.py

clean:
	rm -rf fmus/.built fmus/*.fmu fmus/*.csv fmus/fmi3 ssp/*.ssp ssp/*.ssv $(OUT) .pytest_cache
