"""The deployment files, validated without Docker (it cannot run here).

docker-compose.yml must satisfy the compose-spec schema; each service's command must be a
console script of pyproject.toml whose target imports; the healthchecks must call the
importable `services.health`; the router image must be the installed Zenoh version; every
Zenoh JSON5 config must load; the simulator's compose command must parse with its own options.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from ruamel.yaml import YAML  # a dependency of check-jsonschema (test extra)

REPO_ROOT = Path(__file__).resolve().parents[1]
COMPOSE = REPO_ROOT / "docker-compose.yml"
DOCKERFILE = REPO_ROOT / "Dockerfile"
ZENOH_IMAGE = "eclipse/zenoh"
ENV_REF = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")


@pytest.fixture(scope="module")
def compose() -> dict:
    return YAML(typ="safe", pure=True).load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def scripts() -> dict[str, str]:
    return tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def _mada_services(compose: dict) -> dict[str, dict]:
    found = {k: v for k, v in compose["services"].items() if not _is_router(v)}
    assert found, "no mada service in docker-compose.yml"
    return found


def _is_router(service: dict) -> bool:
    return str(service.get("image", "")).startswith(ZENOH_IMAGE + ":")


def _with_defaults(text: str) -> str:
    """`${VAR:-default}` as compose resolves it with an empty environment."""
    return ENV_REF.sub(lambda mt: mt.group(2) or "", str(text))


def _seconds(duration: str) -> float:
    units = {"ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}
    total = 0.0
    for value, unit in re.findall(r"([0-9.]+)(ms|s|m|h)", duration):
        total += float(value) * units[unit]
    assert total > 0, duration
    return total


def test_compose_validates_against_the_compose_spec():
    exe = Path(sys.executable).with_name("check-jsonschema")
    assert exe.is_file(), "check-jsonschema (the test extra) is not installed next to this Python"
    proc = subprocess.run([str(exe), "--builtin-schema", "vendor.compose-spec", str(COMPOSE)],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_expected_services_are_declared(compose):
    assert set(compose["services"]) >= {"router", "simulator", "perception", "planner", "follower"}


def test_every_command_is_an_importable_console_script(compose, scripts):
    for name, svc in _mada_services(compose).items():
        command = svc["command"]
        argv = shlex.split(command) if isinstance(command, str) else [str(a) for a in command]
        script = argv[0]
        assert script in scripts, f"{name}: {script!r} is not in [project.scripts]"
        module, _, func = scripts[script].partition(":")
        target = getattr(importlib.import_module(module), func)
        assert callable(target), f"{name}: {scripts[script]} is not callable"


def test_every_script_target_imports(scripts):
    assert "mada" in scripts
    for script, target in scripts.items():
        module, _, func = target.partition(":")
        assert func, f"{script}: {target!r} is not module:function"
        assert callable(getattr(importlib.import_module(module), func)), target


def test_healthchecks_ask_services_health_for_their_own_service(compose):
    health = importlib.import_module("services.health")
    assert callable(health.main)
    for name, svc in _mada_services(compose).items():
        check = svc.get("healthcheck")
        assert check, f"{name} has no healthcheck"
        test = [str(a) for a in check["test"]]
        assert test[0] in ("CMD", "CMD-SHELL"), test
        assert "services.health" in test and test[test.index("services.health") - 1] == "-m", test
        assert test[-1] == name, f"{name}: the healthcheck asks for {test[-1]!r}"
        if "--timeout" in test:  # the token wait must end before docker gives up on the check
            assert float(test[test.index("--timeout") + 1]) < _seconds(check["timeout"]), test


def test_router_image_is_the_installed_zenoh(compose):
    routers = [s for s in compose["services"].values() if _is_router(s)]
    assert len(routers) == 1
    tag = routers[0]["image"].split(":", 1)[1]
    assert tag == importlib.metadata.version("eclipse-zenoh")


def test_router_config_is_mounted_from_config(compose):
    router = compose["services"]["router"]
    command = [str(a) for a in router["command"]]
    inside = Path(command[command.index("--config") + 1])
    mounts = [str(v).split(":") for v in router["volumes"]]
    host = [Path(h) / inside.relative_to(c) for h, c, *_ in mounts if inside.is_relative_to(c)]
    assert host, (inside, mounts)
    assert (REPO_ROOT / host[0]).is_file(), host[0]


def test_every_json5_config_loads_in_zenoh():
    zenoh = pytest.importorskip("zenoh")
    files = sorted((REPO_ROOT / "config").glob("*.json5"))
    assert files, "no JSON5 files in config/"
    for path in files:
        assert zenoh.Config.from_file(str(path)) is not None, path


def test_every_variable_has_a_default():
    """`docker compose up` with an empty environment must work: each ${VAR} carries a :-default."""
    refs = ENV_REF.findall(COMPOSE.read_text())
    assert refs
    bare = [name for name, default in refs if not default]
    assert not bare, bare


def test_simulator_command_parses_with_its_own_options(compose, monkeypatch):
    from services.cli import mission_config_from_args
    from services.service_base import ServiceParser, add_service_options
    from services.simulator.service import configure

    sim = compose["services"]["simulator"]
    for key, value in sim.get("environment", {}).items():
        monkeypatch.setenv(key, _with_defaults(value))
    argv = [_with_defaults(a) for a in sim["command"]][1:]
    parser = ServiceParser(prog="mada-simulator")
    add_service_options(parser)
    configure(parser)
    args = parser.parse_args(argv)
    assert args.map == "small" and args.seed == 0 and args.obstacles == 10 and args.strategy == "mada"
    assert args.connect == ["tcp/router:7447"] and str(args.recordings) == "/recordings"
    assert mission_config_from_args(args).obstacle_speed == "slow"


def test_dockerfile_copies_only_files_that_exist():
    missing = []
    for line in DOCKERFILE.read_text().splitlines():
        words = line.split()
        if words and words[0].upper() == "COPY" and not any(w.startswith("--from") for w in words):
            sources = [w for w in words[1:-1] if not w.startswith("--")]
            missing += [src for src in sources if not (REPO_ROOT / src).exists()]
    assert not missing, f"Dockerfile COPY of files not in the repo: {missing}"
