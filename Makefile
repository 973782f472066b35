# make setup: create .venv (if missing), install r1_wbc with ROS 2 Jazzy wheels, build and install hdas_msg.
# make test:  setup, then run the test suite.     make demo: setup, then run the demo on the simulated R1.
# All targets are idempotent: a second run reuses the venv and the built messages.

PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
MSG_SRC := $(CURDIR)/interfaces/hdas_msg
MSG_BUILD := $(CURDIR)/build/hdas_msg
MSG_STAMP := $(VENV)/.hdas_msg-installed
DEPS_STAMP := $(VENV)/.deps-installed
MSG_FILES := $(wildcard $(MSG_SRC)/msg/*.msg $(MSG_SRC)/srv/*.srv) $(MSG_SRC)/CMakeLists.txt $(MSG_SRC)/package.xml
PYTEST_ARGS ?=

.PHONY: setup test demo clean

setup: $(MSG_STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(DEPS_STAMP): pyproject.toml | $(PY)
	$(PIP) install --quiet -e ".[ros-wheels,msg-build,test]"
	touch $@

$(MSG_STAMP): $(DEPS_STAMP) $(MSG_FILES)
	rm -rf $(MSG_BUILD) && mkdir -p $(MSG_BUILD)
	cd $(MSG_BUILD) && PATH=$(VENV)/bin:$$PATH AMENT_PREFIX_PATH=$(VENV) cmake $(MSG_SRC) \
	    -DCMAKE_PREFIX_PATH=$(VENV) -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(PY) \
	    -DBUILD_TESTING=OFF > cmake.log 2>&1 || (cat cmake.log; exit 1)
	cd $(MSG_BUILD) && PATH=$(VENV)/bin:$$PATH $(MAKE) -j2 install > build.log 2>&1 || (tail -50 build.log; exit 1)
	$(PY) -c "from hdas_msg.msg import MotorControl"
	touch $@

test: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/pytest $(PYTEST_ARGS)

demo: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/r1-wbc check

clean:
	rm -rf $(VENV) build
