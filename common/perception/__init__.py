"""Planner-side perception (paper Sec. 7.2.1, Alg. 3; Sec. 8.2.4; Sec. 8.3.1).

From the robot's LaserScan and pose only: the visible region x_v and the monitored map
(``visibility``), the visible dynamic obstacles x_vo (``detection``, Alg. 3 line 1), their
tracks and trajectories chi_do (``tracking``, lines 2-3) and the dynamic areas A_d^obs
with density and memory modes (``dynamic_areas``, lines 4-7, Fig. 13).
"""

from common.perception.detection import DetectionConfig, Detections, detect_obstacles
from common.perception.dynamic_areas import (
    MEMORY_MODES,
    DynamicArea,
    DynamicAreaBuilder,
    DynamicAreaConfig,
    ObstacleSet,
    projected_obstacles,
    rasterize_polygon,
)
from common.perception.tracking import Track, Tracker, TrackerConfig
from common.perception.visibility import ObservedMap, VisibleRegion, visible_region

__all__ = [
    "MEMORY_MODES",
    "DetectionConfig",
    "Detections",
    "DynamicArea",
    "DynamicAreaBuilder",
    "DynamicAreaConfig",
    "ObservedMap",
    "ObstacleSet",
    "Track",
    "Tracker",
    "TrackerConfig",
    "VisibleRegion",
    "detect_obstacles",
    "projected_obstacles",
    "rasterize_polygon",
    "visible_region",
]
