"""The simulated world: the truth the planner never reads (paper Sec. 8.1).

The paper ran its missions in Stage; ``Simulator`` plays that role in-process. One
step of ``cfg.dt_s`` (default 0.1 s):

1. the robot's command is clipped and rate-limited and its pose integrated along
   the arc (``kinematics.py``);
2. every person moves one step of its current manoeuvre, redrawn when the next
   pose would hit a static obstacle or leave its region (``people.py``, Sec. 8.1.2);
   with ``crowd="reactive"`` the manoeuvres set the desired velocities of a social force
   model in which people avoid each other and, once they see it, the robot at its pose
   before the step (``reactive_crowd.py``, ``social_force.py``).

Nothing physical stops the robot: a collision is *reported* by ``collision()``
("wall" before "person") and ``person_clearance_m()`` measures the social distance
(Sec. 8.1.4), the mission runner decides what to do with them. ``scan()`` returns
the laser sweep of the current state (``laser.py``), stamped with ``time_s``.

All randomness comes from one ``numpy.random.Generator(PCG64(seed))``: the same
seed gives bit-identical people trajectories and scans.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon

from common import state_codec as sc
from common.errors import ScenarioError
from common.geometry import Pose2D, wrap_angle_rad
from common.grid import GridMap
from common.robot import RobotConfig
from common.scan import LaserScan
from common.sim.collision import BlockedField, disc_hits_blocked, disc_rect_clearance_m, point_rect_distance_m
from common.sim.config import SimConfig
from common.sim.kinematics import integrate_arc, limit_command
from common.sim.laser import LaserModel
from common.sim.people import Crowd, person_speeds
from common.sim.reactive_crowd import ReactiveCrowd
from common.world_config import CROWDS, SocialForceConfig

_STATE_VERSION = 1  # of `Simulator.state`


class Simulator:
    """A differential-drive disc robot with a 360 deg laser among randomly moving people."""

    def __init__(
        self,
        grid: GridMap,
        *,
        robot: RobotConfig,
        start: Pose2D,
        people_regions: Sequence[Polygon] = (),
        n_people: int = 0,
        speed: str = "slow",
        seed: int,
        cfg: SimConfig = SimConfig(),  # noqa: B008 - frozen, immutable default
        crowd: str = "paper",
        attentiveness: float = 1.0,
        social: SocialForceConfig | None = None,  # the reactive crowd's forces; None = the defaults
    ) -> None:
        v_p, w_p = person_speeds(robot, speed)
        if not all(math.isfinite(v) for v in (start.x_m, start.y_m, start.yaw_rad)):
            raise ScenarioError(f"robot start {start} must be finite")
        if not grid.is_free_point(start.xy):
            where = f"({start.x_m:.3f}, {start.y_m:.3f})"
            raise ScenarioError(f"robot start {where} is not on a free cell of map {grid.name!r}")
        self.grid = grid
        self.robot = robot
        self.cfg = cfg
        self.speed = speed
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._field = BlockedField.from_grid(grid)
        self._laser = LaserModel(self._field, cfg)
        self._x, self._y = float(start.x_m), float(start.y_m)
        self._yaw = float(wrap_angle_rad(start.yaw_rad))
        self._v, self._w = 0.0, 0.0
        self._step = 0
        if crowd not in CROWDS:
            raise ScenarioError(f"crowd must be one of {', '.join(CROWDS)}, got {crowd!r}")
        people = dict(regions=people_regions, n_people=n_people, v_mps=v_p, w_rps=w_p, start_xy=start.xy,
                      cfg=cfg, rng=self._rng)
        if crowd == "reactive":  # social forces; the attentive avoid the robot once they see it
            self._crowd: Crowd = ReactiveCrowd(self._field, **people, attentiveness=attentiveness,
                                               robot_radius_m=robot.radius_m, social=social)
        else:
            self._crowd = Crowd(self._field, **people)
        self._crowd_next: Crowd | None = None  # the people's next step, drawn ahead (prepare_step)

    # -- snapshots (services/runtime/checkpoint.py) ----------------------------------
    def state(self) -> dict:
        """What moves, as plain data: robot, clock, the RNG's state and the crowd (and its step drawn
        ahead). The grid, the blocked field and the laser tables come from the set-up again."""
        rng = self._rng.bit_generator.state
        return {"v": _STATE_VERSION, "x": self._x, "y": self._y, "yaw": self._yaw, "v_mps": self._v,
                "w_rps": self._w, "step": self._step,
                "rng": {"state": str(rng["state"]["state"]), "inc": str(rng["state"]["inc"]),
                        "has_uint32": int(rng["has_uint32"]), "uinteger": int(rng["uinteger"])},
                "crowd": self._crowd.state(),
                "crowd_next": None if self._crowd_next is None else self._crowd_next.state()}

    def restore(self, state: dict) -> None:
        """Back to a `state` of a simulator built with the same set-up (the same grid, crowd and seed)."""
        where = "simulator"
        sc.check_version(state, where, _STATE_VERSION)
        x, y, yaw = (sc.number(state, k, where) for k in ("x", "y", "yaw"))
        v, w = sc.number(state, "v_mps", where), sc.number(state, "w_rps", where)
        step = sc.integer(state, "step", where)
        rng = sc.mapping(state, "rng", where)
        try:
            bits = {"bit_generator": "PCG64", "state": {"state": int(sc.text(rng, "state", "simulator.rng")),
                                                        "inc": int(sc.text(rng, "inc", "simulator.rng"))},
                    "has_uint32": sc.integer(rng, "has_uint32", "simulator.rng"),
                    "uinteger": sc.integer(rng, "uinteger", "simulator.rng")}
            gen = np.random.Generator(np.random.PCG64())
            gen.bit_generator.state = bits
        except (ValueError, TypeError, OverflowError) as exc:
            raise sc.StateError(f"simulator.rng: not a PCG64 state ({exc})") from None
        crowd = self._crowd
        crowd.restore(sc.mapping(state, "crowd", where))
        nxt_state = state.get("crowd_next")
        nxt = None
        if nxt_state is not None:
            nxt = copy.copy(crowd)
            nxt.restore(sc.mapping(state, "crowd_next", where))
        if step < 0:
            raise sc.StateError(f"simulator.step: {step} < 0")
        self._x, self._y, self._yaw, self._v, self._w, self._step = x, y, yaw, v, w, step
        self._rng.bit_generator.state = gen.bit_generator.state
        self._crowd_next = nxt

    # -- state ---------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._step * self.cfg.dt_s

    @property
    def step_index(self) -> int:
        return self._step

    @property
    def robot_pose(self) -> Pose2D:
        return Pose2D(self._x, self._y, self._yaw)

    @property
    def robot_velocity(self) -> tuple[float, float]:
        """(v_mps, w_rps) applied during the last step."""
        return self._v, self._w

    @property
    def crowd(self) -> Crowd:
        return self._crowd

    def people(self) -> np.ndarray:
        """float64 [N, 5]: (x, y, yaw, length, width) of every person (a copy)."""
        return self._crowd.rects().copy()

    # -- dynamics ------------------------------------------------------------
    def step(self, v_cmd_mps: float, w_cmd_rps: float) -> None:
        """Advance the world by ``cfg.dt_s`` with the robot commanded (v, w)."""
        dt = self.cfg.dt_s
        robot_xy = np.array([self._x, self._y])  # where the people see the robot during the step
        v, w = limit_command(
            v_cmd_mps, w_cmd_rps, v_now_mps=self._v, w_now_rps=self._w, robot=self.robot, dt_s=dt
        )
        x, y, yaw = integrate_arc(self._x, self._y, self._yaw, v, w, dt)
        self._x, self._y, self._yaw = float(x), float(y), float(yaw)
        self._v, self._w = v, w
        if self._crowd_next is None:
            self._crowd.step(self._rng, robot_xy=robot_xy)
        else:
            self._crowd, self._crowd_next = self._crowd_next, None
        self._step += 1

    def preview_step(self, v_cmd_mps: float, w_cmd_rps: float) -> Simulator:
        """The world one step ahead under (v, w); this one is left as it is.

        The preview shares the static parts (grid, blocked field, laser tables, RNG) and owns the
        moving ones; `adopt` makes it the current state. Stepping and previewing-then-adopting give
        the same world bit for bit (the people's step is drawn once, by ``prepare_step``). The
        simulator process uses it to compute step k+1 while the command of step k is on its way.
        """
        self.prepare_step()
        ahead = object.__new__(Simulator)  # a shallow copy: the static parts are shared
        ahead.__dict__.update(self.__dict__)
        ahead._crowd_next = self._crowd_next  # the prepared step, taken by ``ahead.step``
        ahead.step(v_cmd_mps, w_cmd_rps)
        return ahead

    def adopt(self, ahead: Simulator) -> None:
        """Take the state of a ``preview_step`` of this world (the same object stays current)."""
        if ahead._step != self._step + 1 or ahead._field is not self._field:
            raise ValueError("adopt takes a preview_step of this world's current step")
        self.__dict__.update(ahead.__dict__)

    def prepare_step(self) -> None:
        """Move the people of the next step now, ahead of ``step``.

        The people's motion does not depend on the robot's command, so the simulator process draws
        it while the planning side computes that command (the lockstep critical path gets shorter).
        ``step`` then takes it: the world evolves bit-identically with or without this call.
        Until then every query (scan, collision, people) still sees the current step.
        """
        if self._crowd_next is not None:
            return
        nxt = copy.copy(self._crowd)
        for name, value in vars(self._crowd).items():
            if isinstance(value, np.ndarray):
                setattr(nxt, name, value.copy())
        nxt.step(self._rng, robot_xy=np.array([self._x, self._y]))
        self._crowd_next = nxt

    # -- sensing and metrics -------------------------------------------------
    def scan(self) -> LaserScan:
        """The laser sweep of the current state, stamped ``time_s``."""
        return self._laser.scan(self.robot_pose, self._crowd.rects(), self.time_s)

    def collision(self) -> str | None:
        """"wall" if the robot disc overlaps a blocked cell, else "person" if it overlaps a person."""
        centre = np.array([self._x, self._y])
        if disc_hits_blocked(self._field, centre, self.robot.radius_m):
            return "wall"
        rects = self._crowd.rects()
        if rects.shape[0] and np.any(point_rect_distance_m(centre, rects) < self.robot.radius_m):
            return "person"
        return None

    def person_clearance_m(self) -> float:
        """Gap between the robot disc and the nearest person rectangle (0 touching, inf no people)."""
        if self._crowd.count == 0:
            return math.inf
        gaps = disc_rect_clearance_m(np.array([self._x, self._y]), self.robot.radius_m, self._crowd.rects())
        return float(gaps.min())
