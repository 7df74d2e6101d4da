"""The hardware bridge: a real ROS 2 robot (through zenoh-bridge-ros2dds) in place of the simulator.

Paper: Marchukov & Montano, Sec. 8.5 (real Turtlebot, Hokuyo lidar 20 m / 180 deg, AMCL, v_r =
5 m). The robot's topics reach Zenoh as raw CDR on keys ``[<ros-prefix>/]<topic>``; this service
decodes them (``common.ros_cdr``) and owns the mission as the simulator does:

- serves ``map`` (a map_server YAML given with ``--map``, else the first OccupancyGrid on the map
  topic) and ``mission_config`` (resolved: the start is the first pose received);
- per LaserScan k: publishes ``clock``, ``pose`` (odometry, or the AMCL pose carried forward by
  odometry) and ``scan`` with step k, in real-time mode (no lockstep: stamps are the robot's);
- turns the follower's ``cmd_vel`` (CmdVel) into geometry_msgs/msg/Twist CDR on the robot's
  cmd_vel key, clamped to the robot limits. Safety: a zero Twist when no CmdVel came for
  ``--cmd-timeout``, when the pose stopped updating for ``--pose-timeout``, outside a running
  mission, and at shutdown (before the session closes);
- ends on the planner's ``complete`` / ``stuck``, on the time limit or on SIGTERM/SIGINT:
  publishes ``sim_status`` (history) and writes ``summary.json`` and ``trajectory.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import threading
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from common import messages as m
from common.errors import ConfigError, UserInputError
from common.geometry import Pose2D
from common.grid import GridMap
from common.mission.config import MissionConfig, flatten
from common.mission.convert import pose_msg, scan_msg
from common.mission.setup import setup_from_grid
from common.robot import RobotConfig
from common.ros_cdr import CdrError, RosTypes
from services.bridge.config import CMD_VEL_TYPES, POSE_SOURCES, BridgeConfig, load_bridge_toml
from services.bridge.inputs import RobotInputs
from services.bridge.rviz import RvizPublisher
from services.runtime import Node
from services.runtime.mission_host import MissionHost
from services.runtime.output_files import write_trajectory
from services.runtime.service_base import open_service_recording, service_main
from services.runtime.service_config import ServiceConfig

NAME = "bridge"
MAP_FROM_TOPIC = "topic"  # --map topic (the default): the first OccupancyGrid on the map topic
DEFAULT_VISIBILITY_M = 5.0  # Sec. 8.5: the real robot monitors within v_r = 5 m
TF_STATIC_WAIT_S = 2.0  # how long the start waits for a /tf_static laser mount before the options


_CLI_FIELDS = {  # option dest -> BridgeConfig field
    "ros_prefix": "ros_prefix", "scan_topic": "scan_topic", "odom_topic": "odom_topic",
    "amcl_topic": "amcl_topic", "cmd_vel_topic": "cmd_vel_topic", "map_topic": "map_topic",
    "tf_topic": "tf_topic", "tf_static_topic": "tf_static_topic", "path_topic": "path_topic",
    "goal_topic": "goal_topic", "areas_topic": "areas_topic",
    "pose_source": "pose_source", "distro": "distro", "cmd_vel_type": "cmd_vel_type",
    "map_frame": "map_frame", "odom_frame": "odom_frame", "base_frame": "base_frame",
    "laser_from_tf": "laser_from_tf", "laser_x": "laser_x_m", "laser_y": "laser_y_m",
    "laser_yaw": "laser_yaw_rad", "cmd_timeout": "cmd_timeout_s", "pose_timeout": "pose_timeout_s",
    "cmd_rate": "cmd_rate_hz",
}


def bridge_config(args: argparse.Namespace) -> tuple[BridgeConfig, dict, str | None]:
    """BridgeConfig from the options over the TOML file; also the TOML [mission] table and map."""
    fields, mission, map_file = {}, {}, None
    if args.config is not None:
        fields, mission = load_bridge_toml(args.config)
        map_file = fields.pop("__map__", None)
    for dest, name in _CLI_FIELDS.items():
        value = getattr(args, dest)
        if value is not None:
            fields[name] = value
    try:
        cfg = BridgeConfig(**fields)
    except TypeError as exc:
        raise ConfigError(f"bridge config: {exc}") from None
    given = args.map not in (None, "", MAP_FROM_TOPIC)
    return cfg, mission, (args.map if given else map_file)


@dataclass(frozen=True)
class BridgeOptions:
    """The bridge's own options: the robot's topics and limits, and the mission it owns."""

    bridge: BridgeConfig = field(default_factory=BridgeConfig)  # the options over the bridge TOML file
    mission_table: Mapping[str, Any] = field(default_factory=dict)  # the TOML's [mission] table
    map_file: str | None = None  # a map file (--map or the TOML's map); None: the map topic
    start_given: bool = False  # --start was given (ignored: the robot's first pose is the start)
    mission_id: str | None = None  # the mission id every process shares (None: a new one)
    out: Path = Path("out/bridge")  # folder of summary.json and trajectory.csv
    # the mission options as parsed: a MissionConfig once the robot's first pose is known (where a
    # bad value is reported, after the map and the pose, as it always was)
    mission_options: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BridgeOptions:
        cfg, mission, map_file = bridge_config(args)
        return cls(bridge=cfg, mission_table=MappingProxyType(dict(mission)), map_file=map_file,
                   start_given=args.start is not None, mission_id=args.mission_id, out=args.out,
                   mission_options=MappingProxyType(dict(vars(args))))


def safe_command(now_s: float, *, running: bool, cmd: m.CmdVel | None, cmd_wall_s: float,
                 pose_wall_s: float, cfg: BridgeConfig, robot: RobotConfig) -> tuple[float, float, str]:
    """The Twist to send now and why: the follower's command clamped, or zero when unsafe."""
    if not running:
        return 0.0, 0.0, "no mission running"
    if cmd is None:
        return 0.0, 0.0, "no command yet"
    if now_s - cmd_wall_s > cfg.cmd_timeout_s:
        return 0.0, 0.0, f"no command for {cfg.cmd_timeout_s:g} s"
    if now_s - pose_wall_s > cfg.pose_timeout_s:
        return 0.0, 0.0, f"no odometry for {cfg.pose_timeout_s:g} s"
    v = min(max(cmd.v_mps, -robot.v_max_mps), robot.v_max_mps)
    w = min(max(cmd.w_rps, -robot.w_max_rps), robot.w_max_rps)
    return float(v), float(w), "following"


# --------------------------------------------------------------------------- options
def configure(p: argparse.ArgumentParser) -> None:
    from services.runtime.mission_options import add_mission_options

    add_mission_options(p, config_file=False)  # --config is the bridge's own TOML, below
    p.set_defaults(map=MAP_FROM_TOPIC, config_is_mission=False)  # --map PATH.yaml for a map_server file
    p.add_argument("--config", type=Path, default=None, help="bridge TOML file (options override it)")
    p.add_argument("--ros-prefix", default=None, help="zenoh-bridge-ros2dds namespace (default: none)")
    p.add_argument("--scan-topic", default=None, help="LaserScan topic (default: scan)")
    p.add_argument("--odom-topic", default=None, help="Odometry topic (default: odom)")
    p.add_argument("--amcl-topic", default=None, help="PoseWithCovarianceStamped topic (default: amcl_pose)")
    p.add_argument("--cmd-vel-topic", default=None, help="Twist topic of the robot (default: cmd_vel)")
    p.add_argument("--map-topic", default=None, help="OccupancyGrid topic when no --map (default: map)")
    p.add_argument("--tf-topic", default=None, help="TFMessage topic (default: tf)")
    p.add_argument("--tf-static-topic", default=None, help="static TFMessage topic (default: tf_static)")
    p.add_argument("--path-topic", default=None, help="nav_msgs/Path out, for RViz (default: mada_path)")
    p.add_argument("--goal-topic", default=None, help="PoseStamped out, for RViz (default: mada_goal)")
    p.add_argument("--areas-topic", default=None,
                   help="MarkerArray out, for RViz (default: mada_dynamic_areas)")
    p.add_argument("--pose-source", choices=POSE_SOURCES, default=None,
                   help="odom (default), amcl_pose, or tf (map -> odom -> base_link on /tf)")
    p.add_argument("--distro", choices=("humble", "jazzy"), default=None, help="ROS 2 distro (humble)")
    p.add_argument("--cmd-vel-type", choices=CMD_VEL_TYPES, default=None,
                   help="auto (default: TwistStamped on jazzy, Twist on humble), twist or twist_stamped")
    p.add_argument("--map-frame", default=None, help="map frame (default: map)")
    p.add_argument("--odom-frame", default=None, help="odometry frame (default: odom)")
    p.add_argument("--base-frame", default=None, help="robot frame (default: base_link)")
    p.add_argument("--laser-from-tf", action=argparse.BooleanOptionalAction, default=None,
                   help="take the laser mount from /tf_static when it has it (default: yes)")
    p.add_argument("--laser-x", type=float, default=None, help="laser mount x in the robot frame, m")
    p.add_argument("--laser-y", type=float, default=None, help="laser mount y in the robot frame, m")
    p.add_argument("--laser-yaw", type=float, default=None, help="laser mount yaw in the robot frame, rad")
    p.add_argument("--cmd-timeout", type=float, default=None, help="zero Twist after no CmdVel for this, s")
    p.add_argument("--pose-timeout", type=float, default=None, help="zero Twist after no odom for this, s")
    p.add_argument("--cmd-rate", type=float, default=None, help="Twist rate to the robot, Hz (20)")
    p.add_argument("--mission-id", default=None, help="mission id shared by every process (default: random)")
    p.add_argument("--out", type=Path, default=Path("out/bridge"), help="summary.json, trajectory.csv")


def _load_map_file(spec: str) -> GridMap:
    from common.maps.ros_map import load_ros_map
    from common.maps.scenario import load_scenario

    if spec.endswith((".yaml", ".yml")):
        return load_ros_map(spec)
    return load_scenario(spec).grid


def _mission_config(opts: BridgeOptions, map_label: str, start: Pose2D) -> MissionConfig:
    from services.runtime.mission_options import mission_config_from_args

    ns = argparse.Namespace(**opts.mission_options)
    ns.map, ns.start = map_label, None
    base = mission_config_from_args(ns)
    cfg = MissionConfig.from_dict({**base.to_flat(), **flatten(opts.mission_table)})
    return dataclasses.replace(
        cfg,
        start=(start.x_m, start.y_m, start.yaw_rad),
        obstacles=cfg.obstacles if cfg.obstacles is not None else 0,
        visibility_range_m=(
            cfg.visibility_range_m if cfg.visibility_range_m is not None else DEFAULT_VISIBILITY_M
        ),
    )


# --------------------------------------------------------------------------- run
def run(config: ServiceConfig[BridgeOptions], node: Node, stop: threading.Event) -> int:
    import zenoh
    import zenoh.ext

    opts = config.options
    cfg, map_file = opts.bridge, opts.map_file
    rt = RosTypes(cfg.distro)
    keys = node.keys
    robot_in = RobotInputs(cfg.pose_source, map_frame=cfg.map_frame, odom_frame=cfg.odom_frame,
                           base_frame=cfg.base_frame)
    if opts.start_given:
        node.log("--start is ignored: the robot's first pose is the start")

    def on_ros(key: str, decode: Callable[[bytes], object], sink: Callable[[object], None]):
        def callback(sample: zenoh.Sample) -> None:
            try:
                if sample.kind != zenoh.SampleKind.PUT:
                    return
                value = decode(sample.payload.to_bytes())
            except CdrError as exc:
                n = node.counter.reject(key, str(exc))
                if n <= 10 or n % 1000 == 0:
                    node.log(f"rejected payload #{n} on {key}: {exc}")
                return
            except Exception as exc:  # never raise into zenoh's thread
                node.counter.reject(key, f"unexpected {type(exc).__name__}: {exc}")
                return
            node.counter.accept(key)
            sink(value)

        return callback

    def subscribe(topic: str, decode: Callable[[bytes], object], sink: Callable[[object], None], *,
                  latched: bool = False):
        key = cfg.key(topic)
        if latched:  # transient-local on the ROS side: fetch what was published before we came
            return zenoh.ext.declare_advanced_subscriber(
                node.session, key, on_ros(key, decode, sink),
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
            )
        return node.session.declare_subscriber(key, on_ros(key, decode, sink))

    subs = [subscribe(cfg.scan_topic, rt.decode_scan_framed, robot_in.offer_scan)]
    if cfg.pose_source == "tf":
        subs.append(subscribe(cfg.tf_topic, rt.decode_tf, robot_in.offer_tf))
    else:
        subs.append(subscribe(cfg.odom_topic, rt.decode_odometry, robot_in.offer_odom))
    if cfg.pose_source == "amcl_pose":
        subs.append(subscribe(cfg.amcl_topic, rt.decode_pose_cov, robot_in.offer_amcl))
    if cfg.laser_from_tf:
        subs.append(subscribe(cfg.tf_static_topic, rt.decode_tf,
                              lambda tfs: robot_in.offer_tf(tfs, static=True), latched=True))
    if map_file is None:
        subs.append(subscribe(cfg.map_topic, rt.decode_occupancy_grid, robot_in.offer_grid, latched=True))
    twist_pub = node.session.declare_publisher(
        cfg.key(cfg.cmd_vel_topic), congestion_control=zenoh.CongestionControl.BLOCK
    )
    cmd_rx = node.latest(keys.cmd_vel, m.CmdVel)
    status_rx = node.latest(keys.mission_status, m.MissionStatus)
    running = threading.Event()
    done = threading.Event()
    safety = {"stops": 0, "reason": ""}
    limits = {"robot": RobotConfig()}  # the mission's robot limits once it is resolved

    def twist(v: float, w: float) -> bytes:
        if cfg.stamped:
            return rt.encode_twist_stamped(v, w, robot_in.robot_now_s(), frame_id=cfg.base_frame)
        return rt.encode_twist(v, w)

    def command_loop() -> None:
        period = 1.0 / cfg.cmd_rate_hz
        cmd, cmd_wall = None, -math.inf
        while not done.is_set():
            got = cmd_rx.take(timeout_s=period)
            now = time.monotonic()
            if got is not None:
                cmd, cmd_wall = got, now
            v, w, why = safe_command(now, running=running.is_set(), cmd=cmd, cmd_wall_s=cmd_wall,
                                     pose_wall_s=robot_in.odom_wall_s, cfg=cfg, robot=limits["robot"])
            if done.is_set():
                break
            twist_pub.put(twist(v, w) if why == "following" else twist(0.0, 0.0))
            if why != safety["reason"]:
                if why != "following" and running.is_set():
                    safety["stops"] += 1
                    node.log(f"zero Twist: {why}")
                safety["reason"] = why

    viz = RvizPublisher(node, cfg, rt, done)
    threads = [threading.Thread(target=command_loop, name="bridge-cmd", daemon=True),
               threading.Thread(target=viz.loop, name="bridge-rviz", daemon=True)]
    for t in threads:
        t.start()
    kind = "TwistStamped" if cfg.stamped else "Twist"
    node.log(f"ROS 2 {cfg.distro}: {kind} on {cfg.key(cfg.cmd_vel_topic)}, "
             f"pose from {cfg.pose_source}; path, goal and areas on {cfg.key(cfg.path_topic)}, "
             f"{cfg.key(cfg.goal_topic)}, {cfg.key(cfg.areas_topic)}")
    try:
        return _mission(config, node, stop, robot_in, running, status_rx, safety, limits)
    finally:
        done.set()
        for t in threads:
            t.join(timeout=2.0)
        running.clear()
        for _ in range(3):  # the zero Twist goes out before the session closes
            twist_pub.put(twist(0.0, 0.0))
            time.sleep(0.02)
        viz.close()
        for sub in subs:
            sub.undeclare()
        twist_pub.undeclare()


def _mission(config: ServiceConfig[BridgeOptions], node: Node, stop: threading.Event, robot_in: RobotInputs,
             running: threading.Event, status_rx, safety: dict, limits: dict) -> int:
    opts = config.options
    cfg, map_file, timeout_s = opts.bridge, opts.map_file, config.startup_timeout_s
    if map_file is not None:
        grid = _load_map_file(map_file)
    else:
        node.log(f"waiting for an OccupancyGrid on {cfg.key(cfg.map_topic)}")
        grid = robot_in.grid(timeout_s, stop)
        if grid is None:
            if stop.is_set():
                return 0
            raise UserInputError(
                f"no OccupancyGrid on {cfg.key(cfg.map_topic)} within {timeout_s:.0f} s"
            )
    node.log(f"waiting for the robot's pose ({cfg.pose_source})")
    first = robot_in.first_pose(timeout_s, stop)
    if first is None:
        if stop.is_set():
            return 0
        if cfg.pose_source == "tf":
            raise UserInputError(
                f"no {cfg.map_frame} -> {cfg.odom_frame} -> {cfg.base_frame} transforms on "
                f"{cfg.key(cfg.tf_topic)} within {timeout_s:.0f} s"
            )
        topic = cfg.amcl_topic if cfg.pose_source == "amcl_pose" else cfg.odom_topic
        raise UserInputError(f"no robot pose on {cfg.key(topic)} within {timeout_s:.0f} s")
    mount, mount_from = cfg.mount, "the options (--laser-x/-y/-yaw)"
    if cfg.laser_from_tf:
        found = robot_in.wait_laser_mount(TF_STATIC_WAIT_S, stop)
        if found is not None:
            mount, frame = found
            mount_from = f"/tf_static ({cfg.base_frame} -> {frame})"
    node.log(f"laser mount ({mount.x_m:.3f}, {mount.y_m:.3f}, {mount.yaw_rad:.3f}) from {mount_from}")
    resolved = _mission_config(opts, map_file or f"ros:{cfg.key(cfg.map_topic)}", first.pose)
    setup = setup_from_grid(resolved, grid)  # raises when the robot's pose is not in the free space
    limits["robot"] = resolved.robot
    mission_id = opts.mission_id or uuid.uuid4().hex[:12]
    host = MissionHost(node, mission_id, resolved, grid)
    log = None
    rec = open_service_recording(config, mission_id, mission=resolved)
    if rec is not None:
        from services.viz.rerun_log import MissionLogger

        log = MissionLogger(rec, grid)
        log.log_map()
    node.announce()
    node.log(f"mission {mission_id}: map {grid.name} {grid.shape}, start {resolved.start}, "
             f"r_v {setup.visibility_range_m} m")

    wall0 = time.monotonic()
    running.set()
    k, t0, t_last = 0, None, None
    trajectory: list[tuple[float, float, float, float]] = []
    end_reason, last_status = None, None
    path0 = robot_in.path_length_m
    while end_reason is None:
        if stop.is_set():
            end_reason = "stopped"
            break
        status = status_rx.peek()
        if status is not None:
            last_status = status
            if status.state in ("complete", "stuck"):
                end_reason = status.state
                break
        scan = robot_in.take_scan(0.1)
        if scan is None:
            continue
        scan = dataclasses.replace(scan, mount=mount)
        st = robot_in.state_at(scan.stamp_s)
        if st is None:
            continue
        t0 = scan.stamp_s if t0 is None else t0
        t_last = scan.stamp_s
        vel = st.velocity if st.velocity is not None else (0.0, 0.0)
        p_msg = pose_msg(st.pose, vel, stamp_s=st.stamp_s, step=k)
        s_msg = scan_msg(scan, step=k, robot=st.pose)  # the pose at the scan's stamp
        host.publish_step(s_msg, p_msg, m.Clock(step=k, time_s=float(scan.stamp_s)))
        trajectory.append((st.stamp_s, st.pose.x_m, st.pose.y_m, st.pose.yaw_rad))
        if log is not None:
            log.set_time(k, scan.stamp_s)
            log.log_pose(p_msg, resolved.robot.radius_m)
            if k % 5 == 0:
                log.log_scan(s_msg, p_msg)
        k += 1
        if t_last - t0 >= resolved.max_time_s:
            end_reason = "timeout"
    running.clear()
    ratio = float(last_status.monitored_ratio) if last_status is not None else 0.0
    summary = {
        "mission_id": mission_id,
        "map": grid.name,
        "strategy": resolved.strategy,
        "visibility_range_m": setup.visibility_range_m,
        "end_reason": end_reason,
        "monitored_ratio": round(ratio, 6),
        "path_length_m": round(robot_in.path_length_m - path0, 4),
        "mission_time_s": round((t_last - t0) if t0 is not None else 0.0, 3),
        "wall_time_s": round(time.monotonic() - wall0, 3),
        "steps": k,
        "target_cells": setup.target_count,
        "safety_stops": safety["stops"],
        "laser_mount": [round(mount.x_m, 4), round(mount.y_m, 4), round(mount.yaw_rad, 4)],
        "pose_source": cfg.pose_source,
        "rejected_payloads": {key: e.rejected for key, e in node.counter.snapshot().items() if e.rejected},
    }
    opts.out.mkdir(parents=True, exist_ok=True)
    (opts.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_trajectory(np.asarray(trajectory, dtype=np.float64).reshape(-1, 4), opts.out / "trajectory.csv")
    host.publish_end(stamp_s=float(t_last or 0.0), step=max(k - 1, 0), end_reason=end_reason,
                     monitored_ratio=min(max(ratio, 0.0), 1.0))
    if rec is not None:
        rec.flush()
    node.log(f"mission {mission_id} ended: {end_reason}, monitored {ratio:.3f}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run, options=BridgeOptions.from_args)
