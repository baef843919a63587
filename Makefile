# Two commands on a fresh machine: `make report` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: report test install bench clean

# The venv is rebuilt only when the dependency list changes.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[notebooks,dev]'
	touch $(STAMP)

install: $(STAMP)

report: $(STAMP)
	FLATDESIGN_HEADLESS=1 $(BIN)/python -m flatdesign.report --out reports

test: $(STAMP)
	$(BIN)/ruff check .
	FLATDESIGN_HEADLESS=1 $(BIN)/python -m pytest -n 2 -q tests notebooks flatdesign --nbmake --doctest-modules

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

clean:
	rm -rf $(VENV) reports/*.html reports/*.json reports/*.md.out reports/figures reports/c_export \
	       reports/mathjax reports/screenshots
