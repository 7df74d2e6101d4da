"""The missions of README.md, in process, two at a time; one JSON line per mission.

    .venv/bin/python tools/make_check_maps.py out/check-maps
    PYTHONPATH=. .venv/bin/python docs/results/session14/batch.py OUT.jsonl LABEL core large
"""

from __future__ import annotations

import json
import sys
import time
from multiprocessing import Pool

MAPS = "out/check-maps"
SETS = {
    "core": [("small", 0, 0)]
    + [("small", 10, s) for s in range(5)]
    + [("small", 25, s) for s in (0, 1)]
    + [(f"{MAPS}/{m}.yaml", 0, 0) for m in ("office", "ward", "warehouse")]
    + [("../shared/maps/depot.yaml", 0, 0)],
    "large": [("large", 20, s) for s in range(3)],
}


def run(spec: tuple[str, int, int]) -> dict:
    from common.mission.config import MissionConfig
    from common.mission.runner import run_mission

    name, people, seed = spec
    t0 = time.time()
    s = run_mission(MissionConfig(map=name, obstacles=people, seed=seed, max_time_s=900.0)).summary
    return {
        "map": name.rsplit("/", 1)[-1], "n": people, "seed": seed, "end": s["end_reason"],
        "t": s["mission_time_s"], "mon": s["monitored_ratio"], "L": s["path_length_m"],
        "disc": s["discarded_cells"], "wall": round(time.time() - t0, 1),
    }


def main(argv: list[str]) -> int:
    out, label, *sets = argv
    specs = [spec for name in sets for spec in SETS[name]]
    with Pool(2) as pool, open(out, "a") as f:
        for row in pool.imap(run, specs):
            row["label"] = label
            f.write(json.dumps(row) + "\n")
            f.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
