"""Every Zenoh key expression of the distributed MADA stack, in one place.

The processes of the stack (sensing, perception Sec. 7.2.1 / Alg. 3, high-level planner
Sec. 7.2.2 / Alg. 2, low-level FMM planner Sec. 7.1, follower Sec. 7.2.3 / Alg. 4-5) talk
over keys under ``mada/<robot>/``; a robot namespace isolates one mission from another on the
same network. No other module spells a key string: services take a ``Keys`` and read its
properties. Pure module (no zenoh import). `KEY_TYPES` binds each key to the ``common.messages``
type it carries, in this one place: the runtime refuses a publisher or subscriber of another type
(`Keys.type_of`), and tests check docs/architecture.md's table against it.
"""

import re
from dataclasses import dataclass
from types import MappingProxyType

from common import messages as m
from common.errors import ConfigError

PREFIX = "mada"
# key leaf -> the message type carried on it (queryables: the type of the reply)
KEY_TYPES = MappingProxyType({
    "clock": m.Clock, "pose": m.Pose, "scan": m.Scan, "obstacle_points": m.ObstaclePoints,
    "obstacles": m.Obstacles, "dynamic_areas": m.DynamicAreas, "observed": m.ObservedDelta,
    "observed_snapshot": m.ObservedSnapshot, "goal": m.Goal, "path": m.Path,
    "mission_status": m.MissionStatus, "cmd_vel": m.CmdVel, "cmd_preview": m.CmdVel,
    "sim_status": m.MissionStatus, "map": m.MapMsg, "mission_config": m.MissionConfigMsg,
})
_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def _check_name(what: str, name: object) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ConfigError(
            f"{what} must be 1-64 letters, digits, '_' or '-' (no '/', '*', '$', '?', '#'), got {name!r}"
        )
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions of one robot namespace ``mada/<robot>/...``."""

    robot: str = "robot"  # robot namespace: 1-64 letters, digits, '_' or '-'

    def __post_init__(self) -> None:
        _check_name("robot namespace", self.robot)

    def _k(self, leaf: str) -> str:
        return f"{PREFIX}/{self.robot}/{leaf}"

    @property
    def root(self) -> str:
        """``mada/<robot>``: the namespace itself."""
        return f"{PREFIX}/{self.robot}"

    @property
    def all(self) -> str:
        """``mada/<robot>/**``: every key of this robot (for recorders and debugging)."""
        return self._k("**")

    @property
    def clock(self) -> str:
        """Clock: the simulator's step counter (lockstep driver)."""
        return self._k("clock")

    @property
    def scan(self) -> str:
        """Scan: one laser sweep."""
        return self._k("scan")

    @property
    def pose(self) -> str:
        """Pose: robot pose and odometry twist."""
        return self._k("pose")

    @property
    def obstacles(self) -> str:
        """Obstacles: tracked dynamic obstacles and free-space returns."""
        return self._k("obstacles")

    @property
    def obstacle_points(self) -> str:
        """ObstaclePoints: the scan returns on free space, ahead of the tracks (the follower's input)."""
        return self._k("obstacle_points")

    @property
    def dynamic_areas(self) -> str:
        """DynamicAreas: the dynamic areas A and their density."""
        return self._k("dynamic_areas")

    @property
    def observed(self) -> str:
        """ObservedDelta: newly observed / discarded cells."""
        return self._k("observed")

    @property
    def observed_snapshot(self) -> str:
        """ObservedSnapshot (queryable): the whole observed / discarded masks."""
        return self._k("observed_snapshot")

    @property
    def goal(self) -> str:
        """Goal: the high-level planner's goal, branch and t_wait."""
        return self._k("goal")

    @property
    def path(self) -> str:
        """Path: the FMM path to the goal."""
        return self._k("path")

    @property
    def cmd_vel(self) -> str:
        """CmdVel: the follower's velocity command."""
        return self._k("cmd_vel")

    @property
    def cmd_preview(self) -> str:
        """CmdVel (lockstep only): the command the follower will send if the step's path does not
        change it, sent ahead so the simulator can compute the next step meanwhile."""
        return self._k("cmd_preview")

    @property
    def mission_status(self) -> str:
        """MissionStatus: progress and end state."""
        return self._k("mission_status")

    @property
    def sim_status(self) -> str:
        """MissionStatus: the simulator's (or bridge's) final status, with history; services stop on it."""
        return self._k("sim_status")

    @property
    def map(self) -> str:
        """MapMsg (queryable): the static map."""
        return self._k("map")

    @property
    def mission_config(self) -> str:
        """MissionConfigMsg (queryable): the mission configuration."""
        return self._k("mission_config")

    def type_of(self, key: str) -> type[m.Message] | None:
        """The message type bound to ``key`` of this namespace (`KEY_TYPES`); None for other keys."""
        prefix = self._k("")
        return KEY_TYPES.get(key[len(prefix):]) if key.startswith(prefix) else None

    def liveliness(self, service: str) -> str:
        """``mada/<robot>/alive/<service>``: the liveliness token of one service."""
        return self._k(f"alive/{_check_name('service name', service)}")

    @property
    def liveliness_all(self) -> str:
        """``mada/<robot>/alive/*``: every service's liveliness token."""
        return self._k("alive/*")

    def service_from_liveliness(self, key: str) -> str | None:
        """The service name of a liveliness key of this namespace, or None for any other key."""
        prefix = self._k("alive/")
        if not key.startswith(prefix):
            return None
        name = key[len(prefix):]
        return name if _NAME.fullmatch(name) else None
