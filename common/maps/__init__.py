"""Maps and scenarios: ROS map_server maps and the built-in scenarios of Sec. 8.1.1 (Fig. 16)."""

from common.maps.ros_map import grid_from_occupancy, load_ros_map, read_map_yaml, save_ros_map
from common.maps.scenario import Scenario, load_scenario, parse_start

__all__ = [
    "Scenario",
    "grid_from_occupancy",
    "load_ros_map",
    "load_scenario",
    "parse_start",
    "read_map_yaml",
    "save_ros_map",
]
