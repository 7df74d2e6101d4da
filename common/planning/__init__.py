"""Online planning (paper Sec. 7): the high-level planner (Sec. 7.1, `high_level`), the velocity map of
eq. (6) (`velocity_map`), the FMM travel times and paths (Sec. 7.2.2, the package `fmm`) and the
strategies behind one registry (`strategies.STRATEGIES`).

Importing the package imports every strategy module (each registers its strategies), so the registry
is complete wherever it is read."""

from common.planning import baselines, cbdb, dijkstra, social  # noqa: F401  (each registers its strategies)
