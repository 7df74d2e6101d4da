"""Offline planning (paper Sec. 6): distance to static obstacles, partitions (Alg. 1), graph G_P."""

from common.offline.distance import static_distance_m
from common.offline.graph import PartitionGraph, adjacent_pairs, build_partition_graph
from common.offline.partition import (
    Partitioning,
    find_partition_points,
    label_partitions,
    partition_scenario,
    partition_stats,
)
from common.offline.plan import (
    OfflineConfig,
    OfflinePlan,
    build_offline_plan,
    monitor_target,
    partition_of,
    plan_to_json,
)

__all__ = [
    "OfflineConfig",
    "OfflinePlan",
    "PartitionGraph",
    "Partitioning",
    "adjacent_pairs",
    "build_offline_plan",
    "build_partition_graph",
    "find_partition_points",
    "label_partitions",
    "monitor_target",
    "partition_of",
    "partition_scenario",
    "partition_stats",
    "plan_to_json",
    "static_distance_m",
]
