"""The in-process runner's Rerun observer: one `mission.rrd` with everything of one mission."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.mission.runner import StepRecord
from common.mission.setup import MissionSetup
from common.mission.sim_side import SimulationSide
from services.viz.rerun_log import DISCARDED, OBSERVED, UNSEEN, MissionLogger, log_cmd, open_recording


class RerunMissionObserver:
    """Logs every step; the scan and the observed layer are decimated to keep files small."""

    def __init__(
        self,
        path: Path | None = None,
        *,
        connect: str | None = None,
        scan_every: int = 5,
        observed_every: int = 10,
    ) -> None:
        self._path = path
        self._connect = connect
        self._scan_every = scan_every
        self._observed_every = observed_every
        self._log: MissionLogger | None = None
        self._setup: MissionSetup | None = None
        self._observed: np.ndarray | None = None  # the planner's observed cells, from the deltas

    def on_setup(self, setup: MissionSetup, mission_id: str) -> None:
        rec = open_recording(
            mission_id,
            service=self._path.stem if self._path else "mission",
            out_dir=self._path.parent if self._path else None,
            connect=self._connect,
            mission=setup.cfg,
        )
        self._setup = setup
        self._log = MissionLogger(rec, setup.scenario.grid)
        self._log.log_map(setup.plan)
        self._observed = np.zeros(setup.target.shape, dtype=bool)

    def on_step(self, record: StepRecord) -> None:
        log, setup, observed = self._log, self._setup, self._observed
        assert log is not None and setup is not None and observed is not None
        pose = record.sensed.pose
        k = pose.step
        observed.flat[record.perception.observed.cells_flat] = True
        log.set_time(k, pose.stamp_s)
        log.log_pose(pose, setup.cfg.robot.radius_m)
        if k % self._scan_every == 0:
            log.log_scan(record.sensed.scan, pose)
        log.log_obstacles(record.perception.obstacles)
        log.log_areas(record.perception.areas)
        log.log_planner(record.planner.goal, record.planner.path, record.planner.status)
        log.log_people_truth(record.people)
        log_cmd(log.rec, record.cmd)
        if k % self._observed_every == 0:
            target = setup.target
            classes = np.zeros(target.shape, dtype=np.uint8)
            classes[target] = DISCARDED  # neither observed nor remaining: given up
            classes[target & observed] = OBSERVED
            classes[record.remaining] = UNSEEN
            log.log_cells(classes)

    def on_end(self, summary: dict, side: SimulationSide) -> None:
        if self._log is not None:
            self._log.set_time(side.sim.step_index, side.sim.time_s)
            self._log.log_end(summary)
            self._log.rec.flush()
