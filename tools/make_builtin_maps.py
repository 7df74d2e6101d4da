#!/usr/bin/env python3
"""Generate the built-in scenarios ``small`` and ``large`` (MADA paper Sec. 8.1.1, Fig. 16).

Deterministic: the floor plans are lists of rectangles in metres (walls, door openings,
furniture), rasterised at 0.05 m. Writes ``common/maps/data/{small,large}.{yaml,pgm,toml}``
(trinary PGM, origin [0, 0, 0]) and checks that the start and every people region lie in
one free component a 0.2 m robot can traverse.

    python tools/make_builtin_maps.py            # (re)write common/maps/data/
    python tools/make_builtin_maps.py --check    # fail if the committed files differ

- small, Fig. 16(a): 31.3 x 21.9 m (626 x 438 cells): a short corridor with an office
  floor around it: three rooms south of it, a meeting room and an open-plan office with
  two offices north of it, a lab and a cafeteria east of it; visibility 30 m; 10/25 people.
- large, Fig. 16(b): 51.6 x 37.425 m -> 1032 x 749 cells (37.425 / 0.05 = 748.5 is not an
  integer; 749 rows = 37.45 m): one 51 m long, 1.8 m wide corridor across the building,
  two halls south of it, two halls and a block of six offices north of it; visibility
  10 m; 20/40 people.
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage
from shapely.geometry import Polygon, box

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from common.geometry import Pose2D  # noqa: E402
from common.grid import GridMap  # noqa: E402
from common.maps.ros_map import save_ros_map  # noqa: E402
from common.maps.scenario import DATA_DIR, clearance_m, region_cells  # noqa: E402

RESOLUTION_M = 0.05
ROBOT_RADIUS_M = 0.2
TRAVERSE_CLEARANCE_M = ROBOT_RADIUS_M + 0.05  # robot disc plus a 5 cm margin
START_CLEARANCE_M = 0.5
MIN_REGION_START_DISTANCE_M = 3.0


@dataclass
class FloorPlan:
    """A floor plan drawn with rectangles (metres); cells are all free until walls are drawn."""

    name: str
    width_cells: int
    height_cells: int
    occupied: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.occupied = np.zeros((self.height_cells, self.width_cells), dtype=bool)

    def _slices(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        c0, c1 = round(x0 / RESOLUTION_M), round(x1 / RESOLUTION_M)
        r0, r1 = round(y0 / RESOLUTION_M), round(y1 / RESOLUTION_M)
        return slice(max(r0, 0), max(r1, 0)), slice(max(c0, 0), max(c1, 0))

    def solid(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """A wall or a piece of furniture over [x0, x1] x [y0, y1]."""
        self.occupied[self._slices(x0, y0, x1, y1)] = True

    def opening(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """A door: clear [x0, x1] x [y0, y1] (drawn across a wall)."""
        self.occupied[self._slices(x0, y0, x1, y1)] = False

    def outer_wall(self, thickness_m: float) -> None:
        t = round(thickness_m / RESOLUTION_M)
        self.occupied[:t, :] = True
        self.occupied[-t:, :] = True
        self.occupied[:, :t] = True
        self.occupied[:, -t:] = True

    def grid(self) -> GridMap:
        occ = self.occupied.copy()
        return GridMap(self.name, free=~occ, occupied=occ, resolution_m=RESOLUTION_M)


@dataclass(frozen=True)
class BuiltScenario:
    grid: GridMap
    start: Pose2D
    regions: tuple[Polygon, ...]
    visibility_range_m: float
    presets: dict[str, int]


def build_small() -> BuiltScenario:
    """Fig. 16(a): office floor, short corridor, wide rooms joined by doors."""
    p = FloorPlan("small", 626, 438)
    p.outer_wall(0.3)
    # corridor y 9.4..11.2 (1.8 m wide), x 0.3..19.0
    p.solid(0.3, 9.2, 19.0, 9.4)
    p.solid(0.3, 11.2, 19.0, 11.4)
    p.solid(19.0, 0.3, 19.3, 21.6)  # structural wall between west offices and east lab/cafeteria
    p.opening(19.0, 9.6, 19.3, 11.0)  # corridor -> lab/cafeteria side (1.4 m)
    # south rooms S1 | S2 | S3
    p.solid(6.5, 0.3, 6.7, 9.2)
    p.solid(12.8, 0.3, 13.0, 9.2)
    p.opening(4.0, 9.2, 5.2, 9.4)  # corridor -> S1 (1.2 m)
    p.opening(9.0, 9.2, 10.2, 9.4)  # corridor -> S2
    p.opening(15.5, 9.2, 16.7, 9.4)  # corridor -> S3
    p.opening(6.5, 1.5, 6.7, 2.5)  # S1 <-> S2 (1.0 m)
    p.opening(19.0, 2.5, 19.3, 3.9)  # S3 -> lab (1.4 m)
    # north: meeting room N1 | open-plan office N2a with offices N2b, N2c behind it
    p.solid(9.0, 11.4, 9.2, 21.6)
    p.solid(9.2, 16.8, 19.0, 17.0)
    p.solid(14.0, 17.0, 14.15, 21.6)
    p.opening(3.0, 11.2, 4.6, 11.4)  # corridor -> N1 (1.6 m)
    p.opening(12.0, 11.2, 13.4, 11.4)  # corridor -> N2a (1.4 m)
    p.opening(9.0, 13.5, 9.2, 14.7)  # N1 <-> N2a (1.2 m)
    p.opening(11.0, 16.8, 12.0, 17.0)  # N2a -> N2b (1.0 m)
    p.opening(16.0, 16.8, 17.0, 17.0)  # N2a -> N2c (1.0 m)
    p.opening(19.0, 13.0, 19.3, 14.4)  # N2a -> cafeteria (1.4 m)
    # east: lab E1 (south) and cafeteria E2 (north)
    p.solid(19.3, 12.0, 31.0, 12.2)
    p.opening(23.0, 12.0, 24.6, 12.2)  # lab <-> cafeteria (1.6 m)
    p.opening(28.5, 12.0, 29.7, 12.2)  # lab <-> cafeteria (1.2 m)
    # furniture
    p.solid(1.0, 6.5, 2.6, 7.3)  # S1 desks
    p.solid(1.0, 4.0, 2.6, 4.8)
    p.solid(5.6, 5.5, 6.3, 8.5)  # S1 cabinet
    p.solid(8.0, 3.5, 11.5, 5.0)  # S2 table
    p.solid(13.4, 1.0, 14.0, 7.5)  # S3 shelves
    p.solid(16.0, 5.0, 18.0, 6.0)  # S3 table
    p.solid(2.5, 15.5, 6.5, 16.7)  # N1 meeting table
    p.solid(1.0, 19.8, 1.8, 20.6)  # N1 lectern
    p.solid(10.5, 13.0, 12.5, 13.8)  # N2a desks
    p.solid(15.0, 13.0, 17.0, 13.8)
    p.solid(15.0, 14.8, 17.0, 15.6)
    p.solid(9.6, 20.4, 11.2, 21.2)  # N2b desk
    p.solid(17.0, 20.4, 18.6, 21.2)  # N2c desk
    p.solid(21.0, 3.0, 26.0, 3.9)  # lab benches
    p.solid(21.0, 7.0, 26.0, 7.9)
    p.solid(28.5, 1.0, 30.5, 3.0)  # lab machine
    p.solid(24.9, 10.0, 25.4, 10.5)  # lab pillar
    for x in (21.5, 24.5, 27.5):  # cafeteria tables
        for y in (14.8, 18.9):
            p.solid(x, y, x + 1.0, y + 1.0)
    p.solid(30.2, 14.0, 31.0, 20.0)  # cafeteria counter
    regions = (
        box(20.0, 16.2, 29.5, 18.5),  # cafeteria, between the table rows
        box(20.0, 4.3, 27.0, 6.6),  # lab, between the benches
        box(1.0, 12.2, 8.0, 15.0),  # meeting room, in front of the table
    )
    return BuiltScenario(p.grid(), Pose2D(3.0, 2.2, 0.0), regions, 30.0, {"non_dense": 10, "dense": 25})


def build_large() -> BuiltScenario:
    """Fig. 16(b): one long narrow corridor with wide halls on either side."""
    p = FloorPlan("large", 1032, 749)
    p.outer_wall(0.3)
    top = 749 * RESOLUTION_M - 0.3  # inner face of the north outer wall (37.15 m)
    # the corridor: y 17.6..19.4 (1.8 m wide), x 0.3..51.3 (51 m long)
    p.solid(0.3, 17.3, 51.3, 17.6)
    p.solid(0.3, 19.4, 51.3, 19.7)
    # south: halls SW | SE
    p.solid(25.6, 0.3, 25.9, 17.3)
    p.opening(25.6, 8.0, 25.9, 9.6)  # SW <-> SE (1.6 m)
    p.opening(5.0, 17.3, 6.6, 17.6)  # corridor -> SW (1.6 m)
    p.opening(18.0, 17.3, 19.6, 17.6)
    p.opening(31.0, 17.3, 32.6, 17.6)  # corridor -> SE
    p.opening(44.0, 17.3, 45.6, 17.6)
    # north: hall NW | six offices | hall NE
    p.solid(17.0, 19.7, 17.3, top)
    p.solid(34.3, 19.7, 34.6, top)
    p.opening(8.0, 19.4, 9.6, 19.7)  # corridor -> NW (1.6 m)
    p.opening(13.0, 19.4, 14.4, 19.7)  # corridor -> NW (1.4 m)
    p.opening(41.0, 19.4, 42.6, 19.7)  # corridor -> NE (1.6 m)
    p.opening(47.0, 19.4, 48.4, 19.7)  # corridor -> NE (1.4 m)
    p.solid(22.85, 19.7, 23.0, top)  # office partitions (0.15 m)
    p.solid(28.6, 19.7, 28.75, top)
    p.solid(17.3, 28.0, 34.3, 28.2)  # front offices | back offices
    for x0 in (17.3, 23.0, 28.75):
        p.opening(x0 + 2.2, 19.4, x0 + 3.3, 19.7)  # corridor -> front office (1.1 m)
        p.opening(x0 + 0.8, 28.0, x0 + 1.8, 28.2)  # front -> back office (1.0 m)
        p.solid(x0 + 0.6, 25.5, x0 + 2.6, 26.3)  # desk
        p.solid(x0 + 2.8, 34.0, x0 + 4.8, 34.8)  # back-office desk
    # SW hall: storage racks and columns
    for y in (3.0, 7.0, 11.0):
        p.solid(2.0, y, 11.0, y + 1.0)
    for x in (14.0, 20.0):
        for y in (4.0, 10.0):
            p.solid(x, y, x + 0.5, y + 0.5)
    # SE hall: machines and columns
    p.solid(29.0, 2.0, 33.0, 5.0)
    p.solid(37.0, 2.0, 41.0, 5.0)
    p.solid(46.0, 2.0, 50.0, 6.0)
    p.solid(46.0, 10.0, 49.0, 14.0)
    for x in (30.0, 44.0):
        p.solid(x, 11.0, x + 0.5, 11.5)
    # NW hall: tables and columns
    p.solid(2.0, 33.0, 8.0, 34.5)
    p.solid(10.0, 33.0, 15.5, 34.5)
    p.solid(8.5, 27.0, 9.0, 27.5)
    # NE hall: racks along the east wall and columns
    for y in (23.0, 27.0, 31.0):
        p.solid(47.5, y, 50.8, y + 1.2)
    p.solid(40.0, 33.5, 40.5, 34.0)
    regions = (
        box(34.0, 7.0, 45.0, 10.5),  # SE hall, between the machines and the columns
        box(3.0, 22.0, 15.0, 26.0),  # NW hall
        box(20.5, 17.8, 33.5, 19.2),  # the corridor itself, in front of the offices
        box(36.0, 22.5, 46.0, 30.5),  # NE hall
    )
    return BuiltScenario(p.grid(), Pose2D(14.0, 14.5, 0.0), regions, 10.0, {"non_dense": 20, "dense": 40})


def check(s: BuiltScenario) -> list[str]:
    """Problems of a built scenario (empty if it is fine)."""
    problems: list[str] = []
    g = s.grid
    clear = clearance_m(g)
    rc = g.cells_from_points(s.start.xy.reshape(1, 2))[0]
    if clear[rc[0], rc[1]] < START_CLEARANCE_M:
        problems.append(f"{g.name}: start has clearance {clear[rc[0], rc[1]]:.2f} m")
    cspace = clear >= TRAVERSE_CLEARANCE_M
    labels, _ = ndimage.label(cspace)
    home = labels[rc[0], rc[1]]
    sizes = np.bincount(labels.ravel())
    cell_m2 = g.cell_area_m2
    for lab in np.flatnonzero(sizes):
        if lab not in (0, home) and sizes[lab] * cell_m2 > 0.5:
            rr, cc = np.argwhere(labels == lab)[0]
            problems.append(f"{g.name}: a {sizes[lab] * cell_m2:.1f} m2 free area near cell ({rr}, {cc}) "
                            "is cut off for the robot")
    for i, poly in enumerate(s.regions):
        cells = region_cells(g, poly)
        if np.any(cells & ~g.free):
            n_blocked = np.count_nonzero(cells & ~g.free)
            problems.append(f"{g.name}: region {i} overlaps {n_blocked} blocked cells")
        if not np.any(cells & (labels == home)):
            problems.append(f"{g.name}: region {i} is not reachable from the start")
        if np.any(cells & cspace & (labels != home)):
            problems.append(f"{g.name}: part of region {i} is cut off from the start")
        dist = poly.distance(Polygon.from_bounds(*(s.start.xy - 1e-9), *(s.start.xy + 1e-9)))
        if dist < MIN_REGION_START_DISTANCE_M:
            problems.append(f"{g.name}: region {i} is only {dist:.1f} m from the start")
    return problems


def _toml(name: str, s: BuiltScenario) -> str:
    lines = [
        f"# Built-in scenario {name!r} (MADA Sec. 8.1.1, Fig. 16); made by tools/make_builtin_maps.py",
        f'name = "{name}"',
        f'map = "{name}.yaml"',
        f"visibility_range_m = {s.visibility_range_m!r}",
        "",
        "[start]",
        f"x_m = {s.start.x_m!r}",
        f"y_m = {s.start.y_m!r}",
        f"yaw_rad = {s.start.yaw_rad!r}",
        "",
        "[obstacles]",
        *(f"{k} = {v}" for k, v in s.presets.items()),
    ]
    for poly in s.regions:
        pts = ", ".join(f"[{x!r}, {y!r}]" for x, y in list(poly.exterior.coords)[:-1])
        lines += ["", "[[people_regions]]", f"polygon = [{pts}]"]
    return "\n".join(lines) + "\n"


def write_all(out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, build in (("small", build_small), ("large", build_large)):
        s = build()
        problems = check(s)
        if problems:
            raise SystemExit("built-in maps are broken:\n  " + "\n  ".join(problems))
        yaml_path = out_dir / f"{name}.yaml"
        written.append(save_ros_map(s.grid, yaml_path))
        written.append(yaml_path)
        toml_path = out_dir / f"{name}.toml"
        toml_path.write_text(_toml(name, s), encoding="utf-8")
        written.append(toml_path)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare with the committed files")
    ap.add_argument("--out", type=Path, default=DATA_DIR, help="output folder (default common/maps/data)")
    args = ap.parse_args(argv)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            fresh = write_all(Path(tmp))
            stale = [
                f.name
                for f in fresh
                if not (args.out / f.name).exists() or not filecmp.cmp(f, args.out / f.name, shallow=False)
            ]
        if stale:
            print("out of date: " + ", ".join(sorted(set(stale))), file=sys.stderr)
            return 1
        print("built-in maps are up to date")
        return 0
    for f in write_all(args.out):
        print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
