"""Maps nobody tuned on, for `tools/coverage_check.py`: ROS map_server pairs (PGM + YAML).

- ``office``: 0.05 m cells, origin (-7.3, 4.1): rooms off a corridor, desks against walls with
  0.15-0.3 m gaps behind them, cabinets, a door narrower than the robot (a room seen only through it).
- ``warehouse``: 0.03 m cells, origin (2.0, -1.5): rows of shelves with 1.2 m aisles, pillars.
- ``ward``: 0.04 m cells, origin (12.5, -30.2): a hospital ward (session 11): a 2 m corridor with
  a bend, eight rooms of 3.5 x 4 m off it through 0.9 m doors, beds and cupboards against the
  walls, a nurses' station island in the corridor's wide end.

    .venv/bin/python tools/make_check_maps.py OUT_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def _write(out: Path, name: str, occ: np.ndarray, res: float, origin: tuple[float, float]) -> None:
    img = np.where(occ, 0, 254).astype(np.uint8)[::-1]  # row 0 of a PGM is the map's top
    h, w = img.shape
    (out / f"{name}.pgm").write_bytes(b"P5\n%d %d\n255\n" % (w, h) + img.tobytes())
    (out / f"{name}.yaml").write_text(
        f"image: {name}.pgm\nmode: trinary\nresolution: {res}\norigin: [{origin[0]}, {origin[1]}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.25\n"
    )


def _box(occ: np.ndarray, res: float, x0: float, y0: float, x1: float, y1: float, *, value=True) -> None:
    occ[round(y0 / res) : round(y1 / res), round(x0 / res) : round(x1 / res)] = value


def _outer_walls(occ: np.ndarray, res: float, w_m: float, h_m: float, t: float) -> None:
    for x0, y0, x1, y1 in [(0, 0, w_m, t), (0, h_m - t, w_m, h_m), (0, 0, t, h_m), (w_m - t, 0, w_m, h_m)]:
        _box(occ, res, x0, y0, x1, y1)


def office(res: float = 0.05) -> np.ndarray:
    w_m, h_m = 18.0, 12.0
    occ = np.zeros((int(h_m / res), int(w_m / res)), dtype=bool)
    t = 0.15  # wall thickness
    _outer_walls(occ, res, w_m, h_m, t)
    _box(occ, res, 0, 5.0, w_m, 5.0 + t)  # corridor walls
    _box(occ, res, 0, 7.0, w_m, 7.0 + t)
    for x in (6.0, 12.0):  # room walls, south and north
        _box(occ, res, x, 0, x + t, 5.0)
        _box(occ, res, x, 7.0, x + t, h_m)
    for x in (2.0, 8.0, 14.0):  # doors of 1.0 m into the south rooms
        _box(occ, res, x, 5.0, x + 1.0, 5.0 + t, value=False)
    for x in (2.0, 14.0):  # and the north rooms; the middle one only through a 0.3 m slot
        _box(occ, res, x, 7.0, x + 1.0, 7.0 + t, value=False)
    _box(occ, res, 8.0, 7.0, 8.3, 7.0 + t, value=False)
    # desks along walls with thin gaps behind them, cabinets, a table in the middle of a room
    for x0, y0, x1, y1 in [
        (0.4, 0.35, 2.4, 1.0), (3.0, 0.3, 5.4, 0.9), (6.45, 2.5, 7.2, 4.6), (9.0, 0.45, 11.6, 1.1),
        (12.5, 0.3, 13.2, 2.5), (15.0, 2.0, 16.5, 3.0), (0.45, 10.8, 2.5, 11.55), (3.5, 8.5, 5.0, 9.5),
        (6.45, 7.6, 7.2, 11.5), (9.0, 9.0, 10.5, 10.0), (12.6, 10.9, 17.4, 11.6), (15.5, 7.6, 17.5, 8.2),
    ]:
        _box(occ, res, x0, y0, x1, y1)
    return occ


def warehouse(res: float = 0.03) -> np.ndarray:
    w_m, h_m = 16.0, 10.0
    occ = np.zeros((int(h_m / res), int(w_m / res)), dtype=bool)
    t = 0.15
    _outer_walls(occ, res, w_m, h_m, t)
    for i in range(6):  # shelf rows 0.6 m deep, 1.2 m aisles, a cross aisle in the middle
        y = 1.4 + i * 1.3
        if y + 0.6 > h_m - 1.0:
            break
        _box(occ, res, 1.5, y, 7.0, y + 0.6)
        _box(occ, res, 8.5, y, 14.0, y + 0.6)
    for x, y in [(7.6, 0.6), (7.6, 9.0), (14.8, 5.0)]:  # pillars
        _box(occ, res, x, y, x + 0.3, y + 0.3)
    return occ


def ward(res: float = 0.04) -> np.ndarray:
    w_m, h_m = 30.0, 14.0
    occ = np.zeros((int(h_m / res), int(w_m / res)), dtype=bool)
    t = 0.2
    _outer_walls(occ, res, w_m, h_m, t)
    _box(occ, res, 0, 4.0, 22.0, 4.0 + t)  # corridor y in (4.2, 6.2) up to x = 22, then a wide end
    _box(occ, res, 0, 6.2, 22.0, 6.2 + t)
    _box(occ, res, 22.0, 0, 22.0 + t, 4.2)
    for i in range(5):  # rooms south and north of the corridor, 0.9 m doors, beds and cupboards
        x = 0.5 + i * 4.3
        _box(occ, res, x + 3.7, 0, x + 3.7 + t, 4.0)
        _box(occ, res, x + 3.7, 6.4, x + 3.7 + t, h_m)
        _box(occ, res, x + 1.2, 4.0, x + 2.1, 4.0 + t, value=False)
        if i != 2:  # one north room has no door: seen from nowhere reachable
            _box(occ, res, x + 1.2, 6.2, x + 2.1, 6.2 + t, value=False)
        _box(occ, res, x + 0.3, 0.5, x + 1.2, 2.5)  # bed against the south room's wall
        _box(occ, res, x + 2.8, 0.3, x + 3.5, 0.9)  # cupboard in its corner, a 0.1 m gap behind
        _box(occ, res, x + 0.3, 11.0, x + 1.2, 13.5)  # the north room's bed
    _box(occ, res, 25.0, 6.0, 27.0, 8.0)  # the nurses' station in the wide end
    for x, y in [(23.5, 2.0), (28.0, 11.0)]:  # pillars
        _box(occ, res, x, y, x + 0.35, y + 0.35)
    return occ


def main(argv: list[str]) -> int:
    out = Path(argv[1] if len(argv) > 1 else "out/check-maps")
    out.mkdir(parents=True, exist_ok=True)
    _write(out, "office", office(), 0.05, (-7.3, 4.1))
    _write(out, "warehouse", warehouse(), 0.03, (2.0, -1.5))
    _write(out, "ward", ward(), 0.04, (12.5, -30.2))
    print(f"wrote {out}/office.yaml, {out}/warehouse.yaml and {out}/ward.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
