"""The follower stage (Sec. 7.2.3): pose + path + obstacle returns (ObstaclePoints) -> velocity command.

With ``safety_layer`` the follower's command goes through the people-aware safety layer
(`common.follower.people_safety`), which also needs the tracked people (perception's Obstacles of
the same step)."""

from __future__ import annotations

from typing import Any

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.follower.base import make_follower
from common.follower.people_safety import SafetyLayer, SafetyLayerConfig, TrackedPeople
from common.mission.convert import pose_of
from common.offline.plan import OfflinePlan
from common.robot import RobotConfig

_STATE_VERSION = 2  # of `FollowerStage.state` (1: a pickled dict holding the plan)


class FollowerStage:
    def __init__(
        self, plan: OfflinePlan, *, robot: RobotConfig, follower: str, dt_s: float,
        safety_layer: bool = False, follower_cfg: Any = None, safety_cfg: SafetyLayerConfig | None = None,
    ) -> None:
        """``follower_cfg``: the follower's own config (None: its defaults); ``safety_cfg``: the layer's."""
        self._plan, self._robot, self._name = plan, robot, follower
        self._follower_cfg, self._safety_cfg = follower_cfg, safety_cfg
        self._follower = make_follower(follower, plan=plan, robot=robot, cfg=follower_cfg)
        self._dt_s = dt_s
        self._path_xy = np.zeros((0, 2))
        self._safety = (SafetyLayer(plan.grid, plan.d_so_m, robot, safety_cfg)  # stateless
                        if safety_layer else None)

    @classmethod
    def for_mission(cls, plan: OfflinePlan, cfg: Any) -> FollowerStage:
        """The stage of a mission config (`common.mission.config.MissionConfig`)."""
        return cls(plan, robot=cfg.robot, follower=cfg.follower, dt_s=cfg.dt_s, safety_layer=cfg.safety_layer,
                   follower_cfg=cfg.follower_config, safety_cfg=cfg.people_safety)

    @property
    def safety(self) -> SafetyLayer | None:
        """The people-aware safety layer, None when off."""
        return self._safety

    # -- snapshots (services/runtime/checkpoint.py): a versioned dict of plain data -------------------------
    def state(self) -> dict:
        """The path followed and the follower's own `state()`; plan, robot and config come from the
        set-up (``follower`` and ``safety_layer`` are kept to refuse a state of another stage)."""
        return {"v": _STATE_VERSION, "follower": self._name, "safety_layer": self._safety is not None,
                "path_xy": self._path_xy, "follower_state": self._follower.state()}

    def restore(self, state: dict) -> None:
        """Back to a `state` of a stage built alike (the same plan, robot, follower and layer)."""
        where = "follower_stage"
        sc.check_version(state, where, _STATE_VERSION)
        if sc.text(state, "follower", where) != self._name:
            raise sc.StateError(f"{where}: a state of the {state['follower']!r} follower, "
                                f"this is {self._name!r}")
        if sc.boolean(state, "safety_layer", where) != (self._safety is not None):
            on = "on" if state["safety_layer"] else "off"
            raise sc.StateError(f"{where}: a state with the safety layer {on}")
        path = sc.array(state, "path_xy", where, np.float64, (None, 2))
        inner = _follower_state(sc.mapping(state, "follower_state", where), self._follower.state())
        self._path_xy = path
        self._follower.restore(inner)

    def stop(self, pose_in: m.Pose) -> m.CmdVel:
        """Zero velocity (watchdog: the path or the pose is too old to follow)."""
        self._follower.reset()
        return m.CmdVel(stamp_s=pose_in.stamp_s, step=pose_in.step, v_mps=0.0, w_rps=0.0)

    def update(
        self, pose_in: m.Pose, path_in: m.Path, points: m.ObstaclePoints, people: m.Obstacles | None = None
    ) -> m.CmdVel:
        """The command of the step; ``people`` (the tracks of the step) is read by the safety layer."""
        if self.path_changes(path_in):
            self._follower.reset()
            self._path_xy = path_in.points_xy
        return self._command(pose_in, points, people)

    def path_changes(self, path_in: m.Path) -> bool:
        """Whether ``path_in`` restarts the progress along the path: a new path (its content, not
        only the replanned flag: in real-time mode the message with the flag may have been superseded)."""
        return bool(path_in.replanned) or not np.array_equal(path_in.points_xy, self._path_xy)

    def preview(
        self, pose_in: m.Pose, points: m.ObstaclePoints, people: m.Obstacles | None = None
    ) -> tuple[m.CmdVel, tuple]:
        """The command `update` gives if the step's path does not change it; and the state before.

        The follower's state moves on as in `update`; `undo` with the returned token goes back (its
        `state`: the followers only rebind what it holds, never write into its arrays).
        """
        token = (self._path_xy, self._follower.state())
        return self._command(pose_in, points, people), token

    def undo(self, token: tuple) -> None:
        """Back to the state before the `preview` that returned ``token``."""
        self._path_xy, state = token
        self._follower.restore(state)

    def _command(self, pose_in: m.Pose, points: m.ObstaclePoints, people: m.Obstacles | None) -> m.CmdVel:
        pose, velocity = pose_of(pose_in), (pose_in.v_mps, pose_in.w_rps)
        v, w = self._follower.command(
            pose=pose,
            velocity=velocity,
            path_xy=self._path_xy,
            obstacle_points_xy=points.points_xy,
            dt_s=self._dt_s,
        )
        if self._safety is not None:
            v, w = self._safety.filter(
                pose=pose, velocity=velocity, command=(v, w), people=tracked_people(people),
                obstacle_points_xy=points.points_xy, dt_s=self._dt_s,
            )
        return m.CmdVel(stamp_s=pose_in.stamp_s, step=pose_in.step, v_mps=float(v), w_rps=float(w))


def tracked_people(people: m.Obstacles | None) -> TrackedPeople:
    """The visible, alive tracks of an Obstacles message (none without one): a track out of view
    stays at its last position, which the robot cannot predict from."""
    if people is None:
        return TrackedPeople.empty()
    keep = np.asarray(people.visible, dtype=bool) & np.asarray(people.alive, dtype=bool)
    return TrackedPeople(
        positions_xy=np.asarray(people.positions_xy, dtype=np.float64).reshape(-1, 2)[keep],
        velocities_xy=np.asarray(people.velocities_xy, dtype=np.float64).reshape(-1, 2)[keep],
        radii_m=np.asarray(people.radii_m, dtype=np.float64).reshape(-1)[keep],
    )


def _follower_state(got: dict, fresh: dict) -> dict:
    """A follower's stored `state()` checked against a fresh one's: the same keys, numbers, None or
    arrays of the fresh one's dtype (float64 where it holds None; a path [N, 2], a point [2], other
    arrays 1-D)."""
    where = "follower_stage.follower_state"
    if set(got) != set(fresh):
        raise sc.StateError(f"{where}: keys {sorted(got)}, expected {sorted(fresh)}")
    out = {}
    for key, value in got.items():
        if isinstance(value, np.ndarray):
            shape = (None, 2) if key == "path" else (2,) if key.endswith("_xy") else (None,)
            like = fresh[key]
            dtype = like.dtype if isinstance(like, np.ndarray) else np.float64
            value = sc.array(got, key, where, dtype, shape)
        elif value is not None and type(value) not in (bool, int, float):
            raise sc.StateError(f"{where}.{key}: expected a number, an array or nil, "
                                f"got {type(value).__name__}")
        elif isinstance(fresh[key], (int, np.integer)) and type(value) is not int:
            raise sc.StateError(f"{where}.{key}: expected an integer")
        out[key] = value
    return out
