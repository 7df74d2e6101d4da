"""Wire messages of the distributed MADA stack, and their strict msgpack codec.

The paper (Marchukov & Montano, Sec. 8, "implemented in C++ on ROS") runs MADA as a set of
communicating nodes: sensing (laser scan, odometry), perception (obstacle tracking and dynamic
areas, Sec. 7.2.1 / Alg. 3), the observed-space bookkeeping (Sec. 7.2.1), the high-level
planner (goal, branch, wait time t_wait of eq. (5), Sec. 7.2.2 / Alg. 2), the path of the
low-level planner (FMM on the velocity map of eq. (6), Sec. 7.1) and the follower's velocity
command (Sec. 7.2.3, Alg. 4-5). This module fixes the data those processes exchange.

Wire format (schema ``SCHEMA_VERSION``): one msgpack map
``{"v": SCHEMA_VERSION, "type": <class name>, <field>: <value>, ...}``; floats travel as
float64 (bit-exact round trips), numpy arrays as ``{"dtype": str, "shape": [..], "data": bytes}``
with little-endian dtypes from a fixed allow-list. ``decode`` is strict: anything that is not
exactly a valid message of the expected type raises ``MessageError`` with one sentence.

Pure module: numpy and msgpack only (no zenoh); decoded arrays are read-only views.
"""

import json
from dataclasses import dataclass, field, fields
from typing import Annotated, Any, TypeVar, get_type_hints

import msgpack
import numpy as np

from common.grid import MAX_RESOLUTION_M, MIN_RESOLUTION_M
from common.message_counter import CounterEntry, MessageCounter
from common.message_fields import (
    BITS,
    BOOL,
    CELL_SETS,
    F64_XY,
    I64,
    I64_NONNEG,
    MAX_ARRAY_ELEMENTS,
    MAX_GRID_CELLS,
    MAX_LIST_ITEMS,
    MAX_STR_CHARS,
    RANGES,
    RINGS,
    Arr,
    ArrList,
    Message,
    MessageError,
    Shape2,
    _at_most,
    _check_bits,
    _fail,
    _pack,
    _same_length,
    _spec_from_hint,
    _unpack,
)

SCHEMA_VERSION = 3  # 2: Scan carries the robot pose; ObstaclePoints; MissionStatus planning time; 3: discards

MAX_MESSAGE_BYTES = 10**8  # a payload larger than this is refused before parsing
# Counts per message type (issue 18): far above what a mission produces, low enough that one message
# cannot keep a stage busy for long (a 10 M-range scan took perception 11 s and +820 MB).
MAX_SCAN_BEAMS = 16_384  # Scan.ranges_m (the simulator sends 720, 2-D lidars up to a few thousand)
MAX_POINTS = 16_384  # Obstacles.points_xy, ObstaclePoints.points_xy (returns of one scan)
MAX_TRACKS = 4_096  # Obstacles tracks
MAX_AREAS = 4_096  # DynamicAreas areas
MAX_RING_POINTS = 200_000  # DynamicAreas polygon vertices, summed over the areas
MAX_PATH_POINTS = 200_000  # Path waypoints
# Why the planner gave up on target cells (MissionStatus.discarded_cells counts them in this order):
# groups below the noise size; cells of a partition its x_p cannot see (eq. 5); cells in view of the
# goal that no person hid and still were not seen; cells hidden by people past t_wait (eq. 5); cells
# no pose the robot can reach sees; cells whose every seeing standpoint was tried.
DISCARD_REASONS = ("noise", "hidden_from_xp", "unrevealed", "waited", "unobservable", "exhausted")
MISSION_STATES = frozenset({"running", "complete", "stuck", "collision", "timeout", "stopped"})
_RESERVED = frozenset({"v", "type"})

# --------------------------------------------------------------------------- messages
@dataclass(frozen=True, eq=False)
class Clock(Message):
    """The simulation clock: one tick per simulator step (lockstep driver)."""

    step: int  # simulator step counter, >= 0
    time_s: float  # simulated time, seconds


@dataclass(frozen=True, eq=False)
class Pose(Message):
    """Robot pose in the map frame and its odometry twist."""

    stamp_s: float  # time of the pose, seconds
    step: int  # simulator step of the pose
    x_m: float  # position x, metres (map frame)
    y_m: float  # position y, metres (map frame)
    yaw_rad: float  # heading, radians (map frame)
    v_mps: float  # forward speed, m/s
    w_rps: float  # turn rate, rad/s


@dataclass(frozen=True, eq=False)
class Scan(Message):
    """One laser sweep (sensor_msgs/LaserScan semantics, as common.scan.LaserScan)."""

    stamp_s: float  # time of the sweep, seconds
    step: int  # simulator step of the sweep
    angle_min_rad: float  # angle of ranges_m[0] in the laser frame
    angle_increment_rad: float  # angle between consecutive beams
    range_min_m: float  # readings below this are invalid
    range_max_m: float  # readings above this are "no return"
    ranges_m: RANGES  # float32 [N] ranges, metres; inf = no return, nan = invalid
    mount_x_m: float  # laser position x in the robot frame, metres
    mount_y_m: float  # laser position y in the robot frame, metres
    mount_yaw_rad: float  # laser heading in the robot frame, radians
    robot_x_m: float  # robot pose (map frame) when the sweep was taken: perception needs no other
    robot_y_m: float  #   pose message, and in real time the pose cannot belong to another sweep
    robot_yaw_rad: float

    def _check(self) -> None:
        super()._check()
        _at_most(self, "ranges_m", len(self.ranges_m), MAX_SCAN_BEAMS)
        if not 0.0 <= self.range_min_m < self.range_max_m:
            raise _fail(
                f"Scan range limits must satisfy 0 <= min < max, got {self.range_min_m}, {self.range_max_m}"
            )


@dataclass(frozen=True, eq=False)
class Obstacles(Message):
    """Tracked dynamic obstacles (Sec. 7.2.1, Alg. 3) and the scan returns on free space."""

    stamp_s: float  # time of the scan they come from, seconds
    step: int  # simulator step
    track_ids: I64  # int64 [K] track identifiers
    positions_xy: F64_XY  # float64 [K, 2] current centroids, metres (map frame)
    velocities_xy: F64_XY  # float64 [K, 2] estimated velocities, m/s
    radii_m: Annotated[np.ndarray, Arr("<f8", (None,), nonneg=True)]  # float64 [K] radii, metres
    visible: BOOL  # bool [K] seen in the current scan
    alive: BOOL  # bool [K] track still kept by the tracker
    points_xy: F64_XY  # float64 [M, 2] scan returns on free cells, metres

    def _check(self) -> None:
        super()._check()
        n = _same_length(self, ("track_ids", "positions_xy", "velocities_xy", "radii_m", "visible", "alive"))
        _at_most(self, "track_ids", n, MAX_TRACKS)
        _at_most(self, "points_xy", len(self.points_xy), MAX_POINTS)


@dataclass(frozen=True, eq=False)
class ObstaclePoints(Message):
    """The scan returns on free space (Alg. 3 line 1), published as soon as they are detected.

    The same points as ``Obstacles.points_xy``, ahead of the tracks: the follower's input."""

    stamp_s: float  # time of the scan they come from, seconds
    step: int  # simulator step
    points_xy: F64_XY  # float64 [M, 2] scan returns on free cells, metres

    def _check(self) -> None:
        super()._check()
        _at_most(self, "points_xy", len(self.points_xy), MAX_POINTS)


@dataclass(frozen=True, eq=False)
class DynamicAreas(Message):
    """Dynamic areas A (Sec. 7.2.1): convex hulls of trajectories, density against o_th."""

    stamp_s: float  # time of the update, seconds
    step: int  # simulator step
    area_ids: I64  # int64 [A] area identifiers
    dense: BOOL  # bool [A] density above the threshold o_th
    density: Annotated[np.ndarray, Arr("<f8", (None,), nonneg=True)]  # float64 [A] n_do / |A|
    n_obstacles: I64_NONNEG  # int64 [A] obstacles that built the area
    area_cells: I64_NONNEG  # int64 [A] |A| in planning cells
    polygons: RINGS  # A x float64 [Ni, 2] exterior rings, metres (map frame)
    cells: CELL_SETS  # A x int32 [Ki, 2] planning cells (row, col) inside the area

    def _check(self) -> None:
        super()._check()
        names = ("area_ids", "dense", "density", "n_obstacles", "area_cells", "polygons", "cells")
        n = _same_length(self, names)
        _at_most(self, "area_ids", n, MAX_AREAS)
        _at_most(self, "polygons", sum(len(p) for p in self.polygons), MAX_RING_POINTS)


@dataclass(frozen=True, eq=False)
class ObservedDelta(Message):
    """Cells newly observed (and newly discarded) since the previous delta (Sec. 7.2.1)."""

    stamp_s: float  # time of the update, seconds
    step: int  # simulator step
    cells_flat: I64_NONNEG  # int64 [K] newly observed cells, flat indices r * W + c
    discarded_flat: I64_NONNEG  # int64 [L] newly discarded cells, flat indices
    observed_count: int  # observed target cells so far
    target_count: int  # cells to monitor (denominator of the monitored ratio)

    def _check(self) -> None:
        super()._check()
        if self.observed_count < 0 or self.target_count < 0:
            raise _fail("ObservedDelta counts must be non-negative")


@dataclass(frozen=True, eq=False)
class ObservedSnapshot(Message):
    """The whole observed / discarded masks, bit-packed (answer of a query, for late joiners)."""

    stamp_s: float  # time of the snapshot, seconds
    step: int  # simulator step
    shape: Shape2  # (H, W) of the grid
    observed_bits: BITS  # uint8 np.packbits of the observed mask (row-major)
    discarded_bits: BITS  # uint8 np.packbits of the discarded mask (row-major)

    def _check(self) -> None:
        super()._check()
        _check_bits(self, ("observed_bits", "discarded_bits"))

    @classmethod
    def from_masks(
        cls, stamp_s: float, step: int, observed: np.ndarray, discarded: np.ndarray
    ) -> "ObservedSnapshot":
        observed = np.asarray(observed, dtype=bool)
        if observed.ndim != 2 or np.shape(discarded) != observed.shape:
            raise _fail("ObservedSnapshot masks must be 2-D and equal in shape")
        return cls(stamp_s, step, observed.shape, _pack(observed), _pack(discarded))

    def observed_mask(self) -> np.ndarray:
        return _unpack(self.observed_bits, self.shape)

    def discarded_mask(self) -> np.ndarray:
        return _unpack(self.discarded_bits, self.shape)


@dataclass(frozen=True, eq=False)
class Goal(Message):
    """The high-level planner's decision (Sec. 7.2.2, Alg. 2, eq. (2)-(5))."""

    stamp_s: float  # time of the decision, seconds
    step: int  # simulator step
    has_goal: bool  # False when there is nothing left to monitor or no reachable goal
    x_m: float  # goal x, metres (map frame); 0 when has_goal is False
    y_m: float  # goal y, metres (map frame); 0 when has_goal is False
    partition: int  # selected partition index, -1 when none
    branch: I64  # int64 [B] partitions of the selected tree branch, root first
    reason: str  # short text: why this goal (or why none)
    t_wait_s: float  # eq. (5) waiting time before entering a dense area, seconds (>= 0)

    def _check(self) -> None:
        super()._check()
        if self.t_wait_s < 0:
            raise _fail(f"Goal.t_wait_s must be non-negative, got {self.t_wait_s}")


@dataclass(frozen=True, eq=False)
class Path(Message):
    """The low-level FMM path (Sec. 7.1, 7.2.2), from the robot towards the goal."""

    stamp_s: float  # time of the plan, seconds
    step: int  # simulator step
    points_xy: F64_XY  # float64 [N, 2] waypoints, metres (map frame), robot first
    replanned: bool  # True when this path replaces the previous one
    planning_ms: float  # wall time spent planning, milliseconds (>= 0)

    def _check(self) -> None:
        super()._check()
        _at_most(self, "points_xy", len(self.points_xy), MAX_PATH_POINTS)
        if self.planning_ms < 0:
            raise _fail(f"Path.planning_ms must be non-negative, got {self.planning_ms}")


@dataclass(frozen=True, eq=False)
class CmdVel(Message):
    """The follower's velocity command (Sec. 7.2.3, Alg. 4-5)."""

    stamp_s: float  # time of the command, seconds
    step: int  # simulator step the command answers
    v_mps: float  # forward speed command, m/s
    w_rps: float  # turn rate command, rad/s


@dataclass(frozen=True, eq=False)
class MissionStatus(Message):
    """Progress and end state of the monitoring mission."""

    stamp_s: float  # time of the status, seconds
    step: int  # simulator step
    state: str  # one of MISSION_STATES
    monitored_ratio: float  # observed target cells / target cells, in [0, 1]
    detail: str  # one human-readable sentence (may be empty)
    replanned: bool = False  # the planner replanned on this step
    planning_ms: float = 0.0  # how long that took (0 when it did not), ms
    # cells discarded so far, one count per DISCARD_REASONS entry
    discarded_cells: I64_NONNEG = field(default_factory=lambda: np.zeros(len(DISCARD_REASONS), np.int64))

    def _check(self) -> None:
        super()._check()
        if self.discarded_cells.shape[0] != len(DISCARD_REASONS):
            raise _fail(f"MissionStatus.discarded_cells must hold {len(DISCARD_REASONS)} counts")
        if self.planning_ms < 0.0:
            raise _fail(f"MissionStatus.planning_ms must be non-negative, got {self.planning_ms}")
        if self.state not in MISSION_STATES:
            raise _fail(f"MissionStatus.state must be one of {sorted(MISSION_STATES)}, got {self.state!r}")
        if not 0.0 <= self.monitored_ratio <= 1.0:
            raise _fail(f"MissionStatus.monitored_ratio must be in [0, 1], got {self.monitored_ratio}")


@dataclass(frozen=True, eq=False)
class MapMsg(Message):
    """The static map (common.grid.GridMap) with bit-packed free / occupied masks."""

    name: str  # map name
    resolution_m: float  # cell side length, metres (> 0)
    origin_x_m: float  # world x of cell (0, 0)'s outer corner, metres
    origin_y_m: float  # world y of cell (0, 0)'s outer corner, metres
    origin_yaw_rad: float  # rotation of the grid in the world frame, radians
    free_bits: BITS  # uint8 np.packbits of the free mask (row-major, row 0 = lowest y)
    occupied_bits: BITS  # uint8 np.packbits of the occupied mask
    shape: Shape2  # (H, W) of the grid

    def _check(self) -> None:
        super()._check()
        if not MIN_RESOLUTION_M <= self.resolution_m <= MAX_RESOLUTION_M:
            raise _fail(f"MapMsg.resolution_m must lie in [{MIN_RESOLUTION_M}, {MAX_RESOLUTION_M}] m, "
                        f"got {self.resolution_m}")
        _check_bits(self, ("free_bits", "occupied_bits"))
        if np.any(self.free_bits & self.occupied_bits):
            raise _fail("MapMsg: a cell cannot be both free and occupied")

    @classmethod
    def from_masks(
        cls,
        name: str,
        resolution_m: float,
        origin_xy_m: tuple[float, float],
        origin_yaw_rad: float,
        free: np.ndarray,
        occupied: np.ndarray,
    ) -> "MapMsg":
        free = np.asarray(free, dtype=bool)
        if free.ndim != 2 or np.shape(occupied) != free.shape:
            raise _fail("MapMsg masks must be 2-D and equal in shape")
        return cls(name, resolution_m, origin_xy_m[0], origin_xy_m[1], origin_yaw_rad,
                   _pack(free), _pack(occupied), free.shape)

    def free_mask(self) -> np.ndarray:
        return _unpack(self.free_bits, self.shape)

    def occupied_mask(self) -> np.ndarray:
        return _unpack(self.occupied_bits, self.shape)


@dataclass(frozen=True, eq=False)
class MissionConfigMsg(Message):
    """The mission configuration as JSON text (its content is defined by the mission runner)."""

    mission_id: str  # identifier shared by every process of one mission
    config_json: str  # the configuration, a JSON document

    def _check(self) -> None:
        super()._check()
        try:
            json.loads(self.config_json)
        except ValueError as exc:
            raise _fail(f"MissionConfigMsg.config_json is not valid JSON: {exc}") from None


_TYPES: tuple[type[Message], ...] = (
    Clock, Pose, Scan, Obstacles, DynamicAreas, ObservedDelta, ObservedSnapshot,
    Goal, Path, CmdVel, MissionStatus, MapMsg, MissionConfigMsg, ObstaclePoints,
)


for _t in _TYPES:
    _t._specs = tuple(
        _spec_from_hint(f.name, get_type_hints(_t, include_extras=True)[f.name]) for f in fields(_t)
    )
    _t._wheres = tuple(f"{_t.__name__}.{spec.name}" for spec in _t._specs)
del _t


def message_types() -> tuple[type[Message], ...]:
    """Every message type, in a fixed order."""
    return _TYPES

# --------------------------------------------------------------------------- codec
M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    """The msgpack bytes of a message (floats as float64, arrays as dtype/shape/data maps)."""
    if not isinstance(msg, Message) or type(msg) not in _TYPES:
        raise MessageError(f"cannot encode {type(msg).__name__}: not a message type")
    body: dict[str, Any] = {"v": SCHEMA_VERSION, "type": type(msg).__name__}
    for spec in msg._specs:
        body[spec.name] = spec.to_wire(getattr(msg, spec.name))
    return msgpack.packb(body, use_bin_type=True)


def _no_duplicates(pairs: list) -> dict:
    out = dict(pairs)
    if len(out) != len(pairs):
        raise MessageError("the payload repeats a key in a map")
    return out


def decode(data: bytes, expected_type: type[M]) -> M:
    """Parse bytes into a message of ``expected_type``; raise ``MessageError`` on anything else."""
    if expected_type not in _TYPES:
        label = getattr(expected_type, "__name__", repr(expected_type))
        raise MessageError(f"cannot decode into {label}: not a message type")
    name = expected_type.__name__
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MessageError(f"{name} payload must be bytes, got {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(f"{name} payload has {len(data)} bytes, more than the limit {MAX_MESSAGE_BYTES}")
    try:
        body = msgpack.unpackb(
            data, raw=False, use_list=True, strict_map_key=True, object_pairs_hook=_no_duplicates,
            max_str_len=MAX_STR_CHARS * 4, max_bin_len=MAX_MESSAGE_BYTES,
            max_array_len=MAX_LIST_ITEMS, max_map_len=1000, max_ext_len=0,
        )
    except MessageError:
        raise
    except Exception as exc:  # msgpack raises several unrelated types on bad input
        why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise MessageError(f"{name} payload is not valid msgpack ({why})") from None
    if type(body) is not dict:
        raise MessageError(f"{name} payload must be a msgpack map, got {type(body).__name__}")
    version = body.get("v")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise MessageError(f"{name} payload has schema version {version!r}, expected {SCHEMA_VERSION}")
    tag = body.get("type")
    if tag != name:
        raise MessageError(f"payload has type tag {tag!r}, expected {name!r}")
    specs = expected_type._specs
    want = {s.name for s in specs}
    got = set(body) - _RESERVED
    if got != want:
        missing, extra = sorted(want - got), sorted(map(str, got - want))
        raise MessageError(f"{name} payload has missing fields {missing} and extra fields {extra}")
    msg = object.__new__(expected_type)  # from_wire made every check of __post_init__'s coerce
    for s in specs:
        object.__setattr__(msg, s.name, s.from_wire(body[s.name], f"{name}.{s.name}"))
    msg._check()
    return msg


__all__ = [
    "BITS", "BOOL", "CELL_SETS", "DISCARD_REASONS", "MAX_ARRAY_ELEMENTS", "MAX_GRID_CELLS", "MAX_LIST_ITEMS",
    "MAX_STR_CHARS", "MISSION_STATES", "RANGES", "RINGS", "SCHEMA_VERSION", "Arr", "ArrList", "CounterEntry",
    "Message", "MessageCounter", "MessageError", "decode", "encode", "message_types",
]
