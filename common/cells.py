"""Index helpers for boolean cell masks.

`nonzero_rc` is ``np.nonzero`` for 2-D masks, the same arrays in the same (row-major) order, at a
fraction of the cost: numpy's 2-D ``nonzero`` is 3-7x slower than ``flatnonzero`` plus a divmod
(numpy 2.4 on this project's machine: 1.44 ms against 0.24 ms on a 750 x 1032 mask with 1 % set).
"""

from __future__ import annotations

import numpy as np


def read_only(array: np.ndarray) -> np.ndarray:
    """``array``, no longer writeable: how a module-level numpy constant is made (no module state)."""
    array.setflags(write=False)
    return array


EIGHT_CONNECTED = read_only(np.ones((3, 3), dtype=bool))  # ndimage.label's structure: 8-neighbours


def nonzero_rc(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the true cells of a 2-D mask, row-major, as ``np.nonzero(mask)``."""
    w = mask.shape[1]
    if w == 0 or mask.shape[0] == 0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy()
    return np.divmod(np.flatnonzero(mask), w)
