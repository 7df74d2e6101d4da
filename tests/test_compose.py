"""The deployment files, validated without Docker (it cannot run here).

docker-compose.yml must satisfy the compose-spec schema; each service's command must be a
console script of pyproject.toml whose target imports; the healthchecks must call the
importable `services.runtime.health`; the router image must be the installed Zenoh version; every
Zenoh JSON5 config must load; the simulator's compose command must parse with its own options.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import pwd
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


def _service_of(svc: dict) -> str:
    """The mada service a compose service runs: `mada-planner` -> planner."""
    command = svc["command"]
    argv = shlex.split(command) if isinstance(command, str) else [str(a) for a in command]
    return argv[0].removeprefix("mada-")


def test_healthchecks_read_their_own_service_heartbeat(compose):
    """Cheap probes: the heartbeat file the service writes (MADA_HEARTBEAT), no zenoh session."""
    health = importlib.import_module("services.runtime.health")
    assert callable(health.main)
    for name, svc in _mada_services(compose).items():
        check = svc.get("healthcheck")
        assert check, f"{name} has no healthcheck"
        test = [str(a) for a in check["test"]]
        assert test[0] in ("CMD", "CMD-SHELL"), test
        module = "services.runtime.health"
        assert module in test and test[test.index(module) - 1] == "-m", test
        assert test[-1] == _service_of(svc), f"{name}: the healthcheck asks for {test[-1]!r}"
        assert "--heartbeat" in test, f"{name}: the healthcheck would open a zenoh session per probe"
        assert test[test.index("--heartbeat") + 1] == svc["environment"]["MADA_HEARTBEAT"], name
        max_age = float(test[test.index("--max-age") + 1])
        assert max_age >= 3 * 2.0, f"{name}: --max-age {max_age} is within a few heartbeats (every 2 s)"


def test_the_router_healthcheck_is_a_tcp_connect_and_services_wait_for_it(compose):
    router = compose["services"]["router"]
    test = " ".join(str(a) for a in router["healthcheck"]["test"])
    assert "7447" in test and "zenoh" not in test, test  # a connect to the port, no session
    for name, svc in _mada_services(compose).items():
        assert svc["depends_on"]["router"]["condition"] == "service_healthy", name


def test_the_heartbeat_check(tmp_path):
    from services.runtime.health import heartbeat_ok

    beat = tmp_path / "beat"
    assert not heartbeat_ok(beat, "planner", 10.0)[0]  # no file yet
    beat.write_text("planner 1000.0\n")
    assert heartbeat_ok(beat, "planner", 10.0, now_s=1005.0)[0]
    assert not heartbeat_ok(beat, "planner", 10.0, now_s=1011.0)[0]  # stale
    assert not heartbeat_ok(beat, "perception", 10.0, now_s=1005.0)[0]  # someone else's
    beat.write_text("garbage")
    assert not heartbeat_ok(beat, "planner", 10.0)[0]


def test_router_image_is_the_installed_zenoh(compose):
    routers = [s for s in compose["services"].values() if _is_router(s)]
    assert len(routers) == 1
    tag = routers[0]["image"].split(":", 1)[1]
    assert tag == importlib.metadata.version("eclipse-zenoh")


def _router_render_script(router: dict) -> str:
    """The router's entrypoint script, `$$` unescaped as compose passes it to the shell."""
    entry = [str(a) for a in router["entrypoint"]]
    assert entry[:2] == ["/bin/sh", "-c"], entry
    return entry[2].replace("$$", "$")


def test_router_config_is_mounted_from_config(compose):
    """The router's --config is the ACL template of ./config rendered by its entrypoint."""
    router = compose["services"]["router"]
    command = [str(a) for a in router["command"]]
    rendered = command[command.index("--config") + 1]
    script = _router_render_script(router)
    template = Path(re.search(r"sed \S+ (\S+) > (\S+)", script).group(1))
    assert re.search(r"sed \S+ (\S+) > (\S+)", script).group(2) == rendered
    mounts = [str(v).split(":") for v in router["volumes"]]
    host = [Path(h) / template.relative_to(c) for h, c, *_ in mounts if template.is_relative_to(c)]
    assert host, (template, mounts)
    assert (REPO_ROOT / host[0]) == REPO_ROOT / "config" / "router-acl.json5"
    assert router["environment"]["MADA_ROBOT"] == compose["x-service"]["environment"]["MADA_ROBOT"]


def test_the_router_renders_the_acl_for_its_robot_like_mada_up(compose, tmp_path):
    """The compose router's sed gives the same ACL as services.commands.access.render_acl (used by `mada up
    --realtime` and the ACL tests); a robot name that is not one key chunk is refused."""
    from services.commands.access import render_acl

    script = _router_render_script(compose["services"]["router"])
    script = script[: script.index("if [ -x /entrypoint.sh ]")]  # render only, start no router
    out = tmp_path / "router-acl.json5"
    script = script.replace("/config/router-acl.json5", str(REPO_ROOT / "config" / "router-acl.json5"))
    script = script.replace("/tmp/router-acl.json5", str(out))

    def render(robot: str) -> subprocess.CompletedProcess:
        env = {"MADA_ROBOT": robot, "PATH": os.environ["PATH"]}
        return subprocess.run(["sh", "-c", script, "router"], env=env, capture_output=True, text=True,
                              timeout=30, check=False)

    for robot in ("r-1_B", "robot"):
        proc = render(robot)
        assert proc.returncode == 0, proc.stderr
        assert out.read_text() == render_acl(robot)
        assert f'"mada/{robot}/cmd_vel"' in out.read_text() and "@ROBOT@" not in out.read_text()
    for bad in ("", "a/b", "a*", "x" * 65, "a b"):
        proc = render(bad)
        assert proc.returncode == 2 and "MADA_ROBOT" in proc.stderr, (bad, proc.stderr)


def test_every_json5_config_loads_in_zenoh():
    zenoh = pytest.importorskip("zenoh")
    files = sorted((REPO_ROOT / "config").glob("*.json5"))
    assert files, "no JSON5 files in config/"
    for path in files:
        assert zenoh.Config.from_file(str(path)) is not None, path


def test_every_variable_has_a_default():
    """`docker compose up` with an empty environment must work: each ${VAR} carries a :-default."""
    text = COMPOSE.read_text()
    refs = ENV_REF.findall(text)
    assert refs
    bare = [mt.group(1) for mt in ENV_REF.finditer(text) if ":-" not in mt.group(0)]
    assert not bare, bare


def test_simulator_command_parses_with_its_own_options(compose, monkeypatch):
    from services.runtime.mission_options import mission_config_from_args
    from services.runtime.service_base import ServiceParser, add_service_options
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
    assert args.mission_id is None and not args.resume  # each `docker compose up` is a new mission
    assert str(args.state_dir) == "/state"


def test_every_service_can_stream_to_a_viewer_on_the_host(compose, monkeypatch):
    """MADA_VIEWER (empty by default: recordings) reaches every service, and host.docker.internal
    names the host from a container, where `rerun` listens for a live view."""
    from services.runtime.service_base import ServiceParser, add_service_options

    for name, svc in _mada_services(compose).items():
        assert svc["environment"]["MADA_VIEWER"] == "${MADA_VIEWER:-}", name
        assert "host.docker.internal:host-gateway" in svc.get("extra_hosts", []), name
    url = "rerun+http://host.docker.internal:9876/proxy"
    for value, expected in (("", None), (url, url)):
        monkeypatch.setenv("MADA_VIEWER", value)
        parser = ServiceParser(prog="mada-planner")
        add_service_options(parser)
        assert parser.parse_args([]).viewer == expected


def test_bridge_command_parses_and_runs_the_planning_services_in_real_time(compose, monkeypatch):
    from services.bridge.service import bridge_config, configure
    from services.runtime.service_base import ServiceParser, add_service_options

    services = compose["services"]
    bridge = services["bridge"]
    assert bridge["profiles"] == ["hardware"]
    for name in bridge["depends_on"]:
        if name != "router":
            dep = services[name]
            assert dep["profiles"] == ["hardware"] and dep["environment"]["MADA_REALTIME"] == "1", name
    assert {_service_of(services[n]) for n in bridge["depends_on"] if n != "router"} == {
        "perception", "planner", "follower"}
    for key, value in bridge["environment"].items():
        monkeypatch.setenv(key, _with_defaults(value))
    parser = ServiceParser(prog="mada-bridge")
    add_service_options(parser)
    configure(parser)
    args = parser.parse_args([_with_defaults(a) for a in bridge["command"]][1:])
    cfg, _, map_file = bridge_config(args)
    assert args.realtime and map_file is None and cfg.ros_prefix == "" and cfg.laser_from_tf
    maps = [_with_defaults(v).split(":") for v in bridge["volumes"] if str(v).endswith(":/maps:ro")]
    assert maps and (REPO_ROOT / maps[0][0]).is_dir()  # a folder of the clone: no ./maps needed


def test_the_services_run_as_the_owner_of_their_secret(compose):
    """The image's entrypoint (services/runtime/container.py) and the folders it hands to the host user."""
    text = DOCKERFILE.read_text()
    assert 'ENTRYPOINT ["python", "-m", "services.runtime.container"]' in text
    for name, svc in _mada_services(compose).items():
        env = svc["environment"]
        writable = set(env["MADA_WRITABLE"].split(":"))
        mounted = {str(v).split(":")[1] for v in svc["volumes"] if not str(v).endswith(":ro")}
        assert mounted <= writable, (name, mounted, writable)
        assert env["MADA_ZENOH_CONFIG"] == "/run/secrets/zenoh_client.json5", name
        key = env["MADA_STATE_KEY_FILE"]  # the snapshots' key: a secret, not in the state folder
        assert key.startswith("/run/secrets/") and not key.startswith(env["MADA_STATE_DIR"]), name
        targets = {s["target"] for s in svc["secrets"]}
        assert targets == {"zenoh_client.json5", "state.key"}, (name, targets)


def test_dockerfile_installs_the_dependencies_before_the_sources():
    text = DOCKERFILE.read_text().splitlines()
    lines = [ln.split() for ln in text if ln.strip() and not ln.startswith("#")]
    assert lines[0][:2] == ["ARG", "BASE_IMAGE=python:3.11-slim"] and lines[1] == ["FROM", "${BASE_IMAGE}"]
    copies = [i for i, w in enumerate(lines) if w[0] == "COPY"]
    runs = [i for i, w in enumerate(lines) if w[0] == "RUN"]
    assert lines[copies[0]][1:3] == ["pyproject.toml", "constraints.txt"]
    assert runs[0] < copies[1], "the dependency layer must come before the sources are copied"


def test_dockerfile_copies_only_files_that_exist():
    missing = []
    for line in DOCKERFILE.read_text().splitlines():
        words = line.split()
        if words and words[0].upper() == "COPY" and not any(w.startswith("--from") for w in words):
            sources = [w for w in words[1:-1] if not w.startswith("--")]
            missing += [src for src in sources if not (REPO_ROOT / src).exists()]
    assert not missing, f"Dockerfile COPY of files not in the repo: {missing}"


# -- the image's entrypoint and the mission choice, without Docker --------------------------------
def test_the_entrypoint_takes_the_secret_owner_and_hands_over_the_folders(tmp_path):
    from services.runtime.container import prepare_dirs, run_as

    secret = tmp_path / "zenoh_client.json5"
    secret.write_text("{}")
    secret.chmod(0o600)
    who = run_as({"MADA_RUN_AS_OWNER_OF": str(secret)})
    assert (who.uid, who.gid) == (secret.stat().st_uid, secret.stat().st_gid)
    assert prepare_dirs([tmp_path / "new" / "state"], who) == []  # created, already theirs
    if os.geteuid() != 0:
        pytest.skip("the hand-over of a folder to another uid needs root")
    os.chown(secret, 1234, 1234)
    other = run_as({"MADA_RUN_AS_OWNER_OF": str(secret)})
    assert (other.uid, other.gid) == (1234, 1234)
    docker_made = tmp_path / "recordings"
    docker_made.mkdir()
    (docker_made / "inside").mkdir()
    assert prepare_dirs([docker_made], other)
    assert docker_made.stat().st_uid == 1234 and (docker_made / "inside").stat().st_uid == 0  # not recursive
    env = dict(os.environ, MADA_RUN_AS_OWNER_OF=str(secret), MADA_WRITABLE=str(tmp_path / "out"))
    argv = [sys.executable, "-m", "services.runtime.container", "sh", "-c", "id -u; id -g; echo $HOME"]
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    try:
        home = pwd.getpwuid(1234).pw_dir
    except KeyError:
        home = "/tmp"  # no passwd entry (the usual case in the image): HOME=/tmp
    assert proc.stdout.split() == ["1234", "1234", home], proc.stdout
    assert (tmp_path / "out").stat().st_uid == 1234
    assert "running sh as uid 1234:1234, the owner of" in proc.stderr


def test_each_start_is_a_new_mission_unless_one_was_interrupted_or_resume_is_asked(tmp_path):
    from common.errors import UserInputError
    from services.runtime.checkpoint import choose_mission, read_marker, write_marker

    ids = iter(f"m{i}" for i in range(10))

    def choose(requested=None, resume=False):
        return choose_mission(tmp_path, requested, resume=resume, new_id=lambda: next(ids)).mission_id

    assert choose() == "m0"  # nothing there: new
    with pytest.raises(UserInputError, match="no mission to resume"):
        choose(resume=True)
    write_marker(tmp_path, "m0", "running")
    assert choose() == "m0"  # the simulator died mid-mission: its restart resumes it
    write_marker(tmp_path, "m0", "ended", "complete")
    assert choose() == "m1"  # the next `docker compose up`: a new mission
    with pytest.raises(UserInputError, match="ended"):
        choose(resume=True)
    with pytest.raises(UserInputError, match="already ended"):
        choose("m0")  # an ended mission is not replayed
    write_marker(tmp_path, "s1", "ended", "stopped")  # Ctrl-C
    assert choose() == "m2"
    assert choose(resume=True) == "s1"  # MADA_RESUME=1
    assert choose("given") == "given"
    assert read_marker(tmp_path) == {"mission_id": "s1", "state": "ended", "end_reason": "stopped"}
    assert choose_mission(None, None, resume=False, new_id=lambda: "x").mission_id == "x"  # no state dir


def test_the_robot_bridge_template_is_a_loadable_zenoh_config(tmp_path):
    zenoh = pytest.importorskip("zenoh")
    text = (REPO_ROOT / "config" / "ros2dds-bridge.json5.in").read_text()
    assert "@ENDPOINT@" in text and "@PASSWORD@" in text
    conf = tmp_path / "ros2dds.json5"
    conf.write_text(text.replace("@ENDPOINT@", "tcp/10.0.0.2:7447").replace("@PASSWORD@", "pw"))
    loaded = zenoh.Config.from_file(str(conf))
    assert json.loads(loaded.get_json("transport/auth/usrpwd/user")) == "ros2dds"
    assert json.loads(loaded.get_json("connect/endpoints")) == ["tcp/10.0.0.2:7447"]
    assert "/cmd_vel" in json.loads(loaded.get_json("plugins/ros2dds/allow/subscribers"))
