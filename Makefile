# Entry points, each self-contained on a machine with Python 3.11 and pip:
#   make reproduce   set up .venv and run the main job (writes out/)
#   make test        set up .venv and run the test suite
#   make docs        the pages of docs/ as HTML in out/docs (warnings are errors)
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed
OUT    ?= out

.PHONY: reproduce test docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

reproduce: $(STAMP)
	$(VENV)/bin/varload reproduce --out $(OUT)

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

docs: $(STAMP)
	$(VENV)/bin/python -m sphinx -W --keep-going -q -b html docs $(OUT)/docs

clean:
	rm -rf $(VENV) $(OUT) build docs/generated
