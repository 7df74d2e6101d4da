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
import math
import threading
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Annotated, Any, ClassVar, TypeVar, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

from common.errors import UserInputError
from common.grid import MAX_MAP_CELLS, MAX_RESOLUTION_M, MIN_RESOLUTION_M

SCHEMA_VERSION = 3  # 2: Scan carries the robot pose; ObstaclePoints; MissionStatus planning time; 3: discards

MAX_MESSAGE_BYTES = 10**8  # a payload larger than this is refused before parsing
MAX_ARRAY_ELEMENTS = 10**7  # per array, and summed over a list of arrays
MAX_LIST_ITEMS = 10**5  # items in a list of arrays (polygons, cell sets)
MAX_STR_CHARS = 10**7  # characters in one string field
MAX_GRID_CELLS = MAX_MAP_CELLS  # H * W of a packed bit grid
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
_ALLOWED_DTYPES = frozenset({"|b1", "|u1", "<i4", "<i8", "<f4", "<f8"})
_RESERVED = frozenset({"v", "type"})
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


class MessageError(UserInputError):
    """A payload or a message value that is not a valid message of the expected type."""


# --------------------------------------------------------------------------- field specs
@dataclass(frozen=True)
class Arr:
    """Annotation of an array field: dtype, shape (None = any length) and finiteness."""

    dtype: str  # numpy dtype string from the allow-list, e.g. "<f8"
    shape: tuple[int | None, ...]  # fixed sizes or None per axis
    finite: bool = True  # floats must be finite (no NaN/inf)
    nonneg: bool = False  # integers/floats must be >= 0


@dataclass(frozen=True)
class ArrList:
    """Annotation of a field holding a tuple of arrays, each following ``item``."""

    item: Arr


F64 = Annotated[np.ndarray, Arr("<f8", (None,))]
F64_XY = Annotated[np.ndarray, Arr("<f8", (None, 2))]
I64 = Annotated[np.ndarray, Arr("<i8", (None,))]
I64_NONNEG = Annotated[np.ndarray, Arr("<i8", (None,), nonneg=True)]
BOOL = Annotated[np.ndarray, Arr("|b1", (None,))]
BITS = Annotated[np.ndarray, Arr("|u1", (None,))]
RANGES = Annotated[np.ndarray, Arr("<f4", (None,), finite=False)]  # inf = no return, nan = invalid
RINGS = Annotated[tuple, ArrList(Arr("<f8", (None, 2)))]
CELL_SETS = Annotated[tuple, ArrList(Arr("<i4", (None, 2), nonneg=True))]
Shape2 = tuple[int, int]


def _fail(msg: str) -> MessageError:
    return MessageError(msg)


_DTYPES = MappingProxyType({name: np.dtype(name) for name in _ALLOWED_DTYPES})


def _coerce_array(value: Any, spec: Arr, where: str) -> np.ndarray:
    """Sender side: accept array-likes castable (same kind) to the spec dtype; then check."""
    dt = _DTYPES[spec.dtype]
    if type(value) is np.ndarray and value.dtype == dt:  # the common case: no conversion
        return _check_array(value, spec, where)
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise _fail(f"{where} is not an array ({exc})") from None
    if arr.dtype != dt:
        castable = arr.dtype != object and np.can_cast(arr.dtype, dt, casting="same_kind")
        if not castable and not (arr.size == 0 and arr.dtype == np.float64):  # np.asarray([]) is float64
            raise _fail(f"{where} must be an array of {dt.name}, got {arr.dtype.name}")
        arr = arr.astype(dt)
    return _check_array(arr, spec, where)


def _check_array(arr: np.ndarray, spec: Arr, where: str) -> np.ndarray:
    if arr.ndim != len(spec.shape):
        raise _fail(f"{where} must have {len(spec.shape)} dimension(s), got shape {arr.shape}")
    for axis, (got, want) in enumerate(zip(arr.shape, spec.shape, strict=True)):
        if want is not None and got != want:
            raise _fail(f"{where} must have size {want} on axis {axis}, got shape {arr.shape}")
    if arr.size > MAX_ARRAY_ELEMENTS:
        raise _fail(f"{where} has {arr.size} elements, more than the limit {MAX_ARRAY_ELEMENTS}")
    if arr.size:
        kind = arr.dtype.kind
        finite = kind == "f" and spec.finite
        nonneg = spec.nonneg and kind in "if"
        if finite or nonneg:
            # min and max are NaN when any element is: one pass each, no temporaries
            lo = arr.min()
            if finite and not (math.isfinite(lo) and math.isfinite(arr.max())):
                raise _fail(f"{where} must contain only finite values")
            # (a NaN, allowed where finite=False, is not negative)
            if nonneg and (lo < 0 if kind == "i" or finite else bool((arr < 0).any())):
                raise _fail(f"{where} must contain only non-negative values")
    return arr if arr.flags.c_contiguous else np.ascontiguousarray(arr)


def _array_from_wire(raw: Any, spec: Arr, where: str) -> np.ndarray:
    """Receiver side: exactly {"dtype", "shape", "data"} with the spec dtype and matching length."""
    if type(raw) is not dict or set(raw) != {"dtype", "shape", "data"}:
        raise _fail(f"{where} must be an array map with exactly the keys dtype, shape and data")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    if type(dtype) is not str or dtype not in _ALLOWED_DTYPES:
        raise _fail(f"{where} has dtype {dtype!r}, not one of the allowed {sorted(_ALLOWED_DTYPES)}")
    if dtype != spec.dtype:
        raise _fail(f"{where} must have dtype {spec.dtype!r}, got {dtype!r}")
    if type(shape) is not list or not all(type(s) is int and s >= 0 for s in shape):
        raise _fail(f"{where} shape must be a list of non-negative integers")
    if len(shape) != len(spec.shape):
        raise _fail(f"{where} must have {len(spec.shape)} dimension(s), got shape {shape}")
    n = math.prod(shape)
    if n > MAX_ARRAY_ELEMENTS:
        raise _fail(f"{where} has {n} elements, more than the limit {MAX_ARRAY_ELEMENTS}")
    if type(data) is not bytes:
        raise _fail(f"{where} data must be bytes")
    dt = np.dtype(dtype)
    if len(data) != n * dt.itemsize:
        raise _fail(f"{where} data has {len(data)} bytes, expected {n * dt.itemsize} for shape {shape}")
    if dt.kind == "b" and data.translate(None, b"\x00\x01"):
        raise _fail(f"{where} bool data must contain only bytes 0 and 1")
    for axis, (got, want) in enumerate(zip(shape, spec.shape, strict=True)):
        if want is not None and got != want:
            raise _fail(f"{where} must have size {want} on axis {axis}, got shape {tuple(shape)}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)  # contiguous and read-only
    if n and dt.kind == "f" and spec.finite and not np.isfinite(arr).all():
        raise _fail(f"{where} must contain only finite values")
    if n and spec.nonneg and dt.kind in "if" and (arr < 0).any():
        raise _fail(f"{where} must contain only non-negative values")
    return arr


@dataclass(frozen=True)
class _FieldSpec:
    name: str
    kind: str  # "float" | "int" | "bool" | "str" | "shape2" | "array" | "arrlist"
    arr: Arr | None = None

    def coerce(self, value: Any, where: str) -> Any:
        """Sender side: normalise Python / numpy scalars and arrays; check."""
        k = self.kind
        # exact-type fast paths (most values): the same result as the checks below
        tv = type(value)
        if tv is float and k == "float":
            if math.isfinite(value):
                return value
        elif tv is int and k == "int":
            if _INT64_MIN <= value <= _INT64_MAX:
                return value
        elif tv is bool and k == "bool":
            return value
        if k == "float":
            real = isinstance(value, int | float | np.integer | np.floating)
            if isinstance(value, bool | np.bool_) or not real:
                raise _fail(f"{where} must be a float, got {type(value).__name__}")
            value = float(value)
            if not math.isfinite(value):
                raise _fail(f"{where} must be a finite float, got {value}")
            return value
        if k == "int":
            if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
                raise _fail(f"{where} must be an integer, got {type(value).__name__}")
            value = int(value)
            if not _INT64_MIN <= value <= _INT64_MAX:
                raise _fail(f"{where} must fit in 64 bits, got {value}")
            return value
        if k == "bool":
            if not isinstance(value, bool | np.bool_):
                raise _fail(f"{where} must be a bool, got {type(value).__name__}")
            return bool(value)
        if k == "str":
            if not isinstance(value, str):
                raise _fail(f"{where} must be a string, got {type(value).__name__}")
            if len(value) > MAX_STR_CHARS:
                raise _fail(f"{where} is longer than {MAX_STR_CHARS} characters")
            return value
        if k == "shape2":
            if not isinstance(value, tuple | list) or len(value) != 2:
                raise _fail(f"{where} must be a pair of integers (H, W)")
            out = tuple(self._int_item(v, where) for v in value)
            if out[0] < 0 or out[1] < 0:
                raise _fail(f"{where} must be non-negative, got {out}")
            return out
        if k == "array":
            return _coerce_array(value, self.arr, where)
        # arrlist
        if isinstance(value, np.ndarray) or not isinstance(value, tuple | list):
            raise _fail(f"{where} must be a list of arrays")
        if len(value) > MAX_LIST_ITEMS:
            raise _fail(f"{where} has more than {MAX_LIST_ITEMS} arrays")
        out = tuple(_coerce_array(v, self.arr, f"{where}[{i}]") for i, v in enumerate(value))
        if sum(a.size for a in out) > MAX_ARRAY_ELEMENTS:
            raise _fail(f"{where} holds more than {MAX_ARRAY_ELEMENTS} elements in total")
        return out

    @staticmethod
    def _int_item(v: Any, where: str) -> int:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            raise _fail(f"{where} must be a pair of integers (H, W)")
        return int(v)

    def to_wire(self, value: Any) -> Any:
        if self.kind == "array":
            return _array_to_wire(value)
        if self.kind == "arrlist":
            return [_array_to_wire(a) for a in value]
        if self.kind == "shape2":
            return list(value)
        return value

    def from_wire(self, raw: Any, where: str) -> Any:
        """Receiver side: the exact wire type, no conversions, and every check of ``coerce``.

        ``decode`` builds the message from these values without running ``coerce`` again.
        """
        k = self.kind
        if k in ("float", "int", "bool", "str"):
            want = _WIRE_TYPES[k]
            if type(raw) is not want:
                raise _fail(f"{where} must be a {k} on the wire, got {type(raw).__name__}")
            if k == "float" and not math.isfinite(raw):
                raise _fail(f"{where} must be a finite float, got {raw}")
            if k == "int" and not _INT64_MIN <= raw <= _INT64_MAX:
                raise _fail(f"{where} must fit in 64 bits, got {raw}")
            if k == "str" and len(raw) > MAX_STR_CHARS:
                raise _fail(f"{where} is longer than {MAX_STR_CHARS} characters")
            return raw
        if k == "shape2":
            if type(raw) is not list or len(raw) != 2 or not all(type(v) is int for v in raw):
                raise _fail(f"{where} must be a list of two integers on the wire")
            if raw[0] < 0 or raw[1] < 0:
                raise _fail(f"{where} must be non-negative, got {tuple(raw)}")
            return tuple(raw)
        if k == "array":
            return _array_from_wire(raw, self.arr, where)
        if type(raw) is not list:
            raise _fail(f"{where} must be a list of arrays on the wire")
        if len(raw) > MAX_LIST_ITEMS:
            raise _fail(f"{where} has more than {MAX_LIST_ITEMS} arrays")
        out = tuple(_array_from_wire(v, self.arr, f"{where}[{i}]") for i, v in enumerate(raw))
        if sum(a.size for a in out) > MAX_ARRAY_ELEMENTS:
            raise _fail(f"{where} holds more than {MAX_ARRAY_ELEMENTS} elements in total")
        return out


_WIRE_TYPES = MappingProxyType({"float": float, "int": int, "bool": bool, "str": str})


def _array_to_wire(arr: np.ndarray) -> dict:
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


def _spec_from_hint(name: str, hint: Any) -> _FieldSpec:
    if get_origin(hint) is Annotated:
        meta = get_args(hint)[1]
        if isinstance(meta, Arr):
            return _FieldSpec(name, "array", meta)
        return _FieldSpec(name, "arrlist", meta.item)
    if hint == Shape2:
        return _FieldSpec(name, "shape2")
    return _FieldSpec(name, {float: "float", int: "int", bool: "bool", str: "str"}[hint])


def _bits_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_bits_equal(x, y) for x, y in zip(a, b, strict=True))
    if type(a) is float and type(b) is float:
        return math.copysign(1.0, a) == math.copysign(1.0, b) and a == b
    return type(a) is type(b) and a == b


class Message:
    """Base of every wire message: validation on construction, bit-exact equality."""

    _specs: ClassVar[tuple[_FieldSpec, ...]] = ()

    _wheres: ClassVar[tuple[str, ...]] = ()  # "Type.field" of each spec, for error messages

    def __post_init__(self) -> None:
        cls = type(self)
        for spec, where in zip(cls._specs, cls._wheres, strict=True):
            value = spec.coerce(getattr(self, spec.name), where)
            object.__setattr__(self, spec.name, value)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of one message type (overridden where needed)."""
        if hasattr(self, "step") and self.step < 0:
            raise _fail(f"{type(self).__name__}.step must be non-negative, got {self.step}")

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_bits_equal(getattr(self, s.name), getattr(other, s.name)) for s in self._specs)

    __hash__ = None  # type: ignore[assignment]  # arrays make messages unhashable


def _same_length(msg: Message, names: tuple[str, ...]) -> int:
    lengths = {n: len(getattr(msg, n)) for n in names}
    if len(set(lengths.values())) > 1:
        raise _fail(f"{type(msg).__name__} fields {', '.join(names)} must have equal lengths, got {lengths}")
    return next(iter(lengths.values()))


def _at_most(msg: Message, name: str, count: int, limit: int) -> None:
    if count > limit:
        raise _fail(f"{type(msg).__name__}.{name} holds {count} items, more than the limit {limit}")


def _packed_len(shape: tuple[int, int]) -> int:
    return (shape[0] * shape[1] + 7) // 8


def _check_bits(msg: Message, names: tuple[str, ...]) -> None:
    cls = type(msg).__name__
    shape = msg.shape  # type: ignore[attr-defined]
    if shape[0] * shape[1] > MAX_GRID_CELLS:
        raise _fail(f"{cls}.shape {shape} has more than {MAX_GRID_CELLS} cells")
    for n in names:
        if len(getattr(msg, n)) != _packed_len(shape):
            raise _fail(f"{cls}.{n} must hold {_packed_len(shape)} packed bytes for shape {shape}")


def _pack(mask: np.ndarray) -> np.ndarray:
    return np.packbits(np.asarray(mask, dtype=bool).ravel())


def _unpack(bits: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    return np.unpackbits(bits, count=shape[0] * shape[1]).astype(bool).reshape(shape)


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


# --------------------------------------------------------------------------- counting
@dataclass(frozen=True)
class CounterEntry:
    """Accepted / rejected payloads on one key."""

    accepted: int  # payloads decoded successfully
    rejected: int  # payloads refused by decode
    last_error: str | None  # text of the last refusal


class MessageCounter:
    """Thread-safe counts of accepted and rejected payloads per key, with the last error text."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, list] = {}

    def _entry(self, key: str) -> list:
        return self._counts.setdefault(key, [0, 0, None])

    def accept(self, key: str) -> None:
        with self._lock:
            self._entry(key)[0] += 1

    def reject(self, key: str, error: str) -> int:
        """Count a refusal; return the number of refusals on this key so far."""
        with self._lock:
            e = self._entry(key)
            e[1] += 1
            e[2] = error
            return e[1]

    def get(self, key: str) -> CounterEntry:
        with self._lock:
            a, r, err = self._counts.get(key, (0, 0, None))
            return CounterEntry(a, r, err)

    def accepted(self, key: str) -> int:
        return self.get(key).accepted

    def rejected(self, key: str) -> int:
        return self.get(key).rejected

    def last_error(self, key: str) -> str | None:
        return self.get(key).last_error

    def snapshot(self) -> dict[str, CounterEntry]:
        with self._lock:
            return {k: CounterEntry(*v) for k, v in self._counts.items()}
