"""`mada mission` and `mada offline`: the in-process commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from common.mission.runner import MissionResult, run_mission
from services.runtime.output_files import check_writable, write_atomic, write_summary, write_trajectory


def prepare_out_dir(out: Path) -> None:
    """Create the output folder and write a probe file in it before any work, so a bad or
    read-only --out fails at once as a user error (not after the whole mission)."""
    check_writable(out, "output folder")


def write_outputs(result: MissionResult, out: Path) -> None:
    """trajectory.csv, summary.png, then summary.json of a finished mission, each whole or absent
    (services/runtime/output_files.py); the .rrd is written while it runs."""
    from services.viz.figures import mission_figure

    write_trajectory(result.trajectory, out / "trajectory.csv")
    per, planner = result.perception, result.planner
    tracks = [t.trajectory_xy for t in per.tracks if len(t.trajectory_xy)]
    s = result.summary
    mission_figure(
        result.setup.plan,
        out / "summary.png",
        target=result.setup.target,
        observed=planner.observed.observed,
        discarded=planner.observed.discarded,
        trajectory_xy=result.trajectory[:, 1:3],
        area_polygons=[np.asarray(a.polygon.exterior.coords) for a in per.areas],
        area_dense=[bool(a.dense) for a in per.areas],
        track_points_xy=np.vstack(tracks) if tracks else np.zeros((0, 2)),
        collision_xy=result.trajectory[-1, 1:3] if s.get("collided") else None,
        title=(
            f"{s['map']} · {s['strategy']} · {s['obstacles']} {s['obstacle_speed']} people"
            f" · seed {s['seed']}\n{_END_WORDS.get(s['end_reason'], s['end_reason'])}"
            f" · monitored {100 * s['monitored_ratio']:.1f} %"
            f" · path {s['path_length_m']:.1f} m · {s['mission_time_s']:.0f} s"
        ),
    )
    write_summary(result.summary, out)


_END_WORDS = {"complete": "complete", "collision": "ended in a collision", "timeout": "time limit reached",
              "stuck": "stopped: no progress"}


def viewer_command(*paths: str) -> str:
    """The command that opens recordings: the venv's `rerun` (installed with the project)."""
    import shutil
    import sys

    exe = Path(sys.executable).with_name("rerun")
    rerun = str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")
    return " ".join([rerun, *paths])


def live_viewer(args: argparse.Namespace) -> str | None:
    """The viewer URL of ``--connect [URL]``, or of the viewer ``--spawn`` starts; None for files."""
    if getattr(args, "spawn", False):
        import sys

        import rerun as rr

        from services.runtime.mission_options import VIEWER_URL

        exe = Path(sys.executable).with_name("rerun")
        rr.spawn(port=9876, connect=False, executable_path=str(exe) if exe.exists() else None)
        return VIEWER_URL
    return getattr(args, "connect", None)


def run_mission_command(args: argparse.Namespace) -> int:
    from services.runtime.mission_options import mission_config_from_args

    cfg = mission_config_from_args(args)
    prepare_out_dir(args.out)
    observers: tuple = ()
    viewer = live_viewer(args)
    if not args.no_rrd or viewer:
        from services.viz.mission_observer import RerunMissionObserver

        rrd = None if viewer else args.out / "mission.rrd"
        observers = (RerunMissionObserver(rrd, connect=viewer),)
    if not args.quiet:
        from services.commands.progress import MissionProgress, ProgressObserver

        observers += (ProgressObserver(MissionProgress(cfg.max_time_s)),)
    result = run_mission(cfg, observers=observers)
    write_outputs(result, args.out)
    if args.quiet:
        print(args.out / "summary.json")
    else:
        print_summary(result.summary, out=args.out)
        if viewer:
            print(f"streamed to the viewer at {viewer}")
        elif not args.no_rrd:
            rrd = str(args.out / "mission.rrd")
            print(f"recording: {rrd}  (open with: {viewer_command(rrd)})")
    return 0


def run_offline_command(args: argparse.Namespace) -> int:
    from common.maps.scenario import load_scenario
    from common.offline.plan import OfflineConfig, build_offline_plan, plan_to_json
    from common.robot import RobotConfig
    from services.viz.figures import offline_figure

    prepare_out_dir(args.out)
    scenario = load_scenario(args.map)
    plan = build_offline_plan(scenario.grid, robot=RobotConfig(), cfg=OfflineConfig())
    write_atomic(args.out / "offline.json", json.dumps(plan_to_json(plan), indent=1) + "\n")
    offline_figure(plan, args.out / "offline.png")
    n = int(plan.partitions.points_xy.shape[0])
    print(
        f"{scenario.name}: {n} partitions, {len(plan.graph.edges)} edges, "
        f"offline {plan.timings_s.get('total', float('nan')):.2f} s;"
        f" wrote {args.out}/offline.png and offline.json"
    )
    return 0


def print_summary(summary: dict, *, out: Path | None = None) -> None:
    keys = (
        "map",
        "strategy",
        "seed",
        "obstacles",
        "end_reason",
        "monitored_ratio",
        "collided",
        "path_length_m",
        "mission_time_s",
        "min_obstacle_distance_m",
        "planning_ms",
        "steps",
        "wall_time_s",
    )
    print(json.dumps({k: summary.get(k) for k in keys}, indent=1))
    if out is not None:
        print(f"wrote {out}")
