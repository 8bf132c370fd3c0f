# The two README commands. Each sets itself up: a virtual environment in .venv with the project
# and its pinned CPU torch.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

LINK_TREE := build/lint

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/tactile-data demo demo-out

test: $(STAMP)
	$(BIN)/python -m pytest -n 2

# mypy cannot follow setuptools' editable finder through the package-dir mapping: it checks a
# link tree laid out as the installed package is (pyproject.toml points mypy_path at it).
lint: $(STAMP)
	$(BIN)/ruff check .
	rm -rf $(LINK_TREE) && mkdir -p $(LINK_TREE)
	cp -rs $(CURDIR)/tactile_data $(LINK_TREE)/tactile_data
	ln -s $(CURDIR)/converters $(LINK_TREE)/tactile_data/converters
	ln -s $(CURDIR)/viewer $(LINK_TREE)/tactile_data/viewer
	ln -s $(CURDIR)/schemas $(LINK_TREE)/tactile_data/schemas
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/convert.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache build
