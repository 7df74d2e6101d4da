"""MADA on `large` with and without `--fmm-corridor`, paired by seed and environment (seeds 0-29).

Run from the repository root: ``python docs/results/corridor-check/compare.py``. Seeds 0-9 of the
exact planner are the committed Fig. 18 sweep (docs/results/strategies); the rest are the runs of
this folder (`mada sweep` of the two TOMLs here, commit `a021db3`). ``--corridor FILE ...`` compares
other corridor runs with the same exact ones (e.g. ``corridor2-seeds-0-29.jsonl``, eighth session).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics as st
from pathlib import Path

HERE = Path(__file__).resolve().parent


def load(paths: list[Path], *, mada_large_only: bool = True) -> dict:
    """Summaries of the ok runs by (seed, obstacles, obstacle_speed), or by (strategy, map, seed,
    obstacles, obstacle_speed) with ``mada_large_only=False``."""
    out = {}
    for path in paths:
        for line in path.read_text().splitlines():
            r = json.loads(line)
            p = r["params"]
            if r.get("status") != "ok":
                continue
            env = (r["seed"], p["obstacles"], p["obstacle_speed"])
            if not mada_large_only:
                out[(p["strategy"], p["map"], *env)] = r["summary"]
            elif p.get("strategy", "mada") == "mada" and p.get("map", "large") == "large":
                out[env] = r["summary"]
    return out


def sign_test_p(k: int, n: int) -> float:
    """Two-sided exact binomial (p = 1/2) probability of a split at least as uneven as k of n."""
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(0, min(k, n - k) + 1)) / 2**n
    return min(1.0, 2 * tail)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--corridor", nargs="+", type=Path, default=[
        HERE / "corridor-seeds-0-9-strategies-large.jsonl", HERE / "corridor-seeds-10-29.jsonl"])
    args = ap.parse_args()
    exact = load([HERE.parent / "strategies" / "runs.jsonl", HERE / "exact-seeds-10-29.jsonl"])
    corr = load(args.corridor)
    keys = sorted(set(exact) & set(corr))
    a, b = [exact[k] for k in keys], [corr[k] for k in keys]
    pairs = list(zip(a, b, strict=True))
    outcome = ("monitored_ratio", "mission_time_s", "collided", "path_length_m", "end_reason")
    same = sum(all(x[f] == y[f] for f in outcome) for x, y in pairs)
    print(f"{len(keys)} paired missions, {same} with the same outcome ({', '.join(outcome)})")
    med_a = st.median(x["monitored_ratio"] for x in a)
    med_b = st.median(y["monitored_ratio"] for y in b)
    print(f"median monitored ratio: exact {100 * med_a:.1f} %, corridor {100 * med_b:.1f} %")
    rng = random.Random(0)
    diffs = []
    for _ in range(2000):
        idx = [rng.randrange(len(keys)) for _ in keys]
        med = [st.median(side[i]["monitored_ratio"] for i in idx) for side in (a, b)]
        diffs.append(med[1] - med[0])
    diffs.sort()
    lo, hi = 100 * diffs[50], 100 * diffs[1949]
    print(f"paired bootstrap 95 % interval of the difference of medians: {lo:+.2f} .. {hi:+.2f} pt")
    only_a = sum(x["collided"] and not y["collided"] for x, y in pairs)
    only_b = sum(y["collided"] and not x["collided"] for x, y in pairs)
    p = sign_test_p(only_a, only_a + only_b)
    print(f"collisions: exact {sum(x['collided'] for x in a)}, corridor {sum(y['collided'] for y in b)} "
          f"(only exact {only_a}, only corridor {only_b}; two-sided sign test p = {p:.2f})")
    env: dict[str, list[int]] = {}
    for k, (x, y) in zip(keys, pairs, strict=True):
        e = env.setdefault(f"{k[1]}/{k[2]}", [0, 0, 0])
        e[0] += 1
        e[1] += x["collided"]
        e[2] += y["collided"]
    for name, (n, ca, cb) in sorted(env.items()):
        print(f"  {name}: {n} missions, collisions exact {ca}, corridor {cb}")


if __name__ == "__main__":
    main()
