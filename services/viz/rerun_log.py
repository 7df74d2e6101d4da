"""Rerun logging adapter: turns mission messages into Rerun entities (never called by algorithms).

Frames (everything in metres, radians about +z):
    /                       the screen of the 2-D view (x right, y down, Rerun's 2-D convention)
    /world                  the map frame: x east, y north (a static y flip places it under /)
    /world/map, /world/partitions, /world/observed
                            images of the grid, placed in the map frame by a static Transform3D
                            (``world_from_image``: the grid's origin, yaw and resolution)
    /world/robot            the robot's frame (base_link): a Transform3D per control step
    /world/robot/laser      the laser's frame (its mount on the robot)
    /world/robot/laser/scan the scan's returns, in the laser frame

Entity tree (one per mission, shared by every process under one recording id):
    world/map, world/partitions, world/graph/{edges,nodes}     static, logged once
    world/observed                                             class image: observed / unseen / discarded
    world/robot/{body,heading}, world/robot/laser/scan         the robot and its scan
    world/people/seen, world/people/truth                      tracks (robot's view) / simulator truth
    world/dynamic_areas/{dense,non_dense}                      hulls of Sec. 7.2.1
    world/planner/{goal,path}                                  goal x_g and path pi
    events                                                     TextLog: goal chosen, wait, area turned
                                                               dense, collision, end of the mission
    metrics/*                                                  scalars over simulated time (`SERIES`)
Classes (names and colours) come from one AnnotationContext on /world (`CLASSES`) and one on
/world/partitions (one class per partition). Layers have a draw order (`DRAW_ORDER`).
Timelines: ``step`` (control step k) and ``sim_time`` (simulated seconds from the message stamps).
The mission's parameters are recording properties (``mission``); the recording is named after them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from common import messages as m
from common.grid import GridMap
from common.offline.plan import OfflinePlan

APP_ID = "mada"
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"  # what `rerun` listens on by default

# class id -> (name, RGBA); the cell classes double as the pixel values of /world/observed
CLASSES: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    0: ("not a target cell", (0, 0, 0, 0)),
    1: ("observed cell", (255, 255, 255, 90)),
    2: ("unseen cell", (40, 190, 70, 190)),
    3: ("discarded cell", (225, 165, 30, 220)),
    10: ("dense dynamic area", (220, 30, 30, 255)),
    11: ("non-dense dynamic area", (255, 160, 0, 255)),
    20: ("robot", (30, 60, 230, 255)),
    21: ("path", (30, 60, 230, 255)),
    22: ("goal", (255, 0, 200, 255)),
    23: ("laser return", (0, 150, 0, 255)),
    24: ("person in sight", (140, 40, 200, 255)),
    25: ("person out of sight (remembered)", (150, 150, 150, 255)),
    26: ("person (simulator truth)", (90, 30, 120, 255)),
    27: ("partition graph", (60, 110, 230, 120)),
}
OBSERVED, UNSEEN, DISCARDED = 1, 2, 3
DENSE, NON_DENSE = 10, 11
ROBOT, PATH, GOAL, RETURN, PERSON, PERSON_LOST, PERSON_TRUTH, GRAPH = 20, 21, 22, 23, 24, 25, 26, 27

# higher is drawn on top
DRAW_ORDER = {
    "map": -30.0, "partitions": -25.0, "observed": -20.0, "graph": -10.0, "areas": 0.0, "path": 5.0,
    "truth": 8.0, "people": 10.0, "scan": 12.0, "goal": 14.0, "robot": 20.0,
}

# every scalar series any process logs, by view of the blueprint (tests check the recordings against it)
SERIES: dict[str, tuple[str, ...]] = {
    "monitored share": ("metrics/monitored_ratio",),
    "discarded cells by reason": tuple(f"metrics/discarded_cells/{r}" for r in m.DISCARD_REASONS),
    "speed (m/s): robot and command": ("metrics/v_mps", "metrics/cmd/v_mps"),
    "turn rate (rad/s): robot and command": ("metrics/w_rps", "metrics/cmd/w_rps"),
    "clearance to people (m)": ("metrics/clearance_m",),
    "planning time (ms)": ("metrics/planning_ms",),
}


def blueprint() -> rrb.Blueprint:
    series = [
        rrb.TimeSeriesView(name=name, origin="/metrics", contents=[f"/{p}" for p in paths])
        for name, paths in SERIES.items()
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="map (metres)", origin="/", contents=["/world/**"]),
                rrb.TextLogView(name="events", origin="/events"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(*series),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # a file opens at its end, a live view follows the newest step
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"),
    )


def open_recording(
    mission_id: str,
    *,
    service: str,
    out_dir: Path | None = None,
    connect: str | None = None,
    mission=None,
) -> rr.RecordingStream:
    """A recording stream for one process: saved to ``out_dir/<service>.rrd`` or streamed to a viewer.

    ``mission`` (a MissionConfig) becomes the recording's properties and name.
    """
    rec = rr.RecordingStream(APP_ID, recording_id=mission_id)
    if connect is not None:
        rec.connect_grpc(connect)
    elif out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        rec.save(str(out_dir / f"{service}.rrd"))
    rec.send_blueprint(blueprint())
    if mission is not None:
        describe_mission(rec, mission, mission_id=mission_id, service=service)
    return rec


def recording_name(mission) -> str:
    people = "default" if mission.obstacles is None else str(mission.obstacles)
    return (
        f"mada {mission.map} · {mission.strategy}/{mission.follower} · {people} {mission.obstacle_speed} "
        f"people · seed {mission.seed}"
    )


def describe_mission(rec: rr.RecordingStream, mission, *, mission_id: str, service: str) -> None:
    """The mission's parameters as recording properties (``mission``), and the recording's name."""
    values: dict[str, object] = {"mission_id": mission_id}
    for key, v in mission.to_flat().items():  # the mission's fields, then "section.field"
        if v is None:
            values[key] = "default" if "." not in key else "none"  # a mission's None: the scenario's value
        elif isinstance(v, list):
            values[key] = ",".join(f"{x:g}" for x in v)
        else:
            values[key] = v
    rec.send_recording_name(recording_name(mission))
    rec.send_property("mission", rr.AnyValues(**values))
    rec.send_property("process", rr.AnyValues(service=service))


def cell_classes(target: np.ndarray, observed: np.ndarray, discarded: np.ndarray) -> np.ndarray:
    """uint8 [H, W]: 0 outside the target, else observed / discarded / unseen (`CLASSES`)."""
    out = np.zeros(target.shape, dtype=np.uint8)
    out[target] = UNSEEN
    out[target & discarded] = DISCARDED
    out[target & observed] = OBSERVED
    return out


def log_cmd(rec: rr.RecordingStream, cmd: m.CmdVel) -> None:
    """The follower's command (Sec. 7.2.3)."""
    rec.set_time("step", sequence=cmd.step)
    rec.set_time("sim_time", duration=cmd.stamp_s)
    rec.log("metrics/cmd/v_mps", rr.Scalars(cmd.v_mps))
    rec.log("metrics/cmd/w_rps", rr.Scalars(cmd.w_rps))


def _annotation_context() -> rr.AnnotationContext:
    return rr.AnnotationContext(
        [rr.AnnotationInfo(id=i, label=name, color=rgba) for i, (name, rgba) in CLASSES.items()]
    )


def _partition_palette(n: int) -> np.ndarray:
    """The offline figure's partition colours (services/viz/figures.py), as uint8 RGB."""
    rng = np.random.default_rng(7)
    return (rng.uniform(0.55, 0.95, size=(max(n, 1), 3)) * 255).astype(np.uint8)


def _rotation_z(yaw_rad: float) -> rr.RotationAxisAngle:
    return rr.RotationAxisAngle(axis=(0.0, 0.0, 1.0), radians=float(yaw_rad))


class MissionLogger:
    """Logs the messages of one mission into a recording stream (one per process).

    It remembers what it logged last, to turn changes into events (a new goal, a wait, an area
    that became dense, the end of the mission).
    """

    def __init__(self, rec: rr.RecordingStream, grid: GridMap) -> None:
        self.rec = rec
        self.grid = grid
        self._body_logged = False
        self._laser_mount: tuple[float, float, float] | None = None
        self._goal_key: tuple | None = None
        self._dense_ids: set[int] = set()
        self._state = "running"

    def set_time(self, step: int, stamp_s: float) -> None:
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("sim_time", duration=float(stamp_s))

    def event(self, text: str, level: str = rr.TextLogLevel.INFO) -> None:
        self.rec.log("events", rr.TextLog(text, level=level))

    # -- static -----------------------------------------------------------------------------
    def _world_from_image(self) -> rr.Transform3D:
        g = self.grid
        return rr.Transform3D(
            translation=(g.origin_xy_m[0], g.origin_xy_m[1], 0.0),
            rotation_axis_angle=_rotation_z(g.origin_yaw_rad),
            scale=(g.resolution_m, g.resolution_m, 1.0),
        )

    def log_map(self, plan: OfflinePlan | None = None) -> None:
        g, rec = self.grid, self.rec
        rec.log("world", rr.Transform3D(scale=(1.0, -1.0, 1.0)), _annotation_context(), static=True)
        img = np.full(g.shape, 128, dtype=np.uint8)  # row 0 is the lowest y: image row v = grid row
        img[g.free] = 255
        img[g.occupied] = 40
        image = rr.Image(img, draw_order=DRAW_ORDER["map"])
        rec.log("world/map", self._world_from_image(), image, static=True)
        rec.log("world/observed", self._world_from_image(), static=True)
        if plan is None:
            return
        labels = plan.partitions.labels
        n = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
        palette = _partition_palette(n)
        context = rr.AnnotationContext(
            [rr.AnnotationInfo(id=0, label="outside every partition", color=(0, 0, 0, 0))]
            + [rr.AnnotationInfo(id=i + 1, label=f"partition {i}", color=tuple(palette[i])) for i in range(n)]
        )
        seg = np.where(labels >= 0, labels + 1, 0).astype(np.uint16 if n < 65535 else np.uint32)
        rec.log(
            "world/partitions",
            self._world_from_image(),
            context,
            rr.SegmentationImage(seg, opacity=0.15, draw_order=DRAW_ORDER["partitions"]),
            static=True,
        )
        pts = plan.partitions.points_xy
        order = DRAW_ORDER["graph"]
        rec.log(
            "world/graph/nodes",
            rr.Points2D(pts, radii=0.08, class_ids=GRAPH, labels=[str(i) for i in range(len(pts))],
                        show_labels=False, draw_order=order),
            static=True,
        )
        edges = plan.graph.edges
        if len(edges):
            strips = np.stack([pts[edges[:, 0]], pts[edges[:, 1]]], axis=1)
            lines = rr.LineStrips2D(strips, radii=0.015, class_ids=GRAPH, draw_order=order)
            rec.log("world/graph/edges", lines, static=True)

    # -- per message ---------------------------------------------------------------------
    def log_pose(self, pose: m.Pose, robot_radius_m: float) -> None:
        rec = self.rec
        if not self._body_logged:
            self._body_logged = True
            a = np.linspace(0.0, 2 * np.pi, 33)
            circle = np.stack([robot_radius_m * np.cos(a), robot_radius_m * np.sin(a)], axis=1)
            order = DRAW_ORDER["robot"]
            body = rr.LineStrips2D([circle], radii=0.02, class_ids=ROBOT, draw_order=order)
            rec.log("world/robot/body", body, static=True)
            rec.log(
                "world/robot/heading",
                rr.Arrows2D(origins=[(0.0, 0.0)], vectors=[(2 * robot_radius_m, 0.0)], class_ids=ROBOT,
                            radii=0.03, draw_order=order),
                static=True,
            )
        rec.log(
            "world/robot",
            rr.Transform3D(
                translation=(pose.x_m, pose.y_m, 0.0), rotation_axis_angle=_rotation_z(pose.yaw_rad)
            ),
        )
        rec.log("metrics/v_mps", rr.Scalars(pose.v_mps))
        rec.log("metrics/w_rps", rr.Scalars(pose.w_rps))

    def log_scan(self, scan: m.Scan, pose: m.Pose | None = None) -> None:
        """The returns in the laser's frame; the laser's mount as the transform robot -> laser."""
        mount = (float(scan.mount_x_m), float(scan.mount_y_m), float(scan.mount_yaw_rad))
        if mount != self._laser_mount:
            self._laser_mount = mount
            self.rec.log(
                "world/robot/laser",
                rr.Transform3D(
                    translation=(mount[0], mount[1], 0.0), rotation_axis_angle=_rotation_z(mount[2])
                ),
            )
        r = scan.ranges_m.astype(np.float64)
        a = scan.angle_min_rad + scan.angle_increment_rad * np.arange(r.size)
        ok = np.isfinite(r) & (r >= scan.range_min_m) & (r <= scan.range_max_m)
        pts = np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], axis=1)
        self.rec.log(
            "world/robot/laser/scan",
            rr.Points2D(pts, radii=0.03, class_ids=RETURN, draw_order=DRAW_ORDER["scan"]),
        )

    def log_obstacles(self, obs: m.Obstacles) -> None:
        self.rec.log(
            "world/people/seen",
            rr.Points2D(
                obs.positions_xy,
                radii=np.asarray(obs.radii_m, dtype=np.float32),
                class_ids=np.where(obs.visible, PERSON, PERSON_LOST).astype(np.uint16),
                labels=[str(i) for i in obs.track_ids],
                show_labels=False,
                draw_order=DRAW_ORDER["people"],
            ),
        )

    def log_areas(self, areas: m.DynamicAreas) -> None:
        for dense, name, cls in ((True, "dense", DENSE), (False, "non_dense", NON_DENSE)):
            pick = [i for i, d in enumerate(areas.dense) if bool(d) == dense]
            self.rec.log(
                f"world/dynamic_areas/{name}",
                rr.LineStrips2D(
                    [areas.polygons[i] for i in pick],
                    radii=0.05,
                    class_ids=cls,
                    labels=[f"area {areas.area_ids[i]}: {100 * areas.density[i]:.0f} % occupied"
                            for i in pick],
                    show_labels=False,
                    draw_order=DRAW_ORDER["areas"],
                ),
            )
        dense_ids = {int(i) for i, d in zip(areas.area_ids, areas.dense, strict=True) if d}
        for i in sorted(dense_ids - self._dense_ids):
            j = int(np.flatnonzero(areas.area_ids == i)[0])
            self.event(
                f"area {i} turned dense: {areas.n_obstacles[j]} "
                f"{'person' if areas.n_obstacles[j] == 1 else 'people'}, "
                f"{100 * areas.density[j]:.0f} % occupied",
                rr.TextLogLevel.WARN,
            )
        self._dense_ids = dense_ids

    def log_cells(self, classes: np.ndarray) -> None:
        """The target cells as a class image (`cell_classes`): 1 byte a cell, not an RGBA image."""
        self.rec.log(
            "world/observed",
            rr.SegmentationImage(classes, opacity=0.7, draw_order=DRAW_ORDER["observed"]),
        )

    def log_planner(self, goal: m.Goal, path: m.Path, status: m.MissionStatus) -> None:
        rec = self.rec
        if goal.has_goal:
            rec.log(
                "world/planner/goal",
                rr.Points2D([(goal.x_m, goal.y_m)], radii=0.15, class_ids=GOAL, labels=[goal.reason],
                            draw_order=DRAW_ORDER["goal"]),
            )
        else:
            rec.log("world/planner/goal", rr.Clear(recursive=False))
        self._goal_events(goal)
        if path.replanned:
            rec.log(
                "world/planner/path",
                rr.LineStrips2D([path.points_xy], radii=0.03, class_ids=PATH, draw_order=DRAW_ORDER["path"]),
            )
            rec.log("metrics/planning_ms", rr.Scalars(path.planning_ms))
        rec.log("metrics/monitored_ratio", rr.Scalars(status.monitored_ratio))
        for reason, n in zip(m.DISCARD_REASONS, status.discarded_cells, strict=True):
            rec.log(f"metrics/discarded_cells/{reason}", rr.Scalars(float(n)))
        if status.state != self._state:
            self._state = status.state
            self.event(f"planner: mission {status.state}" + (f" ({status.detail})" if status.detail else ""))

    def _goal_events(self, goal: m.Goal) -> None:
        key = (goal.has_goal, goal.partition, round(goal.x_m, 2), round(goal.y_m, 2), goal.t_wait_s > 0)
        if key == self._goal_key:
            return
        new_goal = self._goal_key is None or key[:4] != self._goal_key[:4]
        self._goal_key = key
        if goal.has_goal and new_goal:
            self.event(f"goal chosen: partition {goal.partition} at ({goal.x_m:.2f}, {goal.y_m:.2f}) m, "
                       f"{goal.reason}")
        elif not goal.has_goal and new_goal:
            self.event(f"no goal: {goal.reason}", rr.TextLogLevel.DEBUG)
        if goal.t_wait_s > 0:
            self.event(f"wait {goal.t_wait_s:.1f} s before entering a dense area (eq. 5), "
                       f"partition {goal.partition}")

    def log_people_truth(self, people: np.ndarray) -> None:
        strips = [_rectangle(p) for p in people]
        self.rec.log(
            "world/people/truth",
            rr.LineStrips2D(strips, class_ids=PERSON_TRUTH, radii=0.02, draw_order=DRAW_ORDER["truth"]),
        )

    def log_clearance(self, clearance_m: float) -> None:
        if np.isfinite(clearance_m):
            self.rec.log("metrics/clearance_m", rr.Scalars(clearance_m))

    def log_end(self, summary: dict) -> None:
        """The end of the mission: an error for a collision, else information."""
        reason = summary.get("end_reason", "?")
        ratio = summary.get("monitored_ratio")
        share = f"{100 * ratio:.1f} %" if isinstance(ratio, float) and math.isfinite(ratio) else "?"
        t = summary.get("mission_time_s")
        if summary.get("collided"):
            self.event(f"collision at {t:.1f} s", rr.TextLogLevel.ERROR)
        self.event(f"end: {reason} at {t:.1f} s, monitored {share}",
                   rr.TextLogLevel.ERROR if summary.get("collided") else rr.TextLogLevel.INFO)


def _rectangle(person: np.ndarray) -> np.ndarray:
    x, y, yaw, length, width = person[:5]
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1], [1, 1]], dtype=np.float64) * [
        length / 2,
        width / 2,
    ]
    return np.stack(
        [x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]], axis=1
    )
