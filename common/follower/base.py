"""The path-follower interface and registry (paper Sec. 7.2.3: "it could be substituted by other
reactive planners").

A follower turns the low-level path and the current laser returns into one velocity command per
control period. Followers are built by name with `make_follower`; "paper" is Alg. 4-5
(`common.follower.paper`), "dwa" the Dynamic Window Approach (`common.follower.dwa`); each registers
itself in `FOLLOWERS` (``@FOLLOWERS.register(name)``); importing `common.follower` imports them all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from common.geometry import Pose2D
from common.registry import Registry
from common.robot import RobotConfig


@runtime_checkable
class Follower(Protocol):
    def command(
        self,
        *,
        pose: Pose2D,
        velocity: tuple[float, float],
        path_xy: np.ndarray,
        obstacle_points_xy: np.ndarray,
        dt_s: float,
    ) -> tuple[float, float]:
        """(v_mps, w_rps) for the next ``dt_s`` given the pose, current (v, w), path and obstacle points."""
        ...

    def reset(self) -> None:
        """Forget any state tied to the previous path (progress index, caches)."""
        ...

    def state(self) -> dict:
        """What the follower remembers between commands, as plain data (numpy arrays, numbers, None):
        `restore` of it on a follower built alike continues exactly (snapshots, previews)."""
        ...

    def restore(self, state: dict) -> None:
        """Back to a `state` of a follower built with the same plan, robot and config."""
        ...


FollowerFactory = Callable[..., Follower]  # factory(plan, robot, cfg_or_None) -> Follower


FOLLOWERS: Registry[FollowerFactory] = Registry("follower")  # filled by `common.follower`'s modules


def register_follower(name: str, factory: FollowerFactory) -> None:
    """Add a follower factory ``factory(plan, robot, cfg_or_None)`` under ``name`` (taken: ConfigError)."""
    FOLLOWERS.register(name)(factory)


def make_follower(name: str, *, plan: Any, robot: RobotConfig, cfg: Any = None) -> Follower:
    """Build the follower registered under ``name``; an unknown name is a ConfigError."""
    return FOLLOWERS.get_factory(name)(plan, robot, cfg)
