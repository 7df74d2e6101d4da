"""An open tour over the partitions left to monitor: the order in which to visit them.

The paper's branch selection (eq. 2) is greedy: it picks the cheapest branch now, which on a map of
rooms leaves shadows behind in a room and comes back for them at the end (measured on ``small``
with no people: 83 m of the 198 m mission went on returns for the last 1.8 % of the cells). A tour
over all the partitions still to visit, from the robot's partition, finishes a room before it
leaves it, because leaving and coming back costs the tour twice the door. The tour's first stop is
the next partition (``HighLevelConfig.partition_order = "tour"``); eq. (2) stays available as
``"branch"``. See docs/paper-notes.md, Sec. 7.1.2.

`open_tour` is a deterministic heuristic for the open travelling-salesman path with a fixed start:
nearest-neighbour construction (or a previous tour, warm start), then the best of all 2-opt segment
reversals and Or-opt moves of one to three stops that join a stop to one of its ten cheapest
(neighbour lists), applied one at a time (each evaluation one vectorised K x 10 array) until no
move shortens it by more than ``_EPS_S`` or a call's bound of moves is reached. Costs are travel times
between the partition points x_p along G_P (Dijkstra, eq. 3's d_ij / v_max).
"""

from __future__ import annotations

import numpy as np

_EPS_S = 1e-9  # improvements below this are rounding, not a shorter tour, seconds
_NEIGHBOURS = 10  # moves join a stop to one of its 10 cheapest stops (neighbour lists, as in LKH)
_MAX_MOVES = 64  # improving moves per call: an anytime bound; the next call goes on from this tour


def tour_length(cost: np.ndarray, order: np.ndarray) -> float:
    """Length of the open tour start(0) -> order[0] -> ... -> order[-1] over ``cost`` [K+1, K+1]."""
    seq = np.concatenate([[0], np.asarray(order, dtype=np.int64)])
    return float(cost[seq[:-1], seq[1:]].sum())


def open_tour(cost: np.ndarray, warm: np.ndarray | None = None, *, max_moves: int = _MAX_MOVES) -> np.ndarray:
    """Order of the stops 1..K of ``cost`` (row/column 0 is the start) for a short open tour.

    ``cost`` is a finite, non-negative [K+1, K+1] matrix (need not be symmetric: reversals use the
    segment's own cost both ways); ``warm`` is an order of some of the stops (others are appended
    by nearest neighbour) to start from; at most ``max_moves`` improving moves are made (a caller
    that passes the result back as ``warm`` next time goes on improving it). Returns int64 [K], a
    permutation of 1..K.
    """
    cost = np.asarray(cost, dtype=np.float64)
    k = cost.shape[0] - 1
    if k <= 0:
        return np.zeros(0, dtype=np.int64)
    if not np.isfinite(cost).all():
        raise ValueError("tour costs must be finite")
    order = _construct(cost, warm)
    nn = _neighbours(cost, min(k, _NEIGHBOURS))
    for _ in range(max_moves):
        g2, i2, j2 = _best_reversal(cost, order, nn)
        g3, i3, n3, p3 = _best_run_move(cost, order, nn)
        if max(g2, g3) <= _EPS_S:
            break
        if g2 >= g3:
            order[i2:j2 + 1] = order[i2:j2 + 1][::-1].copy()
        else:
            order[:] = _moved(order, i3, n3, p3)
    return order


def _construct(cost: np.ndarray, warm: np.ndarray | None) -> np.ndarray:
    k = cost.shape[0] - 1
    seq: list[int] = []
    used = np.zeros(k + 1, dtype=bool)
    used[0] = True
    if warm is not None:
        for s in np.asarray(warm, dtype=np.int64).tolist():
            if 1 <= s <= k and not used[s]:
                seq.append(s)
                used[s] = True
    last = seq[-1] if seq else 0
    while len(seq) < k:
        row = np.where(used, np.inf, cost[last])
        nxt = int(np.argmin(row))  # ties: the lowest index, deterministic
        seq.append(nxt)
        used[nxt] = True
        last = nxt
    return np.asarray(seq, dtype=np.int64)


def _neighbours(cost: np.ndarray, m: int) -> np.ndarray:
    """int64 [K+1, m]: for the start and each stop, its ``m`` cheapest stops (never itself)."""
    c = cost[:, 1:].copy()
    k = c.shape[1]
    c[np.arange(1, k + 1), np.arange(k)] = np.inf  # a stop is not its own neighbour
    if m >= k:
        nn = np.argsort(c, axis=1, kind="stable")[:, :m]
    else:
        part = np.argpartition(c, m - 1, axis=1)[:, :m]
        rows = np.arange(c.shape[0])[:, None]
        nn = part[rows, np.argsort(c[rows, part], axis=1, kind="stable")]
    return nn + 1


def _best_reversal(cost: np.ndarray, order: np.ndarray, nn: np.ndarray) -> tuple[float, int, int]:
    """The 2-opt move of largest gain among those whose new edge a -> c joins neighbours:
    reverse order[i..j] (i < j), a the stop before order[i], c = order[j]. (gain, i, j)."""
    k = order.size
    if k < 2:
        return 0.0, 0, 0
    seq = np.concatenate([[0], order])
    pos = np.empty(k + 1, dtype=np.int64)
    pos[order] = np.arange(k)
    fwd = np.concatenate([[0.0], np.cumsum(cost[order[:-1], order[1:]])])  # along order, to index j
    bwd = np.concatenate([[0.0], np.cumsum(cost[order[1:], order[:-1]])])  # the same edges reversed
    i = np.arange(k)[:, None]
    a = seq[:k][:, None]  # the stop before order[i]
    c = nn[seq[:k]]  # [k, m] candidate c for each i (stops only: `_neighbours` never names the start)
    j = pos[c]
    b = order[:k][:, None]
    has_d = j + 1 < k
    d = order[np.minimum(j + 1, k - 1)]
    old = cost[a, b] + (fwd[j] - fwd[i]) + np.where(has_d, cost[c, d], 0.0)
    new = cost[a, c] + (bwd[j] - bwd[i]) + np.where(has_d, cost[b, d], 0.0)
    gain = np.where(j > i, old - new, -np.inf)
    flat = int(np.argmax(gain))  # ties: the first in row-major order, deterministic
    bi, bm = divmod(flat, gain.shape[1])
    return float(gain[bi, bm]), bi, int(j[bi, bm])


def _best_run_move(cost: np.ndarray, order: np.ndarray, nn: np.ndarray) -> tuple[float, int, int, int]:
    """The Or-opt move of largest gain: a run of 1-3 stops to another gap, same direction, next to
    a neighbour (after a neighbour of its first stop, or before a neighbour of its last).
    (gain, run start i, run length, gap p of the sequence start, stops..., end)."""
    k = order.size
    seq = np.concatenate([[0], order, [-1]])  # -1: the open end
    pos_seq = np.empty(k + 1, dtype=np.int64)  # index in seq of each stop (the start at 0)
    pos_seq[0] = 0
    pos_seq[order] = np.arange(1, k + 1)
    best = (0.0, 0, 1, 0)
    for length in (1, 2, 3):
        if length > k:
            break
        i = np.arange(k - length + 1)
        first, last = order[i], order[i + length - 1]
        prev, nxt = seq[i], seq[i + length + 1]
        n_ok = nxt >= 0
        n0 = np.where(n_ok, nxt, 0)
        removal = cost[prev, first] + np.where(n_ok, cost[last, n0] - cost[prev, n0], 0.0)
        # gaps p (between seq[p] and seq[p + 1]): after a neighbour of ``first``, before one of ``last``
        gaps = np.concatenate([pos_seq[nn[first]], pos_seq[nn[last]] - 1, np.full((i.size, 1), k)], axis=1)
        ga = seq[gaps]
        gb = seq[gaps + 1]
        b_ok = gb >= 0
        b0 = np.where(b_ok, gb, 0)
        ins = cost[ga, first[:, None]] + np.where(b_ok, cost[last[:, None], b0] - cost[ga, b0], 0.0)
        touching = (gaps >= i[:, None]) & (gaps <= i[:, None] + length)
        gain = np.where(touching | (gaps < 0), -np.inf, removal[:, None] - ins)
        flat = int(np.argmax(gain))
        ri, rc = divmod(flat, gain.shape[1])
        if gain[ri, rc] > best[0]:
            best = (float(gain[ri, rc]), ri, length, int(gaps[ri, rc]))
    return best


def _moved(order: np.ndarray, i: int, length: int, gap: int) -> np.ndarray:
    run = order[i:i + length]
    rest = np.concatenate([order[:i], order[i + length:]])
    at = gap if gap < i else gap - length  # the gap's index in ``rest``
    return np.concatenate([rest[:at], run, rest[at:]])
