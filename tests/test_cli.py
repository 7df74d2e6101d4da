"""The `mada` command line as a user meets it: real processes, real files.

Bad input (missing or malformed files, bad options, a start off the map or on a wall) must
give exit code 2 and exactly one line on stderr, never a traceback. Good input must write
the outputs of a mission (summary.json with the metrics of MADA Sec. 8.1.4, mission.rrd,
summary.png, trajectory.csv) and of the offline stage (Sec. 6: offline.json, offline.png).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from common.maps.scenario import load_scenario
from common.mission.config import MissionConfig
from common.mission.runner import run_mission
from common.mission.summary import comparable
from common.offline.distance import static_distance_m
from common.robot import RobotConfig

SUMMARY_FIELDS = (
    "map", "strategy", "seed", "obstacles", "end_reason", "monitored_ratio", "collided", "path_length_m",
    "mission_time_s", "min_obstacle_distance_m", "mean_obstacle_distance_m", "planning_ms", "steps",
    "wall_time_s",
)
END_REASONS = {"complete", "collision", "timeout", "stuck"}
RRD_ENTITIES = (
    "/world/map", "/world/robot", "/world/planner/path", "/metrics/monitored_ratio",
    "/world/robot/laser/scan",
)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_user_error(proc, *, prefix: str = "mada") -> str:
    """Exit code 2, one non-empty stderr line `<prefix>...: error: ...`, no traceback anywhere."""
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert line.strip() and line.startswith(prefix), line
    assert ": error: " in line and line.split(": error: ", 1)[1].strip(), line
    return line


def near_wall_start() -> str:
    """A free cell of `small` too close to a wall for the robot disc (free, but not C-space)."""
    grid = load_scenario("small").grid
    d = static_distance_m(grid)
    rows, cols = np.nonzero(grid.free & (d > 0) & (d < 0.5 * RobotConfig().radius_m))
    x, y = grid.points_from_cells(np.array([[rows[0], cols[0]]]))[0]
    return f"{x:.3f},{y:.3f}"


# -- bad input -----------------------------------------------------------------------------------
def _bad_files(tmp: Path) -> dict[str, Path]:
    bad_yaml = tmp / "bad.yaml"
    bad_yaml.write_text("image: [unclosed\nresolution: fast\n")
    no_image = tmp / "no_image.yaml"
    no_image.write_text(
        "image: missing.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    bad_toml = tmp / "bad.toml"
    bad_toml.write_text('name = "unterminated\nmap = \n')
    return {"bad_yaml": bad_yaml, "no_image": no_image, "bad_toml": bad_toml}


BAD_MISSION_ARGS = {
    "missing map file": (["--map", "{tmp}/nowhere.yaml"], "does not exist"),
    "malformed map yaml": (["--map", "{bad_yaml}"], "bad.yaml"),
    "yaml image missing": (["--map", "{no_image}"], "missing.pgm"),
    "malformed scenario toml": (["--map", "{bad_toml}"], "TOML"),
    "not a map": (["--map", "{tmp}"], "neither"),
    "unknown strategy": (["--strategy", "zigzag"], "zigzag"),
    "unknown follower": (["--follower", "zigzag"], "zigzag"),
    "negative obstacles": (["--obstacles", "-3"], "--obstacles"),
    "non-numeric seed": (["--seed", "abc"], "--seed"),
    "o-th above one": (["--o-th", "2"], "--o-th"),
    "zero max time": (["--max-time", "0"], "--max-time"),
    "negative safety factor": (["--safety-factor", "-1"], "safety-factor"),
    "start outside the map": (["--start", "500,500"], "outside"),
    "start on a wall": (["--start", "0,0"], "free cell"),
    "start where the robot does not fit": (["--start", "{near_wall}"], "wall"),
    "malformed start": (["--start", "1,2,3,4"], "x,y"),
    "unknown option": (["--warp-drive"], "--warp-drive"),
}


@pytest.mark.parametrize("case", sorted(BAD_MISSION_ARGS))
def test_mission_bad_input_is_one_line_exit_2(case, tmp_path, run_mada):
    args, needle = BAD_MISSION_ARGS[case]
    subst = {k: str(v) for k, v in _bad_files(tmp_path).items()}
    subst["tmp"] = str(tmp_path)
    if any("{near_wall}" in a for a in args):
        subst["near_wall"] = near_wall_start()
    args = [a.format(**subst) for a in args]
    out = tmp_path / "out"
    proc = run_mada(["mission", *args, "--max-time", "5", "--no-rrd", "--out", out], timeout_s=60)
    line = assert_user_error(proc)
    assert needle in line, line
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["frobnicate"], "frobnicate"),
        (["offline", "--map", "{tmp}/nowhere.yaml"], "does not exist"),
        (["offline", "--map", "{bad_toml}"], "TOML"),
        (["offline", "--out", "{file}"], "output folder"),
        (["mission", "--out", "{file}/sub", "--max-time", "1"], "output folder"),
    ],
    ids=["unknown subcommand", "offline missing map", "offline bad toml",
         "offline out is a file", "mission out under a file"],
)
def test_other_bad_input_is_one_line_exit_2(args, needle, tmp_path, run_mada):
    subst = {k: str(v) for k, v in _bad_files(tmp_path).items()}
    subst["tmp"] = str(tmp_path)
    (tmp_path / "a_file").write_text("not a folder\n")
    subst["file"] = str(tmp_path / "a_file")
    line = assert_user_error(run_mada([a.format(**subst) for a in args], timeout_s=60))
    assert needle in line, line


# -- good input ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_mission(tmp_path_factory, run_mada) -> Path:
    out = tmp_path_factory.mktemp("mission") / "out"
    proc = run_mada(["mission", "--max-time", "10", "--seed", "0", "--out", out], timeout_s=180)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    return out


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_summary_json_has_every_field(short_mission):
    s = _summary(short_mission)
    missing = [k for k in SUMMARY_FIELDS if k not in s]
    assert not missing, missing
    assert s["map"] == "small" and s["strategy"] == "mada" and s["seed"] == 0 and s["obstacles"] == 10
    assert s["end_reason"] in END_REASONS
    assert 0.0 < s["monitored_ratio"] <= 1.0
    assert s["collided"] is (s["end_reason"] == "collision")
    assert s["path_length_m"] >= 0.0 and math.isfinite(s["path_length_m"])
    assert s["end_reason"] != "timeout" or s["mission_time_s"] == pytest.approx(10.0)
    assert s["mission_time_s"] <= 10.0 + 1e-6
    assert s["steps"] == round(s["mission_time_s"] / 0.1)
    assert s["path_length_m"] <= 0.5 * s["mission_time_s"] + 1e-6  # never faster than v_max
    dmin, dmean = s["min_obstacle_distance_m"], s["mean_obstacle_distance_m"]
    assert dmin is not None and dmean is not None and 0.0 <= dmin <= dmean
    pm = s["planning_ms"]
    assert {"p50", "p95", "max"} <= set(pm)
    assert 0.0 < pm["p50"] <= pm["p95"] <= pm["max"]
    assert s["wall_time_s"] > 0.0


def test_trajectory_csv_has_one_row_per_step(short_mission):
    s = _summary(short_mission)
    with (short_mission / "trajectory.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "x_m", "y_m", "yaw_rad"]
    data = np.array(rows[1:], dtype=np.float64)
    assert data.shape == (s["steps"] + 1, 4)
    assert np.all(np.isfinite(data))
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(s["mission_time_s"])
    assert np.all(np.diff(data[:, 0]) > 0)
    assert np.hypot(*np.diff(data[:, 1:3], axis=0).T).sum() == pytest.approx(s["path_length_m"], abs=1e-3)


def test_trajectory_and_summary_match_the_in_process_runner(short_mission):
    """The CLI is a thin shell: the same config in process gives the same metrics and path, bit for bit."""
    result = run_mission(MissionConfig(max_time_s=10.0, seed=0))
    assert comparable(result.summary) == comparable(_summary(short_mission))
    csv_traj = np.loadtxt(short_mission / "trajectory.csv", delimiter=",", skiprows=1)
    assert np.array_equal(csv_traj, result.trajectory)


def _rrd_chunks(path: Path):
    import rerun.chunk

    return rerun.chunk.RrdReader(str(path)).stream().to_chunks()


def test_mission_rrd_holds_the_world_and_metrics(short_mission):
    s = _summary(short_mission)
    chunks = _rrd_chunks(short_mission / "mission.rrd")
    entities = {str(c.entity_path) for c in chunks}
    missing = [e for e in RRD_ENTITIES if e not in entities]
    assert not missing, (missing, sorted(entities))
    robot_rows = sum(c.num_rows for c in chunks if str(c.entity_path) == "/world/robot")
    assert robot_rows == s["steps"]
    ratios = [
        v[0]
        for c in chunks
        if str(c.entity_path) == "/metrics/monitored_ratio"
        for v in c.to_record_batch().column("Scalars:scalars").to_pylist()
    ]
    assert len(ratios) == s["steps"]
    assert np.all(np.diff(ratios) >= 0.0)  # observed cells are never unobserved
    assert ratios[-1] == pytest.approx(s["monitored_ratio"], abs=1e-5)


def test_summary_png_is_a_real_figure(short_mission):
    path = short_mission / "summary.png"
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        w, h = im.size
        assert 400 <= w <= 4000 and 300 <= h <= 4000
        colours = im.convert("RGB").getcolors(1 << 24)
    assert colours is not None and len(colours) > 20  # not a blank canvas


def test_no_rrd_writes_no_recording(tmp_path, run_mada):
    out = tmp_path / "out"
    proc = run_mada(["mission", "--max-time", "2", "--no-rrd", "--quiet", "--out", out], timeout_s=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(out / "summary.json")
    assert (out / "summary.json").is_file() and (out / "trajectory.csv").is_file()
    assert not list(out.glob("*.rrd"))


def test_offline_writes_partitions_and_graph(tmp_path, run_mada):
    out = tmp_path / "off"
    proc = run_mada(["offline", "--map", "small", "--out", out], timeout_s=120)
    assert proc.returncode == 0, proc.stderr
    plan = json.loads((out / "offline.json").read_text())
    parts, edges = plan["partitions"], plan["edges"]
    assert len(parts) == plan["n_partitions"] > 10
    assert len(edges) == plan["n_edges"] >= len(parts) - 1  # a connected map needs P-1 edges at least
    h, w = plan["shape_rc"]
    for p in parts:
        x, y = p["point_xy_m"]
        r, c = p["point_rc"]
        assert 0 <= r < h and 0 <= c < w and math.isfinite(x) and math.isfinite(y)
        assert p["cell_count"] > 0
    ids = {p["id"] for p in parts}
    for e in edges:
        assert e["i"] < e["j"] and {e["i"], e["j"]} <= ids
        assert e["d_ij_m"] > 0 and e["cost_s"] == pytest.approx(e["d_ij_m"] / plan["v_max_mps"])
    assert (out / "offline.png").read_bytes()[:8] == PNG_MAGIC
    with Image.open(out / "offline.png") as im:
        assert im.size[0] >= 400 and im.size[1] >= 300


@pytest.mark.parametrize("name", ["depot", "tb3_sandbox"])
def test_real_ros_maps_run_a_short_mission(name, ros_maps_dir, tmp_path, run_mada):
    yaml_path = ros_maps_dir / f"{name}.yaml"
    if not yaml_path.is_file():
        pytest.skip(f"{yaml_path} is absent")
    out = tmp_path / name
    args = ["mission", "--map", yaml_path, "--max-time", "10", "--no-rrd", "--out", out]
    proc = run_mada(args, timeout_s=180)
    assert proc.returncode == 0, proc.stderr
    s = _summary(out)
    assert s["map"] == name
    assert s["end_reason"] in END_REASONS
    assert 0.0 < s["monitored_ratio"] <= 1.0
    assert s["steps"] >= 1 and (out / "summary.png").is_file()
    traj = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert traj.shape == (s["steps"] + 1, 4)


# -- a CLI that explains itself (issue 21) --------------------------------------------------------
def test_version_names_mada_and_its_stack(run_mada):
    proc = run_mada(["--version"], timeout_s=60)
    assert proc.returncode == 0, proc.stderr
    line = proc.stdout.strip()
    assert line.startswith("mada 0.") and "rerun-sdk 0.41" in line and "eclipse-zenoh 1.10" in line, line


def test_bare_mada_prints_usage(run_mada):
    proc = run_mada([], timeout_s=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    for command in ("mission", "up", "offline", "bench", "sweep"):
        assert command in proc.stdout, proc.stdout


def test_mission_help_names_every_strategy_and_follower_with_defaults(run_mada):
    from common.defaults import MEMORY_MODES
    from common.follower import FOLLOWERS
    from common.planning.strategies import STRATEGIES

    text = " ".join(run_mada(["mission", "--help"], timeout_s=60).stdout.split())
    for name in (*STRATEGIES, *FOLLOWERS, *MEMORY_MODES, "--config", "--connect", "--spawn"):
        assert name in text, name
    assert "(default: mada)" in text and "(default: paper)" in text and "(default: 600.0)" in text


@pytest.mark.parametrize(
    "args, hint",
    [(["misson"], "did you mean 'mission'?"), (["mission", "--strategy", "mdaa"], "did you mean 'mada'?"),
     (["mission", "--seeed", "3"], "did you mean '--seed'?"), (["up", "--follower", "dwaa"], "'dwa'"),
     (["mission", "--timeout", "9"], "--timeout is an option of 'mada up'")],
    ids=["command", "choice", "option", "up choice", "another command's option"],
)
def test_a_mistyped_word_gets_a_suggestion(args, hint, run_mada):
    line = assert_user_error(run_mada(args, timeout_s=60))
    assert hint in line, line


def test_config_file_sets_the_mission_and_options_win(tmp_path, run_mada):
    cfg = tmp_path / "mission.toml"
    cfg.write_text('map = "small"\nseed = 2\nmax_time_s = 3.0\nobstacles = "dense"\no_th = 0.2\n'
                   'replan_period_s = 1.0\n')
    out = tmp_path / "out"
    proc = run_mada(["mission", "--config", cfg, "--seed", "4", "--no-rrd", "--out", out], timeout_s=120)
    assert proc.returncode == 0, proc.stderr
    s = _summary(out)
    assert s["seed"] == 4 and s["mission_time_s"] <= 3.0 + 1e-9  # the option wins, the file sets the rest
    assert s["o_th"] == 0.2 and s["obstacles"] == load_scenario("small").obstacle_presets["dense"]
    from services.commands.cli import parse_args
    from services.runtime.mission_options import mission_config_from_args

    args = parse_args(["up", "--config", str(cfg), "--max-time", "5"])
    mission = mission_config_from_args(args)
    assert mission.replan_period_s == 1.0 and mission.seed == 2 and mission.max_time_s == 5.0  # no option
    assert "mission" in proc.stderr and "ETA" in proc.stderr  # the progress line (not a terminal: lines)
    assert "monitored" in proc.stderr.splitlines()[-1]  # the end line
    bad = tmp_path / "bad.toml"
    bad.write_text("max_time = 3\n")
    line = assert_user_error(run_mada(["mission", "--config", bad, "--no-rrd", "--out", out], timeout_s=60))
    assert "max_time" in line and "max_time_s" in line, line  # unknown key, with a suggestion


def test_format_progress():
    from services.commands.progress import format_progress

    line = format_progress(sim_s=30.0, max_s=120.0, monitored=0.25, wall_s=10.0, label="mission x")
    assert line.startswith("mission x:") and "30.0 / 120 s" in line and "25.0 %" in line
    assert "3.0x real time" in line and "ETA 30 s" in line
