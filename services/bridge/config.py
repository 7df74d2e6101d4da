"""The bridge's configuration: how the robot's ROS topics appear on Zenoh, frames, safety limits.

`BridgeConfig` is one frozen dataclass (every field with its default and unit), validated on
construction; `load_bridge_toml` reads a bridge TOML file (its fields, a ``map`` file and a
``[mission]`` table). The options of `mada-bridge` override the file (services/bridge/service.py).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from common.errors import ConfigError
from common.geometry import Pose2D
from common.sensor_model import LaserMount

POSE_SOURCES = ("odom", "amcl_pose", "tf")
CMD_VEL_TYPES = ("auto", "twist", "twist_stamped")  # auto: TwistStamped on Jazzy, Twist on Humble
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
    cmd_vel_topic: str = "cmd_vel"  # geometry_msgs/msg/Twist or TwistStamped topic the robot obeys
    map_topic: str = "map"  # nav_msgs/msg/OccupancyGrid topic (when no map file is given)
    tf_topic: str = "tf"  # tf2_msgs/msg/TFMessage, dynamic transforms (pose source tf)
    tf_static_topic: str = "tf_static"  # tf2_msgs/msg/TFMessage, static transforms (the laser mount)
    path_topic: str = "mada_path"  # nav_msgs/msg/Path out: the planned path, for RViz
    goal_topic: str = "mada_goal"  # geometry_msgs/msg/PoseStamped out: the goal, for RViz
    areas_topic: str = "mada_dynamic_areas"  # visualization_msgs/msg/MarkerArray out: dynamic areas
    pose_source: str = "odom"  # "odom" (odometry = map frame), "amcl_pose" (AMCL + odometry), "tf"
    distro: str = "humble"  # ROS 2 distro of the message definitions: humble | jazzy
    cmd_vel_type: str = "auto"  # "twist", "twist_stamped", or "auto": stamped on jazzy, plain on humble
    map_frame: str = "map"  # REP-105 frames: the map (path, goal and areas are published in it)
    odom_frame: str = "odom"  # the odometry frame (map -> odom from the localiser on /tf)
    base_frame: str = "base_link"  # the robot body (odom -> base_link; TwistStamped frame_id)
    laser_from_tf: bool = True  # the laser mount from /tf_static (base_frame -> scan frame) if it is there
    laser_x_m: float = 0.0  # laser position ahead of the robot centre, metres (without /tf_static)
    laser_y_m: float = 0.0  # laser position left of the robot centre, metres (without /tf_static)
    laser_yaw_rad: float = 0.0  # laser heading relative to the robot, radians (without /tf_static)
    cmd_timeout_s: float = 0.5  # zero Twist when no CmdVel came for this long, seconds
    pose_timeout_s: float = 0.5  # zero Twist when odometry stopped for this long, seconds
    cmd_rate_hz: float = 20.0  # Twist rate towards the robot (commands are also sent on arrival), Hz

    def __post_init__(self) -> None:
        if self.ros_prefix.strip("/"):
            object.__setattr__(self, "ros_prefix", _topic_key(self.ros_prefix, "ros-prefix"))
        else:
            object.__setattr__(self, "ros_prefix", "")
        for name in _TOPIC_FIELDS:
            object.__setattr__(self, name, _topic_key(getattr(self, name), name.replace("_", "-")))
        if self.pose_source not in POSE_SOURCES:
            raise ConfigError(
                f"pose source must be one of {', '.join(POSE_SOURCES)}, got {self.pose_source!r}"
            )
        if self.distro not in ("humble", "jazzy"):
            raise ConfigError(f"distro must be humble or jazzy, got {self.distro!r}")
        if self.cmd_vel_type not in CMD_VEL_TYPES:
            raise ConfigError(
                f"cmd-vel-type must be one of {', '.join(CMD_VEL_TYPES)}, got {self.cmd_vel_type!r}"
            )
        for name in ("map_frame", "odom_frame", "base_frame"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip("/") or not set(value) <= _TOPIC_CHARS:
                what = name.replace("_", "-")
                raise ConfigError(f"{what} must be a frame id like 'base_link', got {value!r}")
            object.__setattr__(self, name, value.strip().lstrip("/"))
        if not isinstance(self.laser_from_tf, bool):
            raise ConfigError(f"laser_from_tf must be true or false, got {self.laser_from_tf!r}")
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

    @property
    def stamped(self) -> bool:
        """TwistStamped on cmd_vel (Jazzy's diff_drive_controller and Nav2 default), else Twist."""
        if self.cmd_vel_type == "auto":
            return self.distro == "jazzy"
        return self.cmd_vel_type == "twist_stamped"


_TOPIC_FIELDS = ("scan_topic", "odom_topic", "amcl_topic", "cmd_vel_topic", "map_topic", "tf_topic",
                 "tf_static_topic", "path_topic", "goal_topic", "areas_topic")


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
