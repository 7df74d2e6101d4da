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
import tomllib
import uuid
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common import messages as m
from common.errors import ConfigError, UserInputError
from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.mission.config import MissionConfig
from common.mission.convert import pose_msg, scan_msg
from common.mission.setup import setup_from_grid
from common.robot import RobotConfig
from common.ros_cdr import CdrError, RobotState, RosTypes
from common.scan import LaserScan
from common.sensor_model import LaserMount
from services.runtime import Node
from services.service_base import map_msg, open_service_recording, service_main

NAME = "bridge"
POSE_SOURCES = ("odom", "amcl_pose")
MAP_FROM_TOPIC = "topic"  # --map topic (the default): the first OccupancyGrid on the map topic
DEFAULT_VISIBILITY_M = 5.0  # Sec. 8.5: the real robot monitors within v_r = 5 m
_TOPIC_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_/-")


def _positive(value: object) -> bool:
    real = isinstance(value, int | float) and not isinstance(value, bool)
    return real and math.isfinite(value) and value > 0


def _topic_key(name: str, what: str) -> str:
    key = name.strip("/")
    if not key or not set(key) <= _TOPIC_CHARS or "//" in key:
        raise ConfigError(f"{what} must be a ROS topic name like 'scan' or 'robot1/scan', got {name!r}")
    return key


@dataclass(frozen=True)
class BridgeConfig:
    """How the robot's ROS topics appear on Zenoh, and the safety limits of the bridge."""

    ros_prefix: str = ""  # zenoh-bridge-ros2dds `namespace` without the leading '/' ("" = none)
    scan_topic: str = "scan"  # sensor_msgs/msg/LaserScan topic
    odom_topic: str = "odom"  # nav_msgs/msg/Odometry topic (pose and twist)
    amcl_topic: str = "amcl_pose"  # geometry_msgs/msg/PoseWithCovarianceStamped topic
    cmd_vel_topic: str = "cmd_vel"  # geometry_msgs/msg/Twist topic the robot obeys
    map_topic: str = "map"  # nav_msgs/msg/OccupancyGrid topic (when no map file is given)
    pose_source: str = "odom"  # "odom" (odometry in the map frame) or "amcl_pose" (AMCL + odometry)
    distro: str = "humble"  # ROS 2 distro of the message definitions: humble | jazzy
    laser_x_m: float = 0.0  # laser position ahead of the robot centre, metres
    laser_y_m: float = 0.0  # laser position left of the robot centre, metres
    laser_yaw_rad: float = 0.0  # laser heading relative to the robot, radians
    cmd_timeout_s: float = 0.5  # zero Twist when no CmdVel came for this long, seconds
    pose_timeout_s: float = 0.5  # zero Twist when odometry stopped for this long, seconds
    cmd_rate_hz: float = 20.0  # Twist rate towards the robot (commands are also sent on arrival), Hz

    def __post_init__(self) -> None:
        if self.ros_prefix.strip("/"):
            object.__setattr__(self, "ros_prefix", _topic_key(self.ros_prefix, "ros-prefix"))
        else:
            object.__setattr__(self, "ros_prefix", "")
        for name in ("scan_topic", "odom_topic", "amcl_topic", "cmd_vel_topic", "map_topic"):
            object.__setattr__(self, name, _topic_key(getattr(self, name), name.replace("_", "-")))
        if self.pose_source not in POSE_SOURCES:
            raise ConfigError(
                f"pose source must be one of {', '.join(POSE_SOURCES)}, got {self.pose_source!r}"
            )
        if self.distro not in ("humble", "jazzy"):
            raise ConfigError(f"distro must be humble or jazzy, got {self.distro!r}")
        LaserMount(self.laser_x_m, self.laser_y_m, self.laser_yaw_rad)  # validates
        for name in ("cmd_timeout_s", "pose_timeout_s", "cmd_rate_hz"):
            if not _positive(getattr(self, name)):
                raise ConfigError(f"{name} must be a positive number, got {getattr(self, name)!r}")

    def key(self, topic: str) -> str:
        """The Zenoh key of a ROS topic as zenoh-bridge-ros2dds exposes it."""
        return f"{self.ros_prefix}/{topic}" if self.ros_prefix else topic

    @property
    def mount(self) -> Pose2D:
        return LaserMount(self.laser_x_m, self.laser_y_m, self.laser_yaw_rad).pose


_CLI_FIELDS = {  # option dest -> BridgeConfig field
    "ros_prefix": "ros_prefix", "scan_topic": "scan_topic", "odom_topic": "odom_topic",
    "amcl_topic": "amcl_topic", "cmd_vel_topic": "cmd_vel_topic", "map_topic": "map_topic",
    "pose_source": "pose_source", "distro": "distro", "laser_x": "laser_x_m", "laser_y": "laser_y_m",
    "laser_yaw": "laser_yaw_rad", "cmd_timeout": "cmd_timeout_s", "pose_timeout": "pose_timeout_s",
    "cmd_rate": "cmd_rate_hz",
}


def load_bridge_toml(path: Path) -> tuple[dict, dict]:
    """(bridge fields, [mission] table) of a bridge TOML file."""
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"bridge config {str(path)!r} does not exist") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"bridge config {str(path)!r} cannot be read: {exc}") from None
    mission = doc.pop("mission", {})
    if not isinstance(mission, dict):
        raise ConfigError(f"bridge config {str(path)!r}: [mission] must be a table")
    map_file = doc.pop("map", None)
    known = {f.name for f in dataclasses.fields(BridgeConfig)}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise ConfigError(f"bridge config {str(path)!r}: unknown key(s) {', '.join(unknown)}")
    if map_file is not None:
        if not isinstance(map_file, str):
            raise ConfigError(f"bridge config {str(path)!r}: map must be a file path")
        p = Path(map_file)
        doc["__map__"] = str(p if p.is_absolute() else Path(path).parent / p)
    return doc, mission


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


def _inverse(p: Pose2D) -> Pose2D:
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return Pose2D(-(c * p.x_m + s * p.y_m), s * p.x_m - c * p.y_m, float(wrap_angle_rad(-p.yaw_rad)))


class RobotInputs:
    """The robot's newest data, filled from zenoh's threads: odometry history, AMCL, scans, map."""

    def __init__(self, pose_source: str, *, odom_history: int = 200) -> None:
        self.pose_source = pose_source
        self._cond = threading.Condition()
        self._odom: deque[RobotState] = deque(maxlen=odom_history)
        self._odom_wall_s = -math.inf
        self._correction: Pose2D | None = None  # map <- odom, from the last AMCL pose
        self._scan: LaserScan | None = None
        self._scan_seq = 0
        self._scan_taken = 0
        self._grid: GridMap | None = None
        self.path_length_m = 0.0

    def offer_odom(self, st: RobotState) -> None:
        with self._cond:
            if self._odom:
                prev = self._odom[-1].pose
                self.path_length_m += math.hypot(st.pose.x_m - prev.x_m, st.pose.y_m - prev.y_m)
            self._odom.append(st)
            self._odom_wall_s = time.monotonic()
            self._cond.notify_all()

    def offer_amcl(self, st: RobotState) -> None:
        with self._cond:
            if not self._odom:
                return  # AMCL is carried forward by odometry: wait for the first odometry
            near = min(self._odom, key=lambda o: abs(o.stamp_s - st.stamp_s))
            self._correction = st.pose.compose(_inverse(near.pose))
            self._cond.notify_all()

    def offer_scan(self, scan: LaserScan) -> None:
        with self._cond:
            self._scan = scan
            self._scan_seq += 1
            self._cond.notify_all()

    def offer_grid(self, grid: GridMap) -> None:
        with self._cond:
            if self._grid is None:
                self._grid = grid
                self._cond.notify_all()

    @property
    def odom_wall_s(self) -> float:
        with self._cond:
            return self._odom_wall_s

    def state_at(self, stamp_s: float | None = None) -> RobotState | None:
        """The map-frame state nearest to ``stamp_s`` (newest when None), or None if unknown yet."""
        with self._cond:
            return self._state_locked(stamp_s)

    def _state_locked(self, stamp_s: float | None) -> RobotState | None:
        if not self._odom:
            return None
        st = self._odom[-1] if stamp_s is None else min(self._odom, key=lambda o: abs(o.stamp_s - stamp_s))
        if self.pose_source == "odom":
            return st
        if self._correction is None:
            return None
        return RobotState(self._correction.compose(st.pose), st.stamp_s, st.velocity)

    def wait(self, predicate: Callable[[], bool], timeout_s: float, stop: threading.Event) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                rem = deadline - time.monotonic()
                if rem <= 0 or stop.is_set():
                    return False
                self._cond.wait(min(rem, 0.1))
            return True

    def first_pose(self, timeout_s: float, stop: threading.Event) -> RobotState | None:
        ok = self.wait(lambda: self._state_locked(None) is not None, timeout_s, stop)
        return self.state_at() if ok else None

    def grid(self, timeout_s: float, stop: threading.Event) -> GridMap | None:
        self.wait(lambda: self._grid is not None, timeout_s, stop)
        with self._cond:
            return self._grid

    def take_scan(self, timeout_s: float) -> LaserScan | None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._scan_seq == self._scan_taken:
                rem = deadline - time.monotonic()
                if rem <= 0:
                    return None
                self._cond.wait(rem)
            self._scan_taken = self._scan_seq
            return self._scan


# --------------------------------------------------------------------------- options
def configure(p: argparse.ArgumentParser) -> None:
    from services.cli import add_mission_options

    add_mission_options(p)
    p.set_defaults(map=MAP_FROM_TOPIC)  # --map PATH.yaml for a map_server file
    p.add_argument("--config", type=Path, default=None, help="bridge TOML file (options override it)")
    p.add_argument("--ros-prefix", default=None, help="zenoh-bridge-ros2dds namespace (default: none)")
    p.add_argument("--scan-topic", default=None, help="LaserScan topic (default: scan)")
    p.add_argument("--odom-topic", default=None, help="Odometry topic (default: odom)")
    p.add_argument("--amcl-topic", default=None, help="PoseWithCovarianceStamped topic (default: amcl_pose)")
    p.add_argument("--cmd-vel-topic", default=None, help="Twist topic of the robot (default: cmd_vel)")
    p.add_argument("--map-topic", default=None, help="OccupancyGrid topic when no --map (default: map)")
    p.add_argument("--pose-source", choices=POSE_SOURCES, default=None, help="odom (default) or amcl_pose")
    p.add_argument("--distro", choices=("humble", "jazzy"), default=None, help="ROS 2 distro (humble)")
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


def _mission_config(
    args: argparse.Namespace, mission_table: dict, map_label: str, start: Pose2D
) -> MissionConfig:
    from services.cli import mission_config_from_args

    ns = argparse.Namespace(**vars(args))
    ns.map, ns.start = map_label, None
    base = mission_config_from_args(ns)
    data = dataclasses.asdict(base)
    data.update(mission_table)
    cfg = MissionConfig.from_dict(data)
    return dataclasses.replace(
        cfg,
        start=(start.x_m, start.y_m, start.yaw_rad),
        obstacles=cfg.obstacles if cfg.obstacles is not None else 0,
        visibility_range_m=(
            cfg.visibility_range_m if cfg.visibility_range_m is not None else DEFAULT_VISIBILITY_M
        ),
    )


# --------------------------------------------------------------------------- run
def run(args: argparse.Namespace, node: Node, stop: threading.Event) -> int:
    import zenoh
    import zenoh.ext

    cfg, mission_table, map_file = bridge_config(args)
    rt = RosTypes(cfg.distro)
    keys = node.keys
    robot_in = RobotInputs(cfg.pose_source)
    mount = cfg.mount
    if args.start is not None:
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

    subs = [
        node.session.declare_subscriber(
            cfg.key(cfg.odom_topic), on_ros(cfg.key(cfg.odom_topic), rt.decode_odometry, robot_in.offer_odom)
        ),
        node.session.declare_subscriber(
            cfg.key(cfg.scan_topic),
            on_ros(cfg.key(cfg.scan_topic), lambda b: rt.decode_scan(b, mount=mount), robot_in.offer_scan),
        ),
    ]
    if cfg.pose_source == "amcl_pose":
        subs.append(node.session.declare_subscriber(
            cfg.key(cfg.amcl_topic), on_ros(cfg.key(cfg.amcl_topic), rt.decode_pose_cov, robot_in.offer_amcl)
        ))
    if map_file is None:
        subs.append(zenoh.ext.declare_advanced_subscriber(
            node.session, cfg.key(cfg.map_topic),
            on_ros(cfg.key(cfg.map_topic), rt.decode_occupancy_grid, robot_in.offer_grid),
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
        ))
    twist_pub = node.session.declare_publisher(
        cfg.key(cfg.cmd_vel_topic), congestion_control=zenoh.CongestionControl.BLOCK
    )
    cmd_rx = node.latest(keys.cmd_vel, m.CmdVel)
    status_rx = node.latest(keys.mission_status, m.MissionStatus)
    running = threading.Event()
    done = threading.Event()
    safety = {"stops": 0, "reason": ""}
    limits = {"robot": RobotConfig()}  # the mission's robot limits once it is resolved
    zero = rt.encode_twist(0.0, 0.0)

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
            twist_pub.put(rt.encode_twist(v, w) if why == "following" else zero)
            if why != safety["reason"]:
                if why != "following" and running.is_set():
                    safety["stops"] += 1
                    node.log(f"zero Twist: {why}")
                safety["reason"] = why

    commander = threading.Thread(target=command_loop, name="bridge-cmd", daemon=True)
    commander.start()
    try:
        return _mission(args, node, stop, cfg, mission_table, map_file, robot_in, running, status_rx, safety,
                        limits)
    finally:
        done.set()
        commander.join(timeout=2.0)
        running.clear()
        for _ in range(3):  # the zero Twist goes out before the session closes
            twist_pub.put(zero)
            time.sleep(0.02)
        for s in subs:
            s.undeclare()
        twist_pub.undeclare()


def _mission(args, node: Node, stop: threading.Event, cfg: BridgeConfig, mission_table: dict,
             map_file: str | None, robot_in: RobotInputs, running: threading.Event, status_rx, safety: dict,
             limits: dict) -> int:
    from services.mission_cmd import write_trajectory

    keys = node.keys
    if map_file is not None:
        grid = _load_map_file(map_file)
    else:
        node.log(f"waiting for an OccupancyGrid on {cfg.key(cfg.map_topic)}")
        grid = robot_in.grid(args.startup_timeout, stop)
        if grid is None:
            if stop.is_set():
                return 0
            raise UserInputError(
                f"no OccupancyGrid on {cfg.key(cfg.map_topic)} within {args.startup_timeout:.0f} s"
            )
    node.log(f"waiting for the robot's pose ({cfg.pose_source})")
    first = robot_in.first_pose(args.startup_timeout, stop)
    if first is None:
        if stop.is_set():
            return 0
        topic = cfg.amcl_topic if cfg.pose_source == "amcl_pose" else cfg.odom_topic
        raise UserInputError(f"no robot pose on {cfg.key(topic)} within {args.startup_timeout:.0f} s")
    resolved = _mission_config(args, mission_table, map_file or f"ros:{cfg.key(cfg.map_topic)}", first.pose)
    setup = setup_from_grid(resolved, grid)  # raises when the robot's pose is not in the free space
    limits["robot"] = resolved.robot
    mission_id = args.mission_id or uuid.uuid4().hex[:12]
    cfg_msg = m.MissionConfigMsg(mission_id=mission_id, config_json=resolved.to_json())
    the_map = map_msg(grid)
    node.queryable(keys.mission_config, lambda: cfg_msg)
    node.queryable(keys.map, lambda: the_map)
    pub_clock = node.publisher(keys.clock, msg_type=m.Clock)
    pub_pose = node.publisher(keys.pose, msg_type=m.Pose)
    pub_scan = node.publisher(keys.scan, msg_type=m.Scan)
    pub_end = node.publisher(keys.sim_status, msg_type=m.MissionStatus, history=1)
    log = None
    rec = open_service_recording(args, mission_id, NAME)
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
        st = robot_in.state_at(scan.stamp_s)
        if st is None:
            continue
        t0 = scan.stamp_s if t0 is None else t0
        t_last = scan.stamp_s
        vel = st.velocity if st.velocity is not None else (0.0, 0.0)
        p_msg = pose_msg(st.pose, vel, stamp_s=st.stamp_s, step=k)
        s_msg = scan_msg(scan, step=k, robot=st.pose)  # the pose at the scan's stamp
        pub_scan.put(s_msg)  # first: perception's only input (it carries the pose)
        pub_pose.put(p_msg)
        pub_clock.put(m.Clock(step=k, time_s=float(scan.stamp_s)))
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
        "rejected_payloads": {key: e.rejected for key, e in node.counter.snapshot().items() if e.rejected},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_trajectory(np.asarray(trajectory, dtype=np.float64).reshape(-1, 4), args.out / "trajectory.csv")
    pub_end.put(m.MissionStatus(
        stamp_s=float(t_last or 0.0), step=max(k - 1, 0), state=end_reason,
        monitored_ratio=min(max(ratio, 0.0), 1.0), detail=f"mission {mission_id} ended",
    ))
    if rec is not None:
        rec.flush()
    node.log(f"mission {mission_id} ended: {end_reason}, monitored {ratio:.3f}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return service_main(NAME, argv, configure, run)
