# Two set-up commands: `make demo` and `make test`. Both create .venv when it is missing and
# install the project into it (editable, with the test extra) first.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lfe demo --out out/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check lfe_vision sim_render tools tests

bench: $(STAMP)
	$(BIN)/lfe bench sim --json

clean:
	rm -rf out .pytest_cache
