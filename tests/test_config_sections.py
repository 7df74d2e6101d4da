"""The mission configuration spelled once (issue 20): the components' own frozen configs are sections
of `MissionConfig`, and the CLI options, the `--config` keys and the sweep keys are derived from their
fields (`common.mission.config_keys`), with each default written once, in the field."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from common.errors import ConfigError
from common.experiments.grid import expand_runs, parse_experiment
from common.follower.paper import PaperFollowerConfig
from common.mission.config import BINDINGS, SECTIONS, MissionConfig, bound_keys
from common.mission.config_keys import config_keys

REPO_ROOT = Path(__file__).resolve().parents[1]


def _experiment(base: dict | None = None, grid: dict | None = None) -> dict:
    return {"name": "probe", "seeds": [0], "base": base or {}, "grid": grid or {}}


# -- defaults: one value everywhere ---------------------------------------------------------------
def test_every_key_defaults_to_its_field_and_the_options_agree():
    from services.commands.cli import parse_args
    from services.runtime.mission_options import mission_config_from_args

    flat = MissionConfig().to_flat()
    keys = config_keys()
    assert {k.key for k in keys} == set(flat)  # every field a key, the bound ones none
    for section, cls in SECTIONS:  # a section's default is the component's own default
        own = cls()
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            if key not in bound_keys():
                assert flat[key] == json.loads(json.dumps(getattr(own, f.name))), key
    for command in ("mission", "up"):
        assert mission_config_from_args(parse_args([command])) == MissionConfig()
    run = expand_runs(parse_experiment(_experiment()))[0]
    assert run.mission_config() == MissionConfig() and run.config == MissionConfig().to_dict()


def test_the_mission_sets_the_bound_fields_once():
    cfg = MissionConfig(o_th=0.3, safety_factor=2.0, memory_mode="keep_all", projection_s=1.5, dt_s=0.2,
                        visibility_range_m=7.0)
    assert (cfg.areas.o_th, cfg.areas.memory_mode, cfg.areas.projection_s) == (0.3, "keep_all", 1.5)
    assert cfg.areas.margin_m == 2.0 * cfg.robot.radius_m and cfg.sim.dt_s == 0.2
    assert cfg.high_level.visibility_range_m == 7.0 and cfg.high_level.v_max_mps == cfg.robot.v_max_mps
    data = cfg.to_dict()
    for section, name, _, _ in BINDINGS:  # not in the JSON: the value is spelled once, the mission's
        assert name not in data[section]
    assert MissionConfig.from_json(cfg.to_json()) == cfg


# -- a field added to a component is an option and a sweep key ----------------------------------
def test_a_field_added_to_a_component_config_is_an_option_and_a_sweep_key(tmp_path):
    """A copy of the code with one more field in the paper follower's own config (a real component):
    `mada mission --help` lists it with its default, `--config` and a sweep take it, nothing else edited."""
    for pkg in ("common", "services"):
        shutil.copytree(REPO_ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    paper = tmp_path / "common" / "follower" / "paper.py"
    source = paper.read_text()
    anchor = "class PaperFollowerConfig:\n"
    assert anchor in source
    field_line = "    probe_gain_x: float = 2.75  # a probe field, unitless\n"
    paper.write_text(source.replace(anchor, anchor + field_line))
    probe = textwrap.dedent("""
        import json
        from common.experiments.grid import expand_runs, parse_experiment
        from services.commands.cli import parse_args
        from services.runtime.mission_options import mission_config_from_args
        cfg = mission_config_from_args(parse_args(["mission", "--paper-follower.probe-gain-x", "3.5"]))
        exp = {"name": "p", "seeds": [0], "grid": {"paper_follower": {"probe_gain_x": [1.0, 2.0]}}}
        runs = expand_runs(parse_experiment(exp))
        print(json.dumps([cfg.paper_follower.probe_gain_x, [r.config["paper_follower"]["probe_gain_x"]
                          for r in runs], [dict(r.params) for r in runs]]))
    """)
    env = dict(os.environ, PYTHONPATH=str(tmp_path), PYTHONDONTWRITEBYTECODE="1")
    help_text = subprocess.run([sys.executable, "-m", "services.commands.cli", "mission", "--help"],
                               cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
                               check=True).stdout
    text = " ".join(help_text.split())
    assert "--paper-follower.probe-gain-x X a probe field, unitless (default: 2.75)" in text, text
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    value, swept, params = json.loads(out)
    assert value == 3.5 and swept == [1.0, 2.0]
    assert params == [{"paper_follower.probe_gain_x": 1.0}, {"paper_follower.probe_gain_x": 2.0}]


def test_section_keys_in_sweeps_and_config_files_as_dotted_keys_or_tables(tmp_path):
    from services.commands.cli import parse_args
    from services.runtime.mission_options import mission_config_from_args

    dotted = expand_runs(parse_experiment(_experiment(
        base={"dwa_follower.n_v": 9}, grid={"paper_follower.wall_saturation_m": [0.45, 0.6]})))
    tables = expand_runs(parse_experiment(_experiment(
        base={"dwa_follower": {"n_v": 9}}, grid={"paper_follower": {"wall_saturation_m": [0.45, 0.6]}})))
    assert [r.run_id for r in dotted] == [r.run_id for r in tables]
    assert [r.mission_config().paper_follower.wall_saturation_m for r in dotted] == [0.45, 0.6]
    assert dotted[0].mission_config().dwa_follower.n_v == 9
    file = tmp_path / "mission.toml"
    file.write_text('seed = 2\nsim.laser_beams = 360\n[paper_follower]\nmin_lookahead_m = 0.5\n')
    cfg = mission_config_from_args(parse_args(["up", "--config", str(file), "--sim.laser-beams", "180"]))
    assert (cfg.seed, cfg.sim.laser_beams, cfg.paper_follower.min_lookahead_m) == (2, 180, 0.5)  # option wins


def test_mada_up_passes_every_changed_option_to_the_simulator():
    from services.commands.cli import parse_args
    from services.runtime.mission_options import add_mission_options, mission_argv, mission_config_from_args

    args = parse_args(["up", "--seed", "3", "--fmm-corridor", "--safety-layer", "off", "--start", "1.5,2.5",
                       "--paper-follower.wall-saturation-m", "none", "--sim.still-s", "2,4.5",
                       "--tracking.gate-m", "0.7"])
    argv = mission_argv(args)
    assert "--map" not in argv and "--fmm-corridor" in argv  # defaults stay out; the switch is passed on
    import argparse

    sim = argparse.ArgumentParser()
    add_mission_options(sim)
    again = mission_config_from_args(sim.parse_args(argv))
    assert again == mission_config_from_args(args)
    assert again.paper_follower.wall_saturation_m is None and again.sim.still_s == (2.0, 4.5)


def test_the_stages_get_their_sections():
    from common.mission.follower_stage import FollowerStage
    from common.mission.planner_stage import PlannerStage
    from common.mission.setup import prepare_mission
    from common.mission.sim_side import SimulationSide

    cfg = MissionConfig.from_dict({"crowd": "reactive", "paper_follower.min_lookahead_m": 0.4,
                                   "people_safety.n_v": 5, "detection.min_points": 3, "tracking.gate_m": 0.6,
                                   "areas.min_area_m2": 0.02, "high_level.relook_s": 5.0,
                                   "sim.laser_beams": 360, "social_force.tau_s": 0.4, "obstacles": 2})
    setup = prepare_mission(cfg)
    follower = FollowerStage.for_mission(setup.plan, setup.cfg)
    assert follower._follower._cfg == cfg.paper_follower and follower.safety.config == cfg.people_safety
    per = setup.perception_config()
    assert (per.detection, per.tracking, per.areas) == (cfg.detection, cfg.tracking, cfg.areas)
    planner = PlannerStage(setup.plan, setup.target, setup.cfg, visibility_range_m=setup.visibility_range_m)
    assert planner._strategy._high.config.relook_s == 5.0
    side = SimulationSide(setup)
    assert side.sim.cfg == cfg.sim and side.sim.crowd.social == cfg.social_force


# -- bad input: one clear line -------------------------------------------------------------------
@pytest.mark.parametrize(
    "data, needle",
    [({"areas.o_th": 0.2}, "the mission sets it from o_th"),
     ({"areas": {"margin_m": 0.5}}, "safety_factor x robot.radius_m"),
     ({"paper_follower.wall_saturation": 0.5}, "did you mean 'paper_follower.wall_saturation_m'"),
     ({"dwa_follower.n_v": "many"}, "dwa_follower.n_v must be an integer"),
     ({"dwa_follower.n_v": 1}, "dwa_follower: dwa.n_v must be an integer >= 2"),
     ({"sim.still_s": [3.0]}, "still_s"), ({"robot": {"radius_m": -1}}, "robot.radius_m"),
     ({"max_time_s": 10**400}, "max-time-s must be a positive number")],
)
def test_bad_values_are_one_config_error(data, needle):
    with pytest.raises(ConfigError) as err:
        MissionConfig.from_dict(data)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_an_old_flat_mission_json_still_reads():
    old = {"map": "small", "strategy": "mada", "follower": "paper", "obstacles": 10, "obstacle_speed": "slow",
           "seed": 3, "max_time_s": 600.0, "dt_s": 0.1, "replan_period_s": 0.5, "o_th": 0.1,
           "safety_factor": 1.5, "memory_mode": "forget_empty_areas", "projection_s": 0.0,
           "visibility_range_m": 30.0, "start": [1.0, 2.0, 0.0], "fmm_window_m": 5.0, "fmm_corridor": False,
           "blocked_wait_s": 40.0, "stuck_window_s": 60.0, "safety_layer": True, "crowd": "paper",
           "attentiveness": 1.0, "robot": dataclasses.asdict(MissionConfig().robot)}
    cfg = MissionConfig.from_json(json.dumps(old))
    assert cfg.seed == 3 and cfg.start == (1.0, 2.0, 0.0) and cfg.paper_follower == PaperFollowerConfig()


@pytest.mark.parametrize(
    "args, needle",
    [(["--dwa-follower.n-v", "1"], "dwa.n_v must be an integer >= 2"),
     (["--paper-follower.min-lookahead-m", "far"], "--paper-follower.min-lookahead-m"),
     (["--sim.still-s", "a,b"], "--sim.still-s"), (["--dt-s", "0"], "--dt-s"),
     (["--high-level.partition-order", "random"], "partition_order")],
)
def test_a_bad_section_option_is_one_line(args, needle, tmp_path, run_mada):
    from tests.test_cli import assert_user_error

    proc = run_mada(["mission", *args, "--max-time", "1", "--no-rrd", "--out", tmp_path], timeout_s=60)
    line = assert_user_error(proc)
    assert needle in line, line


def test_a_bound_key_in_a_config_file_or_a_sweep_is_one_line(tmp_path, run_mada):
    from tests.test_cli import assert_user_error

    file = tmp_path / "mission.toml"
    file.write_text("[areas]\no_th = 0.3\n")
    proc = run_mada(["mission", "--config", file, "--no-rrd", "--out", tmp_path], timeout_s=60)
    line = assert_user_error(proc)
    assert "areas.o_th" in line and "o_th" in line, line
    with pytest.raises(ConfigError, match=r"sim\.dt_s is not a setting of its own"):
        parse_experiment(_experiment(grid={"sim.dt_s": [0.1, 0.2]}))
    with pytest.raises(ConfigError, match=r"did you mean 'tracking\.gate_m'"):
        parse_experiment(_experiment(base={"tracking.gate": 0.5}))


def test_a_config_file_counts_in_a_service_parser_and_options_given_win(tmp_path):
    """The simulator's parser does not take the file's values as its defaults (`mada` does): the file
    still counts, for every option not on the command line, even one given with its default value."""
    import argparse

    from services.runtime.mission_options import add_mission_options, mission_config_from_args

    file = tmp_path / "mission.toml"
    file.write_text('seed = 5\nmax_time_s = 2\nsafety_layer = false\nstart = [3.0, 2.2, 0.0]\n'
                    '[tracking]\ngate_m = 0.6\n')
    sim = argparse.ArgumentParser()
    add_mission_options(sim)
    cfg = mission_config_from_args(sim.parse_args(["--config", str(file), "--seed", "0"]))
    assert (cfg.seed, cfg.max_time_s, cfg.safety_layer, cfg.start) == (0, 2.0, False, (3.0, 2.2, 0.0))
    assert cfg.tracking.gate_m == 0.6


def test_section_options_reach_every_service_of_mada_up(tmp_path):
    """`mada up` with component options gives the same mission as `mada mission` with them (the
    sections travel in the mission JSON), and another one than without them."""
    import numpy as np

    args = ["--map", "small", "--seed", "3", "--max-time", "8", "--no-rrd", "--quiet"]
    sections = ["--sim.laser-beams", "360", "--paper-follower.min-lookahead-m", "0.6",
                "--tracking.gate-m", "0.7", "--high-level.relook-s", "5"]
    from services.commands.cli import main

    trajectories = {}
    proc = subprocess.run([sys.executable, "-m", "services.commands.cli", "up", *args, *sections,
                           "--out", str(tmp_path / "up")],
                          capture_output=True, text=True, timeout=300, cwd=REPO_ROOT)
    assert proc.returncode == 0, proc.stderr
    # the in-process missions through the same command line (`mada mission`'s parser and runner)
    for name, argv in {"mission": ["mission", *args, *sections], "default": ["mission", *args]}.items():
        assert main([*argv, "--out", str(tmp_path / name)]) == 0
    for name in ("up", "mission", "default"):
        trajectories[name] = np.loadtxt(tmp_path / name / "trajectory.csv", delimiter=",", skiprows=1)
    assert np.array_equal(trajectories["up"], trajectories["mission"])
    assert not np.array_equal(trajectories["mission"], trajectories["default"])
