"""odom, tf and joint_states as rosbags' message objects, from plain figures:
what the bridge publishes and what a rosbag2 recording holds."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

# Pose and twist components the estimator does not measure (z, roll, pitch;
# a planar robot's) carry this variance: "unknown" to a ROS consumer.
UNMEASURED_VARIANCE = 1e6
# A differential drive cannot move sideways: its lateral speed is known.
LATERAL_SPEED_VARIANCE = 1e-9


def quaternion_z(theta_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``theta_rad`` about z."""
    return 0.0, 0.0, math.sin(0.5 * theta_rad), math.cos(0.5 * theta_rad)


def yaw_of(q: Any) -> float:
    """The rotation about z of a geometry_msgs Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def header(types: Any, stamp_s: float, frame: str) -> Any:
    sec = math.floor(stamp_s)
    return types.msg("std_msgs/msg/Header",
                     stamp=types.msg("builtin_interfaces/msg/Time", sec=int(sec),
                                     nanosec=min(int((stamp_s - sec) * 1e9), 999_999_999)),
                     frame_id=frame)


def odometry(types: Any, r: Any, stamp_s: float, x_m: float, y_m: float, theta_rad: float,
             v_mps: float, w_radps: float, sigma_m: float | None) -> Any:
    """nav_msgs/msg/Odometry; ``r`` the [ros2] section (frames, sigmas)."""
    pc = np.zeros(36)
    pc[0] = pc[7] = UNMEASURED_VARIANCE if sigma_m is None else float(sigma_m) ** 2
    pc[14] = pc[21] = pc[28] = UNMEASURED_VARIANCE
    pc[35] = r.yaw_sigma_rad ** 2
    tc = np.zeros(36)
    tc[0] = r.speed_sigma_mps ** 2
    tc[7] = LATERAL_SPEED_VARIANCE
    tc[14] = tc[21] = tc[28] = UNMEASURED_VARIANCE
    tc[35] = r.yaw_rate_sigma_radps ** 2
    V3 = "geometry_msgs/msg/Vector3"
    qx, qy, qz, qw = quaternion_z(theta_rad)
    T = types
    return T.msg(
        "nav_msgs/msg/Odometry", header=header(T, stamp_s, r.odom_frame_id),
        child_frame_id=r.base_frame_id,
        pose=T.msg("geometry_msgs/msg/PoseWithCovariance", covariance=pc, pose=T.msg(
            "geometry_msgs/msg/Pose",
            orientation=T.msg("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
            position=T.msg("geometry_msgs/msg/Point", x=float(x_m), y=float(y_m), z=0.0))),
        twist=T.msg("geometry_msgs/msg/TwistWithCovariance", covariance=tc, twist=T.msg(
            "geometry_msgs/msg/Twist", linear=T.msg(V3, x=float(v_mps), y=0.0, z=0.0),
            angular=T.msg(V3, x=0.0, y=0.0, z=float(w_radps)))))


def odom_tf(types: Any, r: Any, stamp_s: float, x_m: float, y_m: float,
            theta_rad: float) -> Any:
    """tf2_msgs/msg/TFMessage with odom -> base_link."""
    T = types
    qx, qy, qz, qw = quaternion_z(theta_rad)
    return T.msg("tf2_msgs/msg/TFMessage", transforms=[T.msg(
        "geometry_msgs/msg/TransformStamped", header=header(T, stamp_s, r.odom_frame_id),
        child_frame_id=r.base_frame_id, transform=T.msg(
            "geometry_msgs/msg/Transform",
            rotation=T.msg("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw),
            translation=T.msg("geometry_msgs/msg/Vector3", x=float(x_m), y=float(y_m),
                              z=0.0)))])


def joint_state(types: Any, r: Any, stamp_s: float, angle_rad: Sequence[float],
                speed_radps: Sequence[float], torque_nm: Sequence[float]) -> Any:
    """sensor_msgs/msg/JointState of the two wheels (left, right)."""
    return types.msg("sensor_msgs/msg/JointState", header=header(types, stamp_s, ""),
                     name=[r.left_wheel_joint, r.right_wheel_joint],
                     position=np.array(angle_rad, dtype=float),
                     velocity=np.array(speed_radps, dtype=float),
                     effort=np.array(torque_nm, dtype=float))


__all__ = ["LATERAL_SPEED_VARIANCE", "UNMEASURED_VARIANCE", "header", "joint_state",
           "odom_tf", "odometry", "quaternion_z", "yaw_of"]
