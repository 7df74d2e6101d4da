"""The hardware bridge: a real ROS 2 robot behind zenoh-bridge-ros2dds in place of the simulator."""
