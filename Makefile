# One command per habit: `make demo` runs the main job, `make test` is what CI runs.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean secrets compose-check

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; set PYTHON=/path/to/python3.11" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mada up --out out/demo --recordings out/demo/recordings

test: $(STAMP)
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
# committed; 0600, owned by you: the containers run as you (services/container.py). Also makes the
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
