"""A planar TF tree: the robot pose and the laser mount from ROS 2 ``/tf`` and ``/tf_static``.

REP-105 names the frames of a mobile base: ``map -> odom`` (the localiser's correction, e.g.
slam_toolbox or AMCL), ``odom -> base_link`` (odometry, continuous) and static transforms such as
``base_link -> laser`` (the URDF, on ``/tf_static``). The paper's robot (Marchukov & Montano,
Sec. 8.5) is localised by AMCL; most ROS 2 localisers publish only the ``map -> odom``
transform, so the pose in the map frame is ``map_from_odom * odom_from_base``.

``TfTree`` keeps, per child frame, its parent and the last samples of ``parent_from_child``
(planar: x, y and the yaw of the quaternion), and answers ``lookup(target, source, stamp_s)``:
``target_from_source`` through the common ancestor, each dynamic edge taken at its sample nearest
to ``stamp_s`` (newest when None; no interpolation, as the bridge's odometry pairing). Static
edges have one sample and no time. Pure module: no zenoh, no ROS.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

from common.geometry import Pose2D, wrap_angle_rad

MAX_DEPTH = 64  # frames between a frame and the root; deeper means a cycle


def frame_name(name: str) -> str:
    """A frame id without the leading '/' of ROS 1 style names (tf2 ignores it as well)."""
    return name.strip().lstrip("/")


def inverse(p: Pose2D) -> Pose2D:
    """``b_from_a`` of ``a_from_b``."""
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return Pose2D(-(c * p.x_m + s * p.y_m), s * p.x_m - c * p.y_m, float(wrap_angle_rad(-p.yaw_rad)))


@dataclass(frozen=True)
class Transform2D:
    """``parent_from_child`` at ``stamp_s`` (one geometry_msgs/TransformStamped, made planar)."""

    parent: str  # header.frame_id
    child: str  # child_frame_id
    pose: Pose2D  # the child frame's origin and heading in the parent frame
    stamp_s: float  # header stamp, seconds


class _Edge:
    def __init__(self, parent: str, history: int) -> None:
        self.parent = parent
        self.stamps: deque[float] = deque(maxlen=history)
        self.poses: deque[Pose2D] = deque(maxlen=history)

    def add(self, stamp_s: float, pose: Pose2D) -> None:
        if self.stamps and stamp_s < self.stamps[-1]:  # out of order (or a restarted robot clock)
            self.stamps.clear()
            self.poses.clear()
        self.stamps.append(stamp_s)
        self.poses.append(pose)

    def at(self, stamp_s: float | None) -> Pose2D:
        if stamp_s is None or len(self.stamps) == 1:
            return self.poses[-1]
        i = bisect.bisect_left(self.stamps, stamp_s)
        if i <= 0:
            return self.poses[0]
        if i >= len(self.stamps):
            return self.poses[-1]
        before, after = self.stamps[i - 1], self.stamps[i]
        return self.poses[i] if after - stamp_s < stamp_s - before else self.poses[i - 1]


class TfTree:
    """Planar transforms of ``/tf`` (dynamic, ``history`` samples per edge) and ``/tf_static``."""

    def __init__(self, *, history: int = 200) -> None:
        self.history = history
        self._dynamic: dict[str, _Edge] = {}
        self._static: dict[str, _Edge] = {}

    def add(self, tf: Transform2D, *, static: bool = False) -> None:
        """One transform; a frame gets a new parent when a transform says so (tf2 does the same)."""
        parent, child = frame_name(tf.parent), frame_name(tf.child)
        if not parent or not child or parent == child:
            return
        edges, others = (self._static, self._dynamic) if static else (self._dynamic, self._static)
        others.pop(child, None)
        edge = edges.get(child)
        if edge is None or edge.parent != parent:
            edge = edges[child] = _Edge(parent, 1 if static else self.history)
        if static:
            edge.stamps.clear()
            edge.poses.clear()
        edge.add(float(tf.stamp_s), tf.pose)

    def _edge(self, child: str) -> _Edge | None:
        return self._dynamic.get(child) or self._static.get(child)

    def has(self, frame: str) -> bool:
        f = frame_name(frame)
        return self._edge(f) is not None or any(e.parent == f for e in (*self._dynamic.values(),
                                                                        *self._static.values()))

    def is_static_chain(self, target: str, source: str) -> bool:
        """True when every edge between the two frames is static (a fixed mount)."""
        chain = self._chain(frame_name(target), frame_name(source))
        return chain is not None and all(child in self._static for child in chain)

    def _ancestors(self, frame: str, stamp_s: float | None) -> dict[str, Pose2D]:
        """{ancestor: ancestor_from_frame} for the frame and every frame above it."""
        out = {frame: Pose2D(0.0, 0.0, 0.0)}
        acc = out[frame]
        for _ in range(MAX_DEPTH):
            edge = self._edge(frame)
            if edge is None:
                break
            acc = edge.at(stamp_s).compose(acc)
            frame = edge.parent
            if frame in out:
                break  # a cycle
            out[frame] = acc
        return out

    def _chain(self, target: str, source: str) -> list[str] | None:
        """Child frames of the edges between target and source (None when not connected)."""
        up_s = list(self._ancestors(source, None))
        up_t = list(self._ancestors(target, None))
        common = next((f for f in up_s if f in set(up_t)), None)
        if common is None:
            return None
        return up_s[: up_s.index(common)] + up_t[: up_t.index(common)]

    def lookup(self, target: str, source: str, stamp_s: float | None = None) -> Pose2D | None:
        """``target_from_source`` (the source frame's pose in the target frame), or None."""
        target, source = frame_name(target), frame_name(source)
        up_s = self._ancestors(source, stamp_s)
        up_t = self._ancestors(target, stamp_s)
        for frame, frame_from_source in up_s.items():
            if frame in up_t:
                return inverse(up_t[frame]).compose(frame_from_source)
        return None

    def newest_stamp(self, target: str, source: str) -> float | None:
        """The oldest of the newest stamps of the dynamic edges between the frames (None: none)."""
        chain = self._chain(frame_name(target), frame_name(source))
        if chain is None:
            return None
        stamps = [self._dynamic[c].stamps[-1] for c in chain if c in self._dynamic]
        return min(stamps) if stamps else None
