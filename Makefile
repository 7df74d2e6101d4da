# One command per habit: `make demo` runs the main job, `make test` is what CI runs.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_STAMP := $(VENV)/.installed-demo

.PHONY: demo test lint bench clean secrets compose-check

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)

# `make test` needs the test extras; `make demo` only what a mission needs (no pip upgrade either)
$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(STAMP) $(DEMO_STAMP)

$(DEMO_STAMP): $(BIN)/python pyproject.toml constraints.txt
	@echo "make demo: installing mada and its runtime dependencies into $(VENV) (about a minute)"
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e .
	@touch $(DEMO_STAMP)

# The demo mission: `small` with its default crowd (10 slow people) and limit (600 s), seed 0: the
# first seed, not a chosen one; four processes over Zenoh.
DEMO_ARGS ?= --map small --seed 0
demo: $(DEMO_STAMP)
	@$(BIN)/python -m compileall -q common services >/dev/null
	$(BIN)/mada up $(DEMO_ARGS) --out out/demo --recordings out/demo/recordings
	@echo
	@echo "out/demo/summary.json   the mission's metrics"
	@echo "out/demo/summary.png    the mission at a glance"
	@echo "out/demo/trajectory.csv the robot's trajectory"
	@echo "out/demo/recordings/    the Rerun recordings (one per process, one recording id)"
	@echo "open them with:  $(BIN)/rerun out/demo/recordings/$$(ls -t out/demo/recordings | head -1)/*.rrd"

# The suite starts some hundred Python processes (the mada commands, the services); with
# PYTHONDONTWRITEBYTECODE set (as on the CI machines) each would compile every module it imports,
# so the sources are compiled once here (compileall skips what is up to date; __pycache__ is ignored).
test: $(STAMP)
	@$(BIN)/python -m compileall -q common services tools >/dev/null
	$(BIN)/python -m pytest -q -p no:cacheprovider; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected" >&2; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/mada bench --out out/bench.json

clean:
	rm -rf out recordings .pytest_cache

# Credentials of the access-controlled compose router, one per service, plus the robot side's
# zenoh-bridge-ros2dds (user ros2dds): secrets/ros2dds.json5 is its complete configuration, to copy
# to the robot (MADA_ROUTER: the endpoint the robot reaches this machine's router at). Never
# committed; 0600, owned by you: the containers run as you (services/runtime/container.py). Also makes the
# output folders, so that they are yours from the start, and secrets/state.key, the key that signs the
# services' snapshots (kept across `docker compose up`s, outside the state folder).
MADA_ROUTER ?= tcp/$(shell hostname):7447
secrets:
	@test ! -e secrets/zenoh_users.txt || { echo "secrets/ exists; remove it to make new credentials" >&2; exit 1; }
	@command -v openssl >/dev/null || { echo "make secrets: openssl not found" >&2; exit 1; }
	mkdir -p secrets && chmod 700 secrets && : > secrets/zenoh_users.txt
	for u in simulator bridge perception planner follower operator ros2dds; do \
	  p=$$(openssl rand -hex 24); echo "$$u:$$p" >> secrets/zenoh_users.txt; \
	  printf '{ transport: { auth: { usrpwd: { user: "%s", password: "%s" } } } }\n' "$$u" "$$p" > secrets/$$u.json5; \
	done
	p=$$(sed -n 's/^ros2dds://p' secrets/zenoh_users.txt); \
	  sed -e "s|@ENDPOINT@|$(MADA_ROUTER)|" -e "s|@PASSWORD@|$$p|" config/ros2dds-bridge.json5.in > secrets/ros2dds.json5
	openssl rand 32 > secrets/state.key
	chmod 600 secrets/*
	mkdir -p out/compose out/state out/hardware recordings

# The real docker-compose.yml end to end (needs Docker and the Compose v2 plugin; not part of `make
# test`: CI has no Docker): two short missions from a fresh copy of the tracked files.
compose-check:
	@python3 tools/compose_check.py
