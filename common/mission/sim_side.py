"""The simulator's side of a mission: truth, the lockstep clock, end conditions and metrics.

Used by the in-process runner and by `services/simulator`. Step k: `sense()` gives the pose,
scan and clock of step k; the planning side answers with the command of step k; `advance()`
applies it, checks the end conditions (collision, time limit, the planner's status) and
accumulates the metrics of Sec. 8.1.4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common import state_codec as sc
from common.mission.convert import pose_msg, scan_msg
from common.mission.setup import MissionSetup
from common.mission.social_metrics import collision_report, edge_distances_m, space_of, time_to_collision_s
from common.sim.world import Simulator

END_REASONS = ("complete", "collision", "timeout", "stuck", "stopped")
_STATE_VERSION = 1  # of `SimulationSide.state`


@dataclass(frozen=True, eq=False)
class Sensed:
    clock: m.Clock
    pose: m.Pose
    scan: m.Scan


@dataclass
class TruthMetrics:
    path_length_m: float = 0.0
    clearances_m: list[float] = field(default_factory=list)  # robot footprint to nearest person, per step
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, yaw)
    personal_s: float = 0.0  # time with the nearest person in HuNavSim's personal space, s
    intimate_s: float = 0.0  # time with the nearest person in HuNavSim's intimate space, s
    min_ttc_s: float = math.inf  # smallest time to collision (social_metrics), s
    collision: dict | None = None  # speeds and who moved at a collision with a person


@dataclass(frozen=True, eq=False)
class StepPreview:
    """Step k+1 computed ahead for one command of step k (`SimulationSide.preview`)."""

    step: int  # k: the step whose command this assumes
    v_mps: float  # the command assumed
    w_rps: float
    world: Simulator  # the world at step k+1
    collision: str | None  # `Simulator.collision` of that world
    clearance_m: float  # `Simulator.person_clearance_m` of that world
    sensed: Sensed  # `SimulationSide.sense` of that world

    def matches(self, cmd: m.CmdVel, step: int) -> bool:
        return step == self.step and cmd.v_mps == self.v_mps and cmd.w_rps == self.w_rps


class SimulationSide:
    def __init__(self, setup: MissionSetup) -> None:
        cfg = setup.cfg
        self.setup = setup
        self.sim = Simulator(
            setup.scenario.grid,
            robot=cfg.robot,
            start=setup.start,
            people_regions=setup.scenario.people_regions,
            n_people=setup.n_people,
            speed=cfg.obstacle_speed,
            seed=cfg.seed,
            crowd=cfg.crowd,
            attentiveness=cfg.attentiveness,
            cfg=cfg.sim,
            social=cfg.social_force,
        )
        self.metrics = TruthMetrics()
        self.end_reason: str | None = None
        self.collision_with: str | None = None
        self.last_status: m.MissionStatus | None = None
        self._sensed_ahead: Sensed | None = None  # the next step's sensing, from an adopted preview
        self._record()

    # -- snapshots (services/runtime/checkpoint.py) -------------------------------------------------------
    def state(self) -> dict:
        """The world, the metrics so far, the end and the sensing of an adopted preview, as plain data."""
        met = self.metrics
        ahead = self._sensed_ahead
        return {
            "v": _STATE_VERSION, "sim": self.sim.state(),
            "metrics": {"path_length_m": met.path_length_m,
                        "clearances_m": np.asarray(met.clearances_m, dtype=np.float64),
                        "trajectory": self.trajectory_array(), "personal_s": met.personal_s,
                        "intimate_s": met.intimate_s, "min_ttc_s": met.min_ttc_s, "collision": met.collision},
            "end_reason": self.end_reason, "collision_with": self.collision_with,
            "last_status": None if self.last_status is None else m.encode(self.last_status),
            "sensed_ahead": None if ahead is None else [m.encode(ahead.clock), m.encode(ahead.pose),
                                                        m.encode(ahead.scan)],
        }

    def restore(self, state: dict) -> None:
        """Back to a `state` of a side built from the same set-up."""
        where = "simulation_side"
        sc.check_version(state, where, _STATE_VERSION)
        mw = f"{where}.metrics"
        met = sc.mapping(state, "metrics", where)
        collision = met.get("collision")
        if collision is not None and not isinstance(collision, dict):
            raise sc.StateError(f"{mw}.collision: expected a map or nil")
        metrics = TruthMetrics(
            path_length_m=sc.number(met, "path_length_m", mw),
            clearances_m=sc.array(met, "clearances_m", mw, np.float64, 1).tolist(),
            trajectory=[tuple(r) for r in sc.array(met, "trajectory", mw, np.float64, (None, 4)).tolist()],
            personal_s=sc.number(met, "personal_s", mw), intimate_s=sc.number(met, "intimate_s", mw),
            min_ttc_s=sc.number(met, "min_ttc_s", mw), collision=collision,
        )
        end = sc.text(state, "end_reason", where, opt=True)
        hit = sc.text(state, "collision_with", where, opt=True)
        status = ahead = None
        try:
            raw = state.get("last_status")
            status = None if raw is None else m.decode(raw, m.MissionStatus)
            raw = state.get("sensed_ahead")
            if raw is not None:
                if not (isinstance(raw, list) and len(raw) == 3):
                    raise sc.StateError(f"{where}.sensed_ahead: expected [clock, pose, scan]")
                ahead = Sensed(m.decode(raw[0], m.Clock), m.decode(raw[1], m.Pose), m.decode(raw[2], m.Scan))
        except m.MessageError as exc:
            raise sc.StateError(f"{where}: a stored message is not valid ({exc})") from None
        self.sim.restore(sc.mapping(state, "sim", where))
        self.metrics, self.end_reason, self.collision_with = metrics, end, hit
        self.last_status, self._sensed_ahead = status, ahead

    @property
    def step(self) -> int:
        return self.sim.step_index

    def sense(self) -> Sensed:
        ahead = self._sensed_ahead
        if ahead is not None and ahead.pose.step == self.sim.step_index:
            self._sensed_ahead = None
            return ahead
        return _sense(self.sim)

    def preview(self, cmd: m.CmdVel) -> StepPreview:
        """What `advance` with ``cmd`` (and a running status) then `sense` would give; changes nothing.

        The simulator process computes it from the follower's preview of the command while the
        planner finishes the step; `advance` uses it when the real command is the same.
        """
        ahead = self.sim.preview_step(cmd.v_mps, cmd.w_rps)
        return StepPreview(
            step=self.sim.step_index,
            v_mps=cmd.v_mps,
            w_rps=cmd.w_rps,
            world=ahead,
            collision=ahead.collision(),
            clearance_m=ahead.person_clearance_m(),
            sensed=_sense(ahead),
        )

    def advance(
        self, cmd: m.CmdVel, status: m.MissionStatus, preview: StepPreview | None = None
    ) -> str | None:
        """Apply the command of this step; return the end reason once the mission is over.

        With a ``preview`` of this very step and command, its world is adopted instead of stepping
        again (the same world, bit for bit); any other preview is ignored.
        """
        self.last_status = status
        if status.state != "running":
            self.end_reason = status.state
            return self.end_reason
        before = self.sim.robot_pose
        people_before = self.sim.crowd.pose[:, :2].copy()
        use = preview is not None and preview.matches(cmd, self.sim.step_index)
        if use:
            self.sim.adopt(preview.world)
        else:
            self.sim.step(cmd.v_mps, cmd.w_rps)
        after = self.sim.robot_pose
        self.metrics.path_length_m += math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)
        self._record(preview.clearance_m if use else None)
        hit = preview.collision if use else self.sim.collision()
        self._social(before, people_before, hit)
        if use:
            self._sensed_ahead = preview.sensed
        if hit is not None:
            self.collision_with = hit
            self.end_reason = "collision"
        elif self.sim.time_s >= self.setup.cfg.max_time_s - 1e-9:
            self.end_reason = "timeout"
        return self.end_reason

    def _record(self, clearance_m: float | None = None) -> None:
        p = self.sim.robot_pose
        self.metrics.trajectory.append((self.sim.time_s, p.x_m, p.y_m, p.yaw_rad))
        clearance = self.sim.person_clearance_m() if clearance_m is None else clearance_m
        if math.isfinite(clearance):
            self.metrics.clearances_m.append(clearance)

    def _social(self, before, people_before: np.ndarray, hit: str | None) -> None:
        """The social metrics of the step just made (`common.mission.social_metrics`)."""
        people_xy = self.sim.crowd.pose[:, :2]
        if people_xy.shape[0] == 0:
            return
        dt = self.sim.cfg.dt_s
        p, radius = self.sim.robot_pose, self.sim.robot.radius_m
        robot_xy = np.array([p.x_m, p.y_m])
        robot_v = (robot_xy - np.array([before.x_m, before.y_m])) / dt
        people_v = (people_xy - people_before) / dt
        d = edge_distances_m(robot_xy, radius, people_xy)
        met = self.metrics
        space = space_of(float(d.min()))
        if space == "personal":
            met.personal_s += dt
        elif space == "intimate":
            met.intimate_s += dt
        ttc = float(time_to_collision_s(robot_xy, robot_v, radius, people_xy, people_v).min())
        met.min_ttc_s = min(met.min_ttc_s, ttc)
        if hit == "person":
            j = int(np.argmin(d))
            met.collision = collision_report(robot_xy, robot_v, people_xy[j], people_v[j])

    def trajectory_array(self) -> np.ndarray:
        return np.asarray(self.metrics.trajectory, dtype=np.float64).reshape(-1, 4)


def _sense(sim: Simulator) -> Sensed:
    k, t = sim.step_index, sim.time_s
    return Sensed(
        clock=m.Clock(step=k, time_s=t),
        pose=pose_msg(sim.robot_pose, sim.robot_velocity, stamp_s=t, step=k),
        scan=scan_msg(sim.scan(), step=k, robot=sim.robot_pose),
    )
