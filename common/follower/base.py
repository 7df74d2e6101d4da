"""The path-follower interface and registry (paper Sec. 7.2.3: "it could be substituted by other
reactive planners").

A follower turns the low-level path and the current laser returns into one velocity command per
control period. Followers are built by name with `make_follower`; "paper" is Alg. 4-5
(`common.follower.paper`); others (e.g. "dwa") register with `register_follower`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from common.errors import ConfigError
from common.geometry import Pose2D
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


FollowerFactory = Callable[..., Follower]  # factory(plan, robot, cfg_or_None) -> Follower


def _paper_factory(plan: Any, robot: RobotConfig, cfg: Any = None) -> Follower:
    from common.follower.paper import PaperFollower, PaperFollowerConfig  # late: paper imports nothing here

    return PaperFollower(plan, robot, cfg if cfg is not None else PaperFollowerConfig())


def _dwa_factory(plan: Any, robot: RobotConfig, cfg: Any = None) -> Follower:
    from common.follower.dwa import DwaFollower  # late, as "paper"

    return DwaFollower(plan, robot, cfg)


FOLLOWERS: dict[str, FollowerFactory] = {
    "paper": _paper_factory,
    "dwa": _dwa_factory,  # Dynamic Window Approach (Sec. 8.3.2, 8.4)
}


def register_follower(name: str, factory: FollowerFactory) -> None:
    """Add a follower factory ``factory(plan, robot, cfg_or_None)`` under ``name``."""
    if not isinstance(name, str) or not name:
        raise ConfigError("a follower name must be a non-empty string")
    FOLLOWERS[name] = factory


def make_follower(name: str, *, plan: Any, robot: RobotConfig, cfg: Any = None) -> Follower:
    """Build the follower registered under ``name``; an unknown name is a ConfigError."""
    try:
        factory = FOLLOWERS[name]
    except (KeyError, TypeError):
        choices = ", ".join(sorted(FOLLOWERS))
        raise ConfigError(f"unknown follower {name!r}; choose one of: {choices}") from None
    return factory(plan, robot, cfg)
