"""The issue-4 quality bar for `--fmm-corridor` on experiments/strategies.toml, per strategy and map.

Run from the repository root: ``python docs/results/corridor-check/compare_strategies.py FILE ...``
with the corridor's runs (`mada sweep` output, any mix of strategies and maps). The exact planner's
runs are the committed Fig. 18 sweep (docs/results/strategies/runs.jsonl, which the exact planner
reproduces bit for bit). Pairs are matched by seed, strategy, map and environment.
"""

from __future__ import annotations

import argparse
import statistics as st
from pathlib import Path

from compare import load, sign_test_p

HERE = Path(__file__).resolve().parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corridor", nargs="+", type=Path)
    args = ap.parse_args()
    exact = load([HERE.parent / "strategies" / "runs.jsonl"], mada_large_only=False)
    corr = load(args.corridor, mada_large_only=False)
    keys = sorted(set(exact) & set(corr))
    groups = sorted({k[:2] for k in keys})
    print("strategy map: pairs, median monitored exact / corridor, collisions exact / corridor "
          "(only exact, only corridor, sign test p)")
    for g in groups:
        ks = [k for k in keys if k[:2] == g]
        a, b = [exact[k] for k in ks], [corr[k] for k in ks]
        ma = 100 * st.median(x["monitored_ratio"] for x in a)
        mb = 100 * st.median(y["monitored_ratio"] for y in b)
        only_a = sum(x["collided"] and not y["collided"] for x, y in zip(a, b, strict=True))
        only_b = sum(y["collided"] and not x["collided"] for x, y in zip(a, b, strict=True))
        ca, cb = sum(x["collided"] for x in a), sum(y["collided"] for y in b)
        verdict = "ok" if abs(mb - ma) <= 1.0 and cb <= ca else "NOT MET"
        print(f"{g[0]:>6} {g[1]:>5}: {len(ks)}, {ma:.1f} / {mb:.1f} %, {ca} / {cb} "
              f"({only_a}, {only_b}, p = {sign_test_p(only_a, only_a + only_b):.2f})  {verdict}")


if __name__ == "__main__":
    main()
