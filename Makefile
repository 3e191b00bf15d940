# The two commands: `make run` and `make test`. Everything they need is installed here.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DATA_DIR ?= .data
HOST   ?= 127.0.0.1
PORT   ?= 8000
ROBOTS ?= 1
PYTEST_ARGS ?=
# Debian packages the test suite drives for real: a browser, a Docker engine, the VNC desktop
# stack (TigerVNC's Xvnc, which resizes to the viewer; Xvfb and x11vnc; a window manager, a terminal, a file
# manager and the X utilities the tests look with), ip/tc for the private network namespaces (scripts/netns-run), the scale-out set
# (nginx, Redis, PostgreSQL; installed without starting their services), and what building
# code-server's native modules needs.
TEST_DEBS := chromium docker.io tigervnc-standalone-server xvfb x11vnc websockify novnc openbox xterm pcmanfm x11-utils iproute2 nginx redis-server postgresql \
	build-essential pkg-config libkrb5-dev libx11-dev libxkbfile-dev libsecret-1-dev ripgrep
CODE_SERVER_VERSION ?= 4.100.3
CODE_SERVER := .tools/code-server/bin/code-server

.PHONY: run test install install-test install-code-server vendor system-test-deps check-prereqs clean

run: install
	BIN=$(BIN) DATA_DIR=$(DATA_DIR) HOST=$(HOST) PORT=$(PORT) ROBOTS=$(ROBOTS) scripts/run-dev.sh

test: install-test
	$(BIN)/python -m pytest $(PYTEST_ARGS)

check-prereqs:
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "python3 >= 3.11 is needed")'
	@$(PYTHON) -c 'import venv' 2>/dev/null || { echo "python3-venv is needed (apt-get install python3-venv)"; exit 1; }
	@command -v node >/dev/null && node -e 'process.exit(parseInt(process.versions.node) >= 20 ? 0 : 1)' \
	  || { echo "node >= 20 with npm is needed (apt-get install nodejs npm)"; exit 1; }

$(BIN)/python: | check-prereqs
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

node_modules/.package-lock.json: package.json package-lock.json | check-prereqs
	npm ci --no-audit --no-fund --loglevel=error

vendor: node_modules/.package-lock.json
	$(PYTHON) scripts/vendor.py

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[test,ros,scale]"
	touch $@ $(VENV)/.installed

# duckietown_msgs has no wheel: generate and compile its typesupport into the venv (needs cc/c++)
$(VENV)/.ros-types: robot_agent/ros_types/build.py $(wildcard robot_agent/ros_types/*/msg/*.msg) $(VENV)/.installed-test
	$(BIN)/python -m robot_agent.ros_types.build
	touch $@

install: vendor $(VENV)/.installed

# The real AIDO peers (agent wrapper and protocols), in their own environment as in a challenge.
AIDO_VENV := .venv-aido
$(AIDO_VENV)/.installed: | check-prereqs
	$(PYTHON) -m venv $(AIDO_VENV)
	$(AIDO_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(AIDO_VENV)/bin/python -m pip install --quiet zuper-nodes-z6 aido-protocols-daffy
	touch $@

# code-server (VS Code in the browser) from the npm registry, for the IDE page and its tests.
$(CODE_SERVER): | check-prereqs
	scripts/install-code-server.sh .tools/code-server $(CODE_SERVER_VERSION)

install-code-server: $(CODE_SERVER)

install-test: vendor system-test-deps $(VENV)/.installed-test $(VENV)/.ros-types $(AIDO_VENV)/.installed $(CODE_SERVER)

# As root on Debian/Ubuntu, install what the tests drive for real when it is missing.
system-test-deps:
	@missing=""; for p in $(TEST_DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    scripts/apt-install.sh $$missing; \
	  else echo "missing Debian packages:$$missing (install them, or run make test as root)"; fi; \
	fi

clean:
	rm -rf $(VENV) $(AIDO_VENV) node_modules static/vendor build dist *.egg-info .tools
