"""The former module of the FMM paths, now the package `common.planning.fmm`: its public names, for
code written against the old path (new code imports `common.planning.fmm`)."""

from common.planning.fmm import FrontCache, PathPlan, corridor_mask, descend_path, plan_path, travel_time

__all__ = ["FrontCache", "PathPlan", "corridor_mask", "descend_path", "plan_path", "travel_time"]
