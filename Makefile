# difftraj_ros — developer entry points.
#   make demo   set up .venv (if needed) and run the main job: the planner graph plans one landing
#   make test   set up .venv (if needed) and run the test suite on 2 cores
#   make setup  only create .venv, install the package and build the difftraj_msgs interfaces into it
#   make clean  remove .venv and build artefacts
#   make planner-model  regenerate the planner's model from nothing: its free-site data, a held-out set of
#               another seed, the training and the retrieval library (hours on 2 cores; every step resumes)

PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed-stamp
MSGS   := $(VENV)/.difftraj_msgs-stamp
MSG_BUILD := build/difftraj_msgs

# ament_index_python needs this with the ROS pip wheels (the venv is the ament prefix).
demo test $(MSGS): export AMENT_PREFIX_PATH := $(abspath $(VENV))
$(MSGS): export PATH := $(abspath $(VENV))/bin:$(PATH)

.PHONY: setup demo test clean planner-model

setup: $(STAMP) $(MSGS)

demo: $(STAMP) $(MSGS)
	$(VENV)/bin/difftraj demo

test: $(STAMP) $(MSGS)
	$(VENV)/bin/python -m pytest -n 2 test

# cmake and g++ build the interfaces; say which is missing before the long install starts.
TOOLS_CHECK = @for tool in cmake g++; do command -v $$tool >/dev/null 2>&1 || \
  { echo "make: '$$tool' is needed to build the difftraj_msgs interfaces (Debian: apt-get install cmake g++)" >&2; \
    exit 1; }; done

$(VENV)/bin/python:
	$(TOOLS_CHECK)
	$(PYTHON) -m venv $(VENV)

# Reinstall only when the packaging metadata changes (editable install: code edits need no reinstall).
# The editable finder records the top-level packages at install time, hence difftraj_ros/__init__.py.
$(STAMP): setup.py setup.cfg package.xml $(wildcard difftraj_ros/__init__.py) | $(VENV)/bin/python
	$(VENV)/bin/pip install -e '.[test,interfaces]'
	touch $@

# The package's own messages (msg_schemas/, an ament_cmake package) compiled by rosidl from the
# pip wheels and installed into the venv prefix, where rclpy finds them with no extra variables.
$(MSGS): $(STAMP) msg_schemas/CMakeLists.txt msg_schemas/package.xml $(wildcard msg_schemas/msg/*.msg) \
  $(wildcard msg_schemas/action/*.action)
	$(TOOLS_CHECK)
	cmake -S msg_schemas -B $(MSG_BUILD) -DCMAKE_INSTALL_PREFIX=$(abspath $(VENV)) \
	  -DPython3_EXECUTABLE=$(abspath $(VENV))/bin/python -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release
	cmake --build $(MSG_BUILD) -j 2
	cmake --install $(MSG_BUILD)
	touch $@

FREE_SITE_DRAWS ?= 10000
FREE_SITE = $(VENV)/bin/difftraj dataset --free-site --distribution config/dataset_free_site.yaml --workers 2

planner-model: $(STAMP)
	$(FREE_SITE) --n $(FREE_SITE_DRAWS) --seed 0 --out data/free_site
	$(FREE_SITE) --n 300 --seed 1 --out data/free_site_heldout
	OMP_NUM_THREADS=1 $(VENV)/bin/difftraj train --data data/free_site --config config/train_planner.yaml \
	  --out difftraj_ros/models/planner.pt
	$(VENV)/bin/difftraj retrieval-library --data data/free_site --out difftraj_ros/models/retrieval.npz

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
