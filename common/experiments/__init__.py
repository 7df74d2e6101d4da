"""Evaluation experiments of the MADA paper (Sec. 8.2, Figs. 18-25): experiment TOML -> runs
(`grid`), and the results table, group statistics, findings and report (`results`).

Both modules are pure (no processes, no plotting); `services/commands/sweep.py` executes the runs."""

from common.experiments.grid import (
    METRICS,
    Experiment,
    Finding,
    FindingCheck,
    RunSpec,
    expand_runs,
    load_experiment,
    parse_experiment,
    run_id_of,
)

__all__ = [
    "METRICS",
    "Experiment",
    "Finding",
    "FindingCheck",
    "RunSpec",
    "expand_runs",
    "load_experiment",
    "parse_experiment",
    "run_id_of",
]
