# isci — the two commands of the README, plus benchmarks.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
TSTAMP := $(VENV)/.installed-test
BSTAMP := $(VENV)/.installed-bench
OUT    ?= out

.PHONY: run test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# The editable install leaves the package's bytecode to the first import, which never writes
# it under PYTHONDONTWRITEBYTECODE=1 (each CLI run then compiles ~0.1 s of source): compile it
# here, as a wheel install does.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/python -m compileall -q src
	touch $@

$(TSTAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/python -m compileall -q src
	touch $@ $(STAMP)

$(BSTAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test,bench]"
	$(BIN)/python -m compileall -q src
	touch $@ $(TSTAMP) $(STAMP)

run: $(STAMP)
	$(BIN)/isci reproduce --out $(OUT)

test: $(TSTAMP)
	$(BIN)/python -m pytest -q

bench: $(BSTAMP)
	$(BIN)/python benchmarks/run.py --out benchmarks/results

clean:
	rm -rf $(VENV) $(OUT) benchmarks/results .pytest_cache .hypothesis
