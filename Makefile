# make setup: create .venv (if missing), install r1_wbc with ROS 2 Jazzy wheels, build and install the interface
#             packages (interfaces/hdas_msg, interfaces/r1_wbc_msgs, and interfaces/tf2_msgs unless a ROS 2 install
#             outside the venv provides tf2_msgs) into it.
# make test:  setup, then run the test suite.     make demo: setup, then run the demo on the simulated R1.
# All targets are idempotent: a second run reuses the venv and the built messages.

PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
MSG_PACKAGES := hdas_msg r1_wbc_msgs tf2_msgs
# Packages a system ROS 2 (apt, sourced) may already provide: built here only where it does not.
SYSTEM_PACKAGES := tf2_msgs
MSG_STAMP := $(VENV)/.interfaces-installed
DEPS_STAMP := $(VENV)/.deps-installed
MSG_FILES := $(wildcard interfaces/*/msg/*.msg interfaces/*/srv/*.srv interfaces/*/CMakeLists.txt interfaces/*/package.xml)
PYTEST_ARGS ?=

.PHONY: setup browser test demo clean

setup: $(MSG_STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(DEPS_STAMP): pyproject.toml | $(PY)
	$(PIP) install --quiet -e ".[ros-wheels,msg-build,ui,test,bench]"
	touch $@

$(MSG_STAMP): $(DEPS_STAMP) $(MSG_FILES)
	set -e; for pkg in $(MSG_PACKAGES); do \
	  if echo " $(SYSTEM_PACKAGES) " | grep -q " $$pkg " && $(PY) -c "import $$pkg, sys; \
	    sys.exit(not $$pkg.__file__.startswith('$(VENV)/'))" 2> /dev/null; then \
	    echo "$$pkg: using the one of the ROS 2 install"; continue; fi; \
	  build=$(CURDIR)/build/$$pkg; rm -rf $$build; mkdir -p $$build; cd $$build; \
	  PATH=$(VENV)/bin:$$PATH AMENT_PREFIX_PATH=$(VENV) cmake $(CURDIR)/interfaces/$$pkg \
	    -DCMAKE_PREFIX_PATH=$(VENV) -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(PY) \
	    -DBUILD_TESTING=OFF > cmake.log 2>&1 || { cat cmake.log; exit 1; }; \
	  PATH=$(VENV)/bin:$$PATH $(MAKE) -j2 install > build.log 2>&1 || { tail -50 build.log; exit 1; }; \
	done
	$(PY) -c "from hdas_msg.msg import MotorControl; from r1_wbc_msgs.srv import ApplyWrench; from tf2_msgs.msg import TFMessage"
	touch $@

# The UI test drives Debian's chromium (a test tool's own browser download does not work offline).
browser:
	@command -v chromium > /dev/null || { apt-get update -qq && apt-get install -y -qq chromium > /dev/null; }

test: setup browser
	$(VENV)/bin/pytest $(PYTEST_ARGS)

demo: setup
	ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/r1-wbc demo

clean:
	rm -rf $(VENV) build
