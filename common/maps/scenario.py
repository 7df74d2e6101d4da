"""Scenarios: a static map, the robot's start, where people concentrate, and mission presets.

Sec. 8.1.1 of the MADA paper (Fig. 16) tests two indoor scenarios: (a) 31.3 x 21.9 m with
short corridors and wide rooms, N_do = 10 / 25 people (non-dense / dense), visibility
30 m; (b) 51.6 x 37.425 m with a long narrow corridor and wide halls, N_do = 20 / 40,
visibility 10 m. The red rectangles of Fig. 16 (people's initial areas) are the
``people_regions``; the blue square is ``start``. The built-ins ``small`` and ``large``
(``common/maps/data/``, made by ``tools/make_builtin_maps.py``) follow that description.

A scenario TOML::

    name = "small"
    map = "small.yaml"            # map_server YAML, relative to the TOML
    visibility_range_m = 30.0
    [start]
    x_m = 3.0
    y_m = 4.0
    yaw_rad = 0.0                 # optional, default 0
    [obstacles]
    non_dense = 10
    dense = 25
    [[people_regions]]            # optional, any number
    polygon = [[x, y], [x, y], [x, y], ...]   # metres, world frame

A plain map YAML is a scenario too: no people regions (people start anywhere free),
visibility 30 m, presets {non_dense: 10, dense: 25}, and the start chosen by
`default_start` (see there).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import shapely
from scipy import ndimage
from shapely.geometry import Polygon

from common.errors import ScenarioError
from common.geometry import Pose2D
from common.grid import GridMap
from common.maps.ros_map import load_ros_map
from common.robot import RobotConfig

__all__ = [
    "BUILTIN_NAMES",
    "DATA_DIR",
    "Scenario",
    "builtin_path",
    "clearance_m",
    "default_start",
    "load_scenario",
    "parse_start",
    "region_cells",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
BUILTIN_NAMES = ("small", "large")
MIN_START_CLEARANCE_M = RobotConfig().radius_m  # the default robot disc must fit at the start
DEFAULT_START_CLEARANCE_M = 0.3  # a plain map's start needs this much room
DEFAULT_START_CENTRE_WEIGHT = 0.1  # metres of clearance traded per metre away from the map centre
PLAIN_VISIBILITY_RANGE_M = 30.0
PLAIN_PRESETS = MappingProxyType({"non_dense": 10, "dense": 25})
_TOP_KEYS = frozenset({"name", "map", "visibility_range_m", "start", "obstacles", "people_regions"})

def builtin_path(name: str) -> Path:
    """The TOML of a built-in scenario (``small`` or ``large``)."""
    if name not in BUILTIN_NAMES:
        raise ScenarioError(f"unknown built-in scenario {name!r}; choose one of {', '.join(BUILTIN_NAMES)}")
    return DATA_DIR / f"{name}.toml"

def clearance_m(grid: GridMap) -> np.ndarray:
    """Per cell, the distance (m) from its centre to the nearest blocked cell's edge; 0 if blocked.

    Euclidean distance transform of ``grid.free`` (centre to centre) minus half a cell;
    cells beyond the map border count as blocked. A helper, not the FMM distance of Sec. 6.
    """
    padded = np.pad(grid.free, 1, constant_values=False)
    edt = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    return np.where(grid.free, (edt - 0.5) * grid.resolution_m, 0.0)

def region_cells(grid: GridMap, polygon: Polygon) -> np.ndarray:
    """Bool [H, W]: cells whose centre lies inside (or on the border of) ``polygon``."""
    mask = np.zeros(grid.shape, dtype=bool)
    corners = grid.cells_from_points(np.asarray(polygon.exterior.coords))
    h, w = grid.shape
    r0, c0 = np.clip(corners.min(axis=0), 0, [h, w])
    r1, c1 = np.clip(corners.max(axis=0) + 1, 0, [h, w])
    if r1 <= r0 or c1 <= c0:
        return mask
    rows, cols = np.mgrid[r0:r1, c0:c1]
    xy = grid.points_from_cells(np.stack([rows.ravel(), cols.ravel()], axis=1))
    inside = shapely.intersects_xy(polygon, xy[:, 0], xy[:, 1])
    mask[r0:r1, c0:c1] = inside.reshape(rows.shape)
    return mask

def _clearance_at(grid: GridMap, r: int, c: int, cap_m: float) -> float:
    """`clearance_m` of the free cell (r, c), exact up to ``cap_m`` (larger values are clipped)."""
    k = math.ceil(cap_m / grid.resolution_m) + 2
    h, w = grid.shape
    rows, cols = np.mgrid[r - k : r + k + 1, c - k : c + k + 1]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    blocked = ~inside
    blocked[inside] = ~grid.free[rows[inside], cols[inside]]
    if not blocked.any():
        return cap_m + grid.resolution_m
    d_cells = np.hypot(rows[blocked] - r, cols[blocked] - c).min()
    return float(min((d_cells - 0.5) * grid.resolution_m, (k - 0.5) * grid.resolution_m))


def _check_start(grid: GridMap, start: Pose2D, min_clearance_m: float, where: str) -> None:
    rc = grid.cells_from_points(start.xy.reshape(1, 2))
    if not grid.contains_cells(rc)[0]:
        raise ScenarioError(f"{where}: start ({start.x_m:g}, {start.y_m:g}) is outside the map")
    r, c = int(rc[0, 0]), int(rc[0, 1])
    if not grid.free[r, c]:
        raise ScenarioError(f"{where}: start ({start.x_m:g}, {start.y_m:g}) is not on a free cell")
    if min_clearance_m > 0:
        clear = _clearance_at(grid, r, c, min_clearance_m)
        if clear < min_clearance_m:
            raise ScenarioError(
                f"{where}: start ({start.x_m:g}, {start.y_m:g}) is {clear:.2f} m from a wall, "
                f"closer than {min_clearance_m:g} m"
            )

@dataclass(frozen=True, eq=False)
class Scenario:
    """A mission set-up. Validated on construction (`ScenarioError`).

    ``obstacle_presets`` is stored as a read-only ``MappingProxyType`` (a dict view), so the
    scenario stays immutable; the dataclass compares and hashes by identity (``eq=False``,
    like `GridMap`). An empty ``people_regions`` means people may start anywhere free.
    The start must be on a free cell; `load_scenario` also demands wall clearance.
    """

    name: str  # scenario name
    grid: GridMap  # the static map
    start: Pose2D  # robot start pose, metres / radians, world frame
    people_regions: tuple[Polygon, ...] = ()  # where people start, metres, world frame
    visibility_range_m: float = 30.0  # sensor visibility range, metres
    obstacle_presets: Mapping[str, int] = field(  # preset name -> number of people
        default_factory=lambda: MappingProxyType(dict(PLAIN_PRESETS))
    )

    def __post_init__(self) -> None:
        where = f"scenario {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError(f"scenario name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.grid, GridMap):
            raise ScenarioError(f"{where}: grid must be a GridMap, got {type(self.grid).__name__}")
        if not isinstance(self.start, Pose2D) or not all(
            isinstance(v, (int, float)) and math.isfinite(v)
            for v in (self.start.x_m, self.start.y_m, self.start.yaw_rad)
        ):
            raise ScenarioError(f"{where}: start must be a Pose2D with finite numbers, got {self.start!r}")
        v = self.visibility_range_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ScenarioError(f"{where}: visibility_range_m must be a positive number, got {v!r}")
        if not isinstance(self.obstacle_presets, Mapping):
            raise ScenarioError(f"{where}: obstacle_presets must be a mapping name -> count")
        presets = dict(self.obstacle_presets)
        for key, count in presets.items():
            if not isinstance(key, str) or isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise ScenarioError(
                    f"{where}: obstacle preset {key!r} must be a non-negative integer, got {count!r}"
                )
        regions = tuple(self.people_regions)
        for i, poly in enumerate(regions):
            _check_region(self.grid, poly, f"{where}: people region {i}")
        _check_start(self.grid, self.start, 0.0, where)
        object.__setattr__(self, "visibility_range_m", float(v))
        object.__setattr__(self, "obstacle_presets", MappingProxyType(presets))
        object.__setattr__(self, "people_regions", regions)

def _check_region(grid: GridMap, poly: object, where: str) -> None:
    if not isinstance(poly, Polygon):
        raise ScenarioError(f"{where} must be a shapely Polygon, got {type(poly).__name__}")
    if poly.is_empty or not poly.is_valid or not (poly.area > 0):
        raise ScenarioError(f"{where} is not a valid polygon with a positive area")
    h, w = grid.shape
    gxy = grid.grid_from_world(np.asarray(poly.exterior.coords))
    if np.any(gxy < 0) or np.any(gxy[:, 0] > w) or np.any(gxy[:, 1] > h):
        raise ScenarioError(f"{where} extends outside the map")
    cells = region_cells(grid, poly)
    if not cells.any():
        raise ScenarioError(f"{where} covers no cell centre")
    if np.any(cells & ~grid.free):
        n = int(np.count_nonzero(cells & ~grid.free))
        raise ScenarioError(f"{where} is off the free space ({n} of its cells are not free)")

def default_start(grid: GridMap) -> Pose2D:
    """The start for a plain map: a roomy free cell near the map centre, yaw 0.

    Among the cells of the largest 4-connected free component whose `clearance_m` is at
    least 0.3 m, maximise ``clearance_m - 0.1 * distance to the map centre`` (first cell
    in row-major order on ties). Raises `ScenarioError` if no cell has that clearance.
    """
    clear = clearance_m(grid)
    labels, n = ndimage.label(grid.free)
    if n == 0:
        raise ScenarioError(f"map {grid.name!r} has no free cell to start on")
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    main = labels == int(np.argmax(sizes))
    ok = main & (clear >= DEFAULT_START_CLEARANCE_M - 1e-9)
    if not ok.any():
        raise ScenarioError(
            f"map {grid.name!r} has no free cell {DEFAULT_START_CLEARANCE_M} m away from walls to start on"
        )
    x, y = grid.cell_centres_xy()
    centre = grid.world_from_grid(np.array([[grid.shape[1] / 2.0, grid.shape[0] / 2.0]]))[0]
    score = clear - DEFAULT_START_CENTRE_WEIGHT * np.hypot(x - centre[0], y - centre[1])
    score = np.where(ok, score, -np.inf)
    r, c = np.unravel_index(int(np.argmax(score)), score.shape)
    pxy = grid.points_from_cells(np.array([[r, c]]))[0]
    return Pose2D(float(pxy[0]), float(pxy[1]), 0.0)

def parse_start(text: str) -> Pose2D:
    """Parse a CLI start ``"x,y"`` or ``"x,y,yaw"`` (metres, radians)."""
    if not isinstance(text, str):
        raise ScenarioError(f"start must be text 'x,y[,yaw]', got {text!r}")
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise ScenarioError(f"start {text!r} must be 'x,y' or 'x,y,yaw' (metres, radians)")
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise ScenarioError(f"start {text!r} must be numbers 'x,y[,yaw]' (metres, radians)") from exc
    if not all(math.isfinite(v) for v in values) or any("_" in p for p in parts):
        raise ScenarioError(f"start {text!r} must hold finite plain numbers")
    return Pose2D(values[0], values[1], values[2] if len(values) == 3 else 0.0)

# -- TOML ----------------------------------------------------------------------------------
def _num(table: Mapping[str, object], key: str, where: str, *, default: float | None = None) -> float:
    if key not in table:
        if default is not None:
            return default
        raise ScenarioError(f"{where} has no '{key}'")
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"{where}: '{key}' must be a finite number, got {v!r}")
    return float(v)

def _is_xy(p: object) -> bool:
    return (
        isinstance(p, list)
        and len(p) == 2
        and all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in p)
    )


def _table(doc: Mapping[str, object], key: str, where: str) -> Mapping[str, object]:
    if key not in doc:
        raise ScenarioError(f"{where} has no [{key}] table")
    t = doc[key]
    if not isinstance(t, dict):
        raise ScenarioError(f"{where}: '{key}' must be a table")
    return t

def _load_toml(path: Path, start: Pose2D | None) -> Scenario:
    where = f"scenario {str(path)!r}"
    try:
        if path.exists() and not path.is_file():
            raise ScenarioError(f"{where} is not a regular file")
        raw = path.read_bytes()
    except FileNotFoundError as exc:
        raise ScenarioError(f"{where} does not exist") from exc
    except OSError as exc:
        raise ScenarioError(f"{where} cannot be read: {exc.strerror or exc}") from exc
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{where} is not UTF-8 text") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where} is not valid TOML: {exc}") from exc
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(f"{where} has unknown key(s) {', '.join(unknown)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{where}: 'name' must be a non-empty string")
    map_name = doc.get("map")
    if not isinstance(map_name, str) or not map_name:
        raise ScenarioError(f"{where}: 'map' must be the file name of a map YAML")
    visibility = _num(doc, "visibility_range_m", where)
    if visibility <= 0:
        raise ScenarioError(f"{where}: visibility_range_m must be positive, got {visibility:g}")

    st = _table(doc, "start", where)
    extra = sorted(set(st) - {"x_m", "y_m", "yaw_rad"})
    if extra:
        raise ScenarioError(f"{where}: [start] has unknown key(s) {', '.join(extra)}")
    toml_start = Pose2D(_num(st, "x_m", f"{where} [start]"), _num(st, "y_m", f"{where} [start]"),
                        _num(st, "yaw_rad", f"{where} [start]", default=0.0))

    obs = _table(doc, "obstacles", where)
    presets: dict[str, int] = {}
    for key in ("non_dense", "dense"):
        if key not in obs:
            raise ScenarioError(f"{where}: [obstacles] has no '{key}'")
    for key, value in obs.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ScenarioError(f"{where}: [obstacles] {key} must be a non-negative integer, got {value!r}")
        presets[key] = value

    regions_doc = doc.get("people_regions", [])
    if not isinstance(regions_doc, list):
        raise ScenarioError(f"{where}: people_regions must be an array of tables [[people_regions]]")
    regions: list[Polygon] = []
    for i, entry in enumerate(regions_doc):
        rw = f"{where}: people region {i}"
        if not isinstance(entry, dict) or set(entry) != {"polygon"}:
            raise ScenarioError(f"{rw} must be a table with exactly one key 'polygon'")
        pts = entry["polygon"]
        if not isinstance(pts, list) or len(pts) < 3 or not all(_is_xy(p) for p in pts):
            raise ScenarioError(f"{rw}: polygon must be a list of at least 3 [x, y] number pairs")
        regions.append(Polygon([(float(p[0]), float(p[1])) for p in pts]))

    map_path = Path(map_name)
    if not map_path.is_absolute():
        map_path = path.parent / map_path
    grid = load_ros_map(map_path)
    chosen = toml_start if start is None else start
    _check_start(grid, chosen, MIN_START_CLEARANCE_M, where)
    return Scenario(
        name=name,
        grid=grid,
        start=chosen,
        people_regions=tuple(regions),
        visibility_range_m=visibility,
        obstacle_presets=presets,
    )

def load_scenario(name_or_path: str | Path, *, start: Pose2D | None = None) -> Scenario:
    """Load ``small`` / ``large`` (built-ins), a scenario ``.toml`` or a plain map ``.yaml``.

    ``start`` overrides the scenario's start; it must be on a free cell at least the default
    robot radius (0.2 m) from walls. Raises `ScenarioError` (or `MapError` for the map).
    """
    if start is not None and not isinstance(start, Pose2D):
        raise ScenarioError(f"start must be a Pose2D, got {type(start).__name__}")
    key = str(name_or_path)
    if key in BUILTIN_NAMES:
        return _load_toml(builtin_path(key), start)
    path = Path(key)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return _load_toml(path, start)
    if suffix in (".yaml", ".yml"):
        grid = load_ros_map(path)
        where = f"map {str(path)!r}"
        if start is None:
            chosen = default_start(grid)
        else:
            chosen = start
            _check_start(grid, chosen, MIN_START_CLEARANCE_M, where)
        return Scenario(
            name=grid.name,
            grid=grid,
            start=chosen,
            people_regions=(),
            visibility_range_m=PLAIN_VISIBILITY_RANGE_M,
            obstacle_presets=dict(PLAIN_PRESETS),
        )
    raise ScenarioError(
        f"scenario {key!r} is neither a built-in ({', '.join(BUILTIN_NAMES)}) nor a .toml or .yaml file"
    )
