"""The FMM travel time T over a velocity map F (paper Sec. 7.2.2, eq. (6)): ``skfmm.travel_time``.

T's unit: with ``resolution_m`` the cell side, T = metres / F. F is not a speed in m/s (D_so + n + 1),
so T is a planning cost, named ``_s`` by convention only.

Two kinds of source: ``"edge"`` (phi = -1 on the source cells: the front starts at their edges, T is
about half a cell there; the low-level path from the goal) and ``"centre"`` (phi = 0 on the source
cell: T = 0 at its centre; D_r from the robot in the high-level planners).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import skfmm

from common.errors import GoalUnreachable, PlanningError

SourceAt = Literal["edge", "centre"]


def travel_time(
    speed: np.ndarray,
    source_rc: np.ndarray | tuple[int, int],
    *,
    resolution_m: float,
    narrow: float = 0.0,
    order: int = 2,
    source_at: SourceAt = "edge",
) -> np.ma.MaskedArray:
    """T [H, W] from the source cell(s) with ``skfmm.travel_time`` over ``speed`` (F of eq. (6)).

    ``phi`` is 1 everywhere and -1 (``source_at="edge"``) or 0 (``"centre"``) on the source cells.
    Cells with zero speed, and cells that the front cannot reach, come back masked. ``narrow`` is
    scikit-fmm's narrow band in travel-time units (T's units): the front stops once T exceeds it and
    farther cells are masked; 0 = the whole map. ``order`` is the FMM order: 2 (default) keeps
    straight paths within ~0.3 cell of the line, 1 drifts ~0.7 cell on diagonals; their run times on
    a 1000x750 map are about the same. Source cells with zero speed are dropped; if none is left,
    or the ones left are walled in by zero-speed cells (a person's inflated disc around the goal),
    GoalUnreachable.
    """
    F = np.asarray(speed, dtype=np.float64)
    if F.ndim != 2:
        raise PlanningError(f"speed must be a 2-D array, got shape {F.shape}")
    if not (math.isfinite(narrow) and narrow >= 0):
        raise PlanningError(f"narrow must be a finite number >= 0, got {narrow!r}")
    src = np.asarray(source_rc, dtype=np.intp).reshape(-1, 2)
    h, w = F.shape
    inside = (src[:, 0] >= 0) & (src[:, 0] < h) & (src[:, 1] >= 0) & (src[:, 1] < w)
    src = src[inside]
    src = src[F[src[:, 0], src[:, 1]] > 0]
    if src.shape[0] == 0:
        raise GoalUnreachable("the goal cell is outside the map or impassable (zero speed)")
    phi = np.ones((h, w), dtype=np.float64)
    phi[src[:, 0], src[:, 1]] = -1.0 if source_at == "edge" else 0.0
    blocked = ~(F > 0)
    phi = np.ma.MaskedArray(phi, mask=blocked)
    try:
        T = skfmm.travel_time(phi, np.where(blocked, 1.0, F), dx=float(resolution_m), order=order,
                              narrow=float(narrow))
    except ValueError as exc:  # every source walled in by zero-speed cells: no front to march
        if "zero contour" not in str(exc):
            raise
        raise GoalUnreachable("the goal cell is passable but enclosed by impassable cells") from None
    T = np.ma.MaskedArray(T, copy=False)
    T.mask = np.ma.getmaskarray(T) | blocked
    return T
