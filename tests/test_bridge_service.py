"""The hardware bridge as a real process on loopback Zenoh, against a fake ROS 2 robot.

The test node is the Zenoh router; the fake robot (tests/fake_ros_robot.py) publishes CDR scans
and odometry as zenoh-bridge-ros2dds would, and records the Twists it gets. Every wait is a
condition with a deadline.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fake_ros_robot import FakeRosRobot, room_grid  # tests/ is on sys.path (pytest prepend mode)

from common import messages as m
from common.errors import ConfigError
from common.geometry import Pose2D
from common.keys import Keys
from common.maps.ros_map import load_ros_map, save_ros_map
from common.robot import RobotConfig
from services.bridge.service import BridgeConfig, load_bridge_toml, safe_command
from services.runtime import Node, ZenohConfig, free_tcp_port, loopback_endpoint
from services.runtime.service_base import grid_of

DEADLINE_S = 30.0
START = Pose2D(2.0, 4.0, 0.0)
CMD_TIMEOUT_S = 0.5
POSE_TIMEOUT_S = 0.5
LATE_S = 0.35  # allowed lateness of a safety stop beyond its timeout (rate 20 Hz + scheduling)


# -- pure parts --------------------------------------------------------------------------------------
def test_bridge_config_keys_and_validation():
    cfg = BridgeConfig(ros_prefix="/bot1/", scan_topic="/scan")
    assert cfg.key(cfg.scan_topic) == "bot1/scan" and cfg.key(cfg.cmd_vel_topic) == "bot1/cmd_vel"
    assert BridgeConfig().key("odom") == "odom"
    assert cfg.mount == Pose2D(0.0, 0.0, 0.0)
    assert not BridgeConfig().stamped and BridgeConfig(distro="jazzy").stamped  # Jazzy: TwistStamped
    assert BridgeConfig(cmd_vel_type="twist_stamped").stamped and not BridgeConfig(
        distro="jazzy", cmd_vel_type="twist").stamped
    assert BridgeConfig().path_topic == "mada_path" and BridgeConfig().base_frame == "base_link"
    for bad in ({"pose_source": "gps"}, {"distro": "noetic"}, {"cmd_timeout_s": 0.0},
                {"scan_topic": "sc*an"}, {"laser_x_m": float("nan")}, {"cmd_vel_type": "ackermann"},
                {"base_frame": ""}, {"path_topic": "a//b"}):
        with pytest.raises(ConfigError):
            BridgeConfig(**bad)


def test_bridge_toml_file(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text('ros_prefix = "bot1"\npose_source = "amcl_pose"\nlaser_x_m = 0.12\n'
                    'map = "maps/hall.yaml"\n[mission]\nstrategy = "greedy"\nvisibility_range_m = 4.0\n')
    fields, mission = load_bridge_toml(path)
    assert fields["__map__"] == str(tmp_path / "maps/hall.yaml")
    del fields["__map__"]
    assert BridgeConfig(**fields).laser_x_m == 0.12
    assert mission == {"strategy": "greedy", "visibility_range_m": 4.0}
    path.write_text("lidar = 1\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_bridge_toml(path)


def test_safe_command_stops_on_stale_inputs_and_clamps():
    cfg, robot = BridgeConfig(), RobotConfig(v_max_mps=0.5, w_max_rps=1.5)
    cmd = m.CmdVel(stamp_s=0.0, step=0, v_mps=0.9, w_rps=-3.0)
    kw = {"cfg": cfg, "robot": robot}
    assert safe_command(10.0, running=True, cmd=cmd, cmd_wall_s=9.9, pose_wall_s=9.9, **kw) == (
        0.5, -1.5, "following")
    assert safe_command(10.0, running=True, cmd=cmd, cmd_wall_s=9.4, pose_wall_s=9.9, **kw)[:2] == (0.0, 0.0)
    assert safe_command(10.0, running=True, cmd=cmd, cmd_wall_s=9.9, pose_wall_s=9.4, **kw)[:2] == (0.0, 0.0)
    assert safe_command(10.0, running=False, cmd=cmd, cmd_wall_s=9.9, pose_wall_s=9.9, **kw)[:2] == (0.0, 0.0)
    assert safe_command(10.0, running=True, cmd=None, cmd_wall_s=9.9, pose_wall_s=9.9, **kw)[:2] == (0.0, 0.0)


# -- the process -------------------------------------------------------------------------------------
class Rig:
    """Router node + fake robot + processes of the stack."""

    def __init__(self, tmp_path: Path, robot_ns: str, *, publish_map: bool = False, **robot: object) -> None:
        self.tmp = tmp_path
        self.keys = Keys(robot_ns)
        self.endpoint = loopback_endpoint(free_tcp_port())
        self.node = Node("harness", self.keys, ZenohConfig(mode="router", listen=(self.endpoint,)))
        self.grid = room_grid(0.1)
        self.map_yaml = tmp_path / "room.yaml"
        save_ros_map(self.grid, self.map_yaml)
        self.robot = FakeRosRobot(self.endpoint, grid=self.grid, start=START, prefix="bot1",
                                  publish_map=publish_map, **robot)
        self.procs: list[subprocess.Popen] = []
        self._stop_cmds = threading.Event()

    def __enter__(self) -> Rig:
        self.node.open()
        self.watch = self.node.watch_liveliness()
        self.robot.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._stop_cmds.set()
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
        self.robot.__exit__()
        self.node.close()

    def spawn(self, module: str, *extra: str) -> subprocess.Popen:
        argv = [sys.executable, "-m", f"services.{module}", "--robot", self.keys.robot, "--connect",
                self.endpoint, "--no-rrd", "--startup-timeout", str(DEADLINE_S), *extra]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.procs.append(proc)
        return proc

    def spawn_bridge(self, *extra: str, mount: tuple[str, ...] = ("--laser-x", "0.1", "--laser-y", "0.05")
                     ) -> subprocess.Popen:
        proc = self.spawn("bridge", "--ros-prefix", "bot1", *mount,
                          "--cmd-timeout", str(CMD_TIMEOUT_S), "--pose-timeout", str(POSE_TIMEOUT_S),
                          "--out", str(self.tmp / "out"), *extra)
        self.wait_alive("bridge", proc)
        return proc

    def wait_alive(self, name: str, proc: subprocess.Popen) -> None:
        if not self.watch.wait_for(lambda alive: name in alive, timeout_s=DEADLINE_S):
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"{name} did not become ready: {err}")

    def command_stream(self, v: float, w: float) -> threading.Thread:
        """Publish CmdVel at 20 Hz until stop_commands() (a fixed-rate publisher, like a follower)."""
        pub = self.node.publisher(self.keys.cmd_vel, msg_type=m.CmdVel)
        self._stop_cmds.clear()
        self.last_cmd_s = math.inf

        def loop() -> None:
            k = 0
            while not self._stop_cmds.is_set():
                pub.put(m.CmdVel(stamp_s=0.0, step=k, v_mps=v, w_rps=w))
                self.last_cmd_s = time.monotonic()
                k += 1
                self._stop_cmds.wait(0.05)

        t = threading.Thread(target=loop, daemon=True)
        t.start()
        return t

    def stop_commands(self, t: threading.Thread) -> float:
        self._stop_cmds.set()
        t.join()
        return self.last_cmd_s

    def terminate(self, proc: subprocess.Popen) -> str:
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail("the process did not stop on SIGTERM")
        assert proc.returncode == 0, err
        return err


def _moving(v: float):
    return lambda t: abs(t.v_mps - v) < 1e-9 and not t.zero


def test_commands_stop_gives_a_zero_twist_and_the_map_comes_from_the_robot(tmp_path):
    with Rig(tmp_path, "t-bridge-a", publish_map=True) as rig:
        proc = rig.spawn_bridge()  # no --map: the OccupancyGrid on bot1/map
        got = rig.node.get(rig.keys.map, m.MapMsg, timeout_s=DEADLINE_S)
        assert got is not None
        served, from_file = grid_of(got), load_ros_map(rig.map_yaml)
        np.testing.assert_array_equal(served.free, from_file.free)
        np.testing.assert_array_equal(served.occupied, from_file.occupied)
        assert served.resolution_m == from_file.resolution_m and served.origin_xy_m == from_file.origin_xy_m
        cfg = rig.node.get(rig.keys.mission_config, m.MissionConfigMsg, timeout_s=DEADLINE_S)
        start = json.loads(cfg.config_json)["start"]
        assert start == pytest.approx([START.x_m, START.y_m, START.yaw_rad], abs=0.05)
        assert json.loads(cfg.config_json)["visibility_range_m"] == 5.0  # Sec. 8.5 default

        t0 = time.monotonic()
        stream = rig.command_stream(0.2, 0.0)
        first = rig.robot.wait_for_twist(_moving(0.2), after_s=t0, timeout_s=DEADLINE_S)
        assert first is not None, "the follower's command never reached the robot"
        moving = rig.robot.wait_for_twist(_moving(0.2), after_s=first.wall_s + 0.5, timeout_s=DEADLINE_S)
        assert moving is not None
        last_cmd = rig.stop_commands(stream)
        between = [t for t in rig.robot.twists_copy() if first.wall_s <= t.wall_s <= last_cmd]
        assert between and not any(t.zero for t in between)  # no stop while commands flow
        zero = rig.robot.wait_for_twist(lambda t: t.zero, after_s=last_cmd, timeout_s=DEADLINE_S)
        assert zero is not None
        assert zero.wall_s - last_cmd <= CMD_TIMEOUT_S + LATE_S
        assert zero.wall_s - last_cmd >= CMD_TIMEOUT_S - 0.1  # not before the timeout
        rig.terminate(proc)
        assert rig.robot.collisions == 0


def test_sigterm_sends_a_zero_twist_last(tmp_path):
    with Rig(tmp_path, "t-bridge-b") as rig:
        proc = rig.spawn_bridge("--map", str(rig.map_yaml))
        end = rig.node.latest(rig.keys.sim_status, m.MissionStatus, history=True)
        t0 = time.monotonic()
        stream = rig.command_stream(0.15, 0.1)
        first = rig.robot.wait_for_twist(_moving(0.15), after_s=t0, timeout_s=DEADLINE_S)
        assert first is not None
        later = rig.robot.wait_for_twist(_moving(0.15), after_s=first.wall_s + 0.3, timeout_s=DEADLINE_S)
        assert later is not None  # it has been driving for a while
        rig.terminate(proc)  # commands still flowing
        rig.stop_commands(stream)
        twists = rig.robot.twists_copy()
        assert any(not t.zero for t in twists)
        assert twists[-1].zero, "the last Twist after SIGTERM must be zero"
        status = end.wait_for(lambda s: True, timeout_s=DEADLINE_S)
        assert status is not None and status.state == "stopped"
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["end_reason"] == "stopped" and summary["steps"] > 0
        assert summary["path_length_m"] > 0.0


def test_pose_stops_updating_gives_a_zero_twist(tmp_path):
    with Rig(tmp_path, "t-bridge-c") as rig:
        proc = rig.spawn_bridge("--map", str(rig.map_yaml))
        t0 = time.monotonic()
        stream = rig.command_stream(0.1, 0.0)
        assert rig.robot.wait_for_twist(_moving(0.1), after_s=t0, timeout_s=DEADLINE_S) is not None
        rig.robot.odom_enabled.clear()
        t_stall = time.monotonic()
        zero = rig.robot.wait_for_twist(lambda t: t.zero, after_s=t_stall, timeout_s=DEADLINE_S)
        assert zero is not None
        assert zero.wall_s - t_stall <= POSE_TIMEOUT_S + LATE_S  # although the commands keep coming
        rig.robot.odom_enabled.set()
        t_back = time.monotonic()
        assert rig.robot.wait_for_twist(_moving(0.1), after_s=t_back, timeout_s=DEADLINE_S) is not None
        rig.stop_commands(stream)
        rig.terminate(proc)


def _supports_realtime(module: str) -> bool:
    argv = [sys.executable, "-m", f"services.{module}", "--help"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=DEADLINE_S, check=False)
    return "--realtime" in out.stdout


def test_end_to_end_monitoring_mission_in_real_time(tmp_path):
    if not all(_supports_realtime(s) for s in ("perception", "planner", "follower")):
        pytest.skip("waits on the --realtime flag of the perception, planner and follower services")
    with Rig(tmp_path, "t-bridge-d") as rig:
        status_rx = rig.node.latest(rig.keys.mission_status, m.MissionStatus)
        end = rig.node.latest(rig.keys.sim_status, m.MissionStatus, history=True)
        bridge = rig.spawn_bridge("--map", str(rig.map_yaml), "--visibility", "3.0", "--max-time", "50")
        stack = {name: rig.spawn(name, "--realtime") for name in ("perception", "planner", "follower")}
        for name, proc in stack.items():
            rig.wait_alive(name, proc)
        first = status_rx.wait_for(lambda s: True, timeout_s=DEADLINE_S)
        assert first is not None, "no mission_status from the planner"
        target = max(0.3, first.monitored_ratio + 0.2)
        best = status_rx.wait_for(lambda s: s.monitored_ratio >= target or s.state != "running", timeout_s=55)
        ratio = (best or status_rx.peek()).monitored_ratio
        assert ratio >= target, f"the observed share rose only from {first.monitored_ratio} to {ratio}"
        if end.peek() is None:
            rig.terminate(bridge)
        assert end.wait_for(lambda s: True, timeout_s=DEADLINE_S) is not None
        for name, proc in stack.items():
            try:
                _, err = proc.communicate(timeout=DEADLINE_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                pytest.fail(f"{name} did not stop at the end of the mission")
            assert proc.returncode == 0, err
        assert rig.robot.collisions == 0, "the robot hit a wall"
        assert any(not t.zero for t in rig.robot.twists_copy())
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["monitored_ratio"] >= first.monitored_ratio + 0.15  # the bridge saw it rise too
        assert summary["path_length_m"] > 1.0 and summary["steps"] > 100  # it really drove


# -- the ROS 2 robots of today: Jazzy's TwistStamped, TF localisation, RViz topics -----------------
def _areas(step: int) -> m.DynamicAreas:
    square = np.array([[6.0, 1.0], [7.0, 1.0], [7.0, 2.0], [6.0, 2.0]])
    triangle = np.array([[7.5, 5.0], [8.5, 5.0], [8.0, 6.0]])
    return m.DynamicAreas(
        stamp_s=1000.0 + step * 0.05, step=step, area_ids=np.array([3, 4], np.int64),
        dense=np.array([True, False]), density=np.array([0.9, 0.1]), n_obstacles=np.array([5, 1], np.int64),
        area_cells=np.array([100, 40], np.int64), polygons=[square, triangle],
        cells=[np.zeros((0, 2), np.int32), np.zeros((0, 2), np.int32)],
    )


@pytest.mark.parametrize("distro", ["humble", "jazzy"])
def test_a_stamped_robot_localised_only_through_tf_moves_and_sees_path_goal_and_areas(tmp_path, distro):
    """A robot that obeys only TwistStamped (Jazzy's default; on Humble on request), publishes no
    odometry (map -> odom -> base_link on /tf) and its laser mount only on /tf_static."""
    with Rig(tmp_path, f"t-bridge-tf-{distro}", stamped=True, localisation="tf", tf_static=True,
             distro=distro) as rig:
        extra = ["--distro", distro, "--pose-source", "tf", "--map", str(rig.map_yaml)]
        if distro == "humble":
            extra += ["--cmd-vel-type", "twist_stamped"]
        proc = rig.spawn_bridge(*extra, mount=())  # no --laser-x/-y: the mount must come from /tf_static
        cfg = rig.node.get(rig.keys.mission_config, m.MissionConfigMsg, timeout_s=DEADLINE_S)
        start = json.loads(cfg.config_json)["start"]
        assert start == pytest.approx([START.x_m, START.y_m, START.yaw_rad], abs=1e-6)  # map <- odom <- base

        pose_rx = rig.node.latest(rig.keys.pose, m.Pose)
        scan_rx = rig.node.latest(rig.keys.scan, m.Scan)
        t0 = time.monotonic()
        stream = rig.command_stream(0.2, 0.0)
        first = rig.robot.wait_for_twist(_moving(0.2), after_s=t0, timeout_s=DEADLINE_S)
        assert first is not None, "the stamped robot never got a TwistStamped it could decode"
        assert first.frame_id == "base_link"
        assert abs(first.stamp_s - first.robot_clock_s) < 0.5  # stamped in the robot's clock
        moved = pose_rx.wait_for(lambda p: p.x_m > START.x_m + 0.2, timeout_s=DEADLINE_S)
        assert moved is not None, "the pose from TF did not follow the robot"
        assert abs(moved.x_m - rig.robot.pose.x_m) < 0.3 and abs(moved.y_m - START.y_m) < 0.05
        assert moved.v_mps == pytest.approx(0.2, abs=0.05)  # velocity from consecutive TF samples
        scan = scan_rx.wait_for(lambda s: True, timeout_s=DEADLINE_S)
        assert (scan.mount_x_m, scan.mount_y_m) == pytest.approx((0.1, 0.05))  # from /tf_static
        rig.stop_commands(stream)

        # the planner's path and goal, perception's dynamic areas: back on the ROS side for RViz
        pub_path = rig.node.publisher(rig.keys.path, msg_type=m.Path)
        pub_goal = rig.node.publisher(rig.keys.goal, msg_type=m.Goal)
        pub_areas = rig.node.publisher(rig.keys.dynamic_areas, msg_type=m.DynamicAreas)
        pts = np.array([[2.0, 4.0], [3.0, 4.0], [3.0, 5.0]])
        pub_path.put(m.Path(stamp_s=1001.5, step=30, points_xy=pts, replanned=True, planning_ms=2.0))
        pub_goal.put(m.Goal(stamp_s=1001.5, step=30, has_goal=True, x_m=3.0, y_m=5.0, partition=2,
                            branch=np.array([0, 2], np.int64), reason="test", t_wait_s=0.0))
        pub_areas.put(_areas(30))
        path = rig.robot.wait_for_rviz("mada_path", lambda p: len(p.poses) == 3, timeout_s=DEADLINE_S)
        assert path is not None and path.frame_id == "map" and path.stamp_s == pytest.approx(1001.5)
        np.testing.assert_allclose(path.poses[:, :2], pts)
        np.testing.assert_allclose(path.poses[:, 2], [0.0, math.pi / 2, math.pi / 2], atol=1e-9)
        goal = rig.robot.wait_for_rviz("mada_goal", lambda g: True, timeout_s=DEADLINE_S)
        assert goal is not None and (goal[0].x_m, goal[0].y_m, goal[2]) == (3.0, 5.0, "map")
        markers = rig.robot.wait_for_rviz("mada_dynamic_areas", lambda a: len(a) == 3, timeout_s=DEADLINE_S)
        assert markers is not None
        assert markers[0].action == 3  # DELETEALL first: areas that vanished disappear
        square, triangle = markers[1], markers[2]
        assert (square.type, square.action, square.frame_id) == (4, 0, "map")  # LINE_STRIP, ADD
        np.testing.assert_allclose(square.points_xy, np.vstack([_areas(0).polygons[0], [[6.0, 1.0]]]))
        assert len(triangle.points_xy) == 4  # closed ring
        assert square.rgba[0] > 0.8 and square.rgba[1] < 0.2  # dense: red
        assert triangle.rgba[0] > 0.9 and 0.4 < triangle.rgba[1] < 0.8  # not dense: orange
        err = rig.terminate(proc)
        assert "laser mount (0.100, 0.050, 0.000) from /tf_static (base_link -> laser)" in err
        assert rig.robot.twists_copy()[-1].zero and rig.robot.twists_copy()[-1].frame_id == "base_link"
        assert rig.robot.collisions == 0


def test_a_stamped_robot_does_not_move_on_a_plain_twist(tmp_path):
    """The Jazzy robot of the issue: with the Humble default (plain Twist) it never moves."""
    with Rig(tmp_path, "t-bridge-plain", stamped=True, distro="jazzy") as rig:
        proc = rig.spawn_bridge("--distro", "jazzy", "--cmd-vel-type", "twist", "--map", str(rig.map_yaml))
        pose_rx = rig.node.latest(rig.keys.pose, m.Pose)
        stream = rig.command_stream(0.2, 0.0)
        assert pose_rx.wait_for(lambda p: p.step >= 40, timeout_s=DEADLINE_S) is not None  # 2 s of scans
        rig.stop_commands(stream)
        rig.terminate(proc)
        assert rig.robot.twists_copy() == [] and rig.robot.pose == START
