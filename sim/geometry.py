"""Small rotation helpers (numpy, wxyz quaternions as MuJoCo uses) kept off the hot path's allocations."""

from __future__ import annotations

import math

import numpy as np


def quat_to_rotvec(quat: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit wxyz quaternion."""
    w, xyz = float(quat[0]), np.asarray(quat[1:4], dtype=np.float64)
    if w < 0.0:  # pick the representative with angle <= pi
        w, xyz = -w, -xyz
    s = math.sqrt(xyz @ xyz)
    if s < 1e-12:
        return 2.0 * xyz  # small-angle limit
    return xyz * (2.0 * np.arctan2(s, w) / s)


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """Unit wxyz quaternion of a rotation vector."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = math.sqrt(rotvec @ rotvec)
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * rotvec)])
    half = 0.5 * angle
    return np.concatenate([[np.cos(half)], rotvec * (np.sin(half) / angle)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) of the rotation taking ``a`` to ``b``."""
    dot = min(1.0, abs(float(np.dot(a, b))))
    return 2.0 * float(np.arccos(dot))


def slerp(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    dot = float(np.dot(a, b))
    if dot < 0.0:  # shortest path
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + t * (b - a)
        return out / np.linalg.norm(out)
    theta = np.arccos(dot)
    return (np.sin((1.0 - t) * theta) * a + np.sin(t * theta) * b) / np.sin(theta)


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(0.5 * yaw), 0.0, 0.0, np.sin(0.5 * yaw)])


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def wrap_angle(angle: float) -> float:
    return float((angle + np.pi) % (2.0 * np.pi) - np.pi)


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> str:
    """MJCF ``xyaxes`` for a camera at ``pos`` looking at ``target`` with world +z up in the image."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return " ".join(f"{v:.4f}" for v in (*right, *up))


def box_yaw(quat: np.ndarray) -> float:
    """Yaw of a box's face normal in the table plane, whatever face it rests on.

    The axis closest to vertical is skipped; the next one's projection gives the yaw (defined
    modulo pi/2 for a cube).
    """
    mat = quat_to_mat(quat)
    vertical = int(np.argmax(np.abs(mat[2, :])))
    axis = mat[:, (vertical + 1) % 3]
    return float(np.arctan2(axis[1], axis[0]))


def nearest_equivalent(yaw: float, reference: float, period: float) -> float:
    """The yaw equivalent to ``yaw`` modulo ``period`` that is closest to ``reference``."""
    k = np.round((reference - yaw) / period)
    return float(yaw + k * period)
