# difftraj_ros — developer entry points.
#   make demo   set up .venv (if needed) and solve the default landing problem
#   make test   set up .venv (if needed) and run the test suite on 2 cores
#   make setup  only create .venv and install the package into it
#   make clean  remove .venv and build artefacts

PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed-stamp

# ament_index_python needs this with the ROS pip wheels (the venv is the ament prefix).
demo test: export AMENT_PREFIX_PATH := $(abspath $(VENV))

.PHONY: setup demo test clean

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/difftraj solve config/default_problem.json

test: $(STAMP)
	$(VENV)/bin/python -m pytest -n 2 test

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall only when the packaging metadata changes (editable install: code edits need no reinstall).
# The editable finder records the top-level packages at install time, hence difftraj_ros/__init__.py.
$(STAMP): setup.py setup.cfg package.xml $(wildcard difftraj_ros/__init__.py) | $(VENV)/bin/python
	$(VENV)/bin/pip install -e '.[test]'
	touch $@

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
