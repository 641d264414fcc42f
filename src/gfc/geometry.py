"""Rigid transforms with monogram names (DESIGN.md §3).

A pose is a 4x4 homogeneous numpy array. ``X_AB`` is the pose of frame B expressed in frame A:
``p_A = X_AB @ p_B``. Compose with ``X_AC = X_AB @ X_BC``; invert with :func:`inverse`.

Frames used across the project:
  W  world (the table top is the plane z = 0)
  B  an arm's base (``panda_link0``), Bl / Br for the left / right arm
  E  an end-effector (``panda_grasptarget``: z out of the hand, y along the finger travel)
  O  an object's frame, which is its centre of mass (see gfc.sim.objects)
  G  a grasp (the pose E takes when holding O): X_OG

The planner's node representation of a pose is a 9-vector
``[p / POS_SCALE (3), R[:, 0] (3), R[:, 1] (3)]``: the position normalised by one fixed workspace
scale (never by dataset statistics) and the first two columns of the rotation (continuous 6-D
form). :func:`vec9_to_pose` projects back to SO(3) by Gram-Schmidt. Both are batched over
leading dimensions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Fixed workspace scale (m) dividing positions in the 9-vector pose representation.
POS_SCALE: float = 0.5


def make(p: ArrayLike = (0.0, 0.0, 0.0), R: ArrayLike | None = None) -> Array:
    """A pose from a position (3,) and a rotation matrix (3, 3) (identity if ``None``)."""
    X = np.eye(4)
    X[:3, 3] = np.asarray(p, dtype=float)
    if R is not None:
        X[:3, :3] = np.asarray(R, dtype=float)
    return X


def compose(*Xs: ArrayLike) -> Array:
    """Product of poses, left to right: ``compose(X_AB, X_BC) = X_AC``."""
    out = np.eye(4)
    for X in Xs:
        out = out @ np.asarray(X, dtype=float)
    return out


def inverse(X: ArrayLike) -> Array:
    """Inverse of a pose (batched over leading dims): ``inverse(X_AB) = X_BA``."""
    X = np.asarray(X, dtype=float)
    R = X[..., :3, :3]
    p = X[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(X)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, p)
    out[..., 3, 3] = 1.0
    return out


def position(X: ArrayLike) -> Array:
    return np.asarray(X, dtype=float)[..., :3, 3].copy()


def rotation(X: ArrayLike) -> Array:
    return np.asarray(X, dtype=float)[..., :3, :3].copy()


# ----------------------------------------------------------------------------- rotations
def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix from a quaternion in pybullet's (x, y, z, w) order (batched)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: ArrayLike) -> Array:
    """Quaternion (x, y, z, w) with w >= 0 from a rotation matrix (single (3, 3))."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        w, x = 0.25 * s, (R[2, 1] - R[1, 2]) / s
        y, z = (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x = (R[2, 1] - R[1, 2]) / s, 0.25 * s
        y, z = (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s
        y, z = 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s
        y, z = (R[1, 2] + R[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rot_x(a: float) -> Array:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def rot_y(a: float) -> Array:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rot_z(a: float) -> Array:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=float)


def rpy_to_matrix(rpy: Sequence[float]) -> Array:
    """Fixed-axis roll-pitch-yaw (pybullet's Euler convention): R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def yaw_of(X: ArrayLike) -> float:
    """Heading of the x-axis of X projected onto the world xy-plane (rad)."""
    R = np.asarray(X, dtype=float)[:3, :3]
    return float(np.arctan2(R[1, 0], R[0, 0]))


def rotation_angle(R_a: ArrayLike, R_b: ArrayLike) -> float:
    """Geodesic angle (rad) between two rotations."""
    R = np.asarray(R_a, dtype=float).T @ np.asarray(R_b, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.arccos(c))


def slerp_matrix(R0: ArrayLike, R1: ArrayLike, t: float) -> Array:
    """Geodesic interpolation between two rotations (t in [0, 1])."""
    R0 = np.asarray(R0, dtype=float)
    R1 = np.asarray(R1, dtype=float)
    R = R0.T @ R1
    angle = rotation_angle(np.eye(3), R)
    if angle < 1e-9:
        return R0.copy()
    if angle > np.pi - 1e-6:  # axis from the symmetric part
        w, v = np.linalg.eigh((R + R.T) / 2)
        axis = v[:, np.argmax(w)]
    else:
        axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        axis /= 2 * np.sin(angle)
    a = angle * t
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return R0 @ (np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K)


def interpolate(X0: ArrayLike, X1: ArrayLike, t: float) -> Array:
    """Straight line in position, geodesic in rotation."""
    X0 = np.asarray(X0, dtype=float)
    X1 = np.asarray(X1, dtype=float)
    return make((1 - t) * X0[:3, 3] + t * X1[:3, 3], slerp_matrix(X0[:3, :3], X1[:3, :3], t))


def pose_distance(X_a: ArrayLike, X_b: ArrayLike) -> tuple[float, float]:
    """(position distance in m, rotation angle in rad) between two poses."""
    X_a = np.asarray(X_a, dtype=float)
    X_b = np.asarray(X_b, dtype=float)
    return (float(np.linalg.norm(X_a[:3, 3] - X_b[:3, 3])),
            rotation_angle(X_a[:3, :3], X_b[:3, :3]))


# ----------------------------------------------------------------------------- pybullet
def from_pybullet(pos: Sequence[float], quat: Sequence[float]) -> Array:
    """A pose from pybullet's (position, quaternion xyzw)."""
    return make(pos, quat_to_matrix(quat))


def to_pybullet(X: ArrayLike) -> tuple[list[float], list[float]]:
    """(position, quaternion xyzw) lists for pybullet calls."""
    X = np.asarray(X, dtype=float)
    return X[:3, 3].tolist(), matrix_to_quat(X[:3, :3]).tolist()


# ----------------------------------------------------------------------------- 9-vector
def grasp_frame(p: ArrayLike, approach: ArrayLike, closing: ArrayLike) -> Array:
    """A gripper pose at ``p`` whose z axis is ``approach`` and whose y axis (the fingers'
    closing axis) is ``closing`` made orthogonal to it (Gram–Schmidt); x = y × z."""
    z = np.asarray(approach, dtype=float)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=float)
    y = y - (y @ z) * z
    y = y / np.linalg.norm(y)
    return make(p, np.stack([np.cross(y, z), y, z], axis=1))


def pose_to_vec9(X: ArrayLike) -> Array:
    """(..., 4, 4) pose -> (..., 9) ``[p / POS_SCALE, R[:, 0], R[:, 1]]``."""
    X = np.asarray(X, dtype=float)
    return np.concatenate([X[..., :3, 3] / POS_SCALE, X[..., :3, 0], X[..., :3, 1]], axis=-1)


def vec9_to_pose(v: ArrayLike) -> Array:
    """(..., 9) -> (..., 4, 4), projecting the two columns onto SO(3) by Gram-Schmidt."""
    v = np.asarray(v, dtype=float)
    a = v[..., 3:6]
    b = v[..., 6:9]
    e1 = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b - np.sum(e1 * b, axis=-1, keepdims=True) * e1
    e2 = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    e3 = np.cross(e1, e2)
    X = np.zeros(v.shape[:-1] + (4, 4))
    X[..., :3, 0] = e1
    X[..., :3, 1] = e2
    X[..., :3, 2] = e3
    X[..., :3, 3] = v[..., 0:3] * POS_SCALE
    X[..., 3, 3] = 1.0
    return X


def boxes_overlap(X_WA: ArrayLike, half_A: ArrayLike, X_WB: ArrayLike, half_B: ArrayLike,
                  margin: float = 0.0) -> bool:
    """Whether two oriented boxes overlap (separating-axis test over the 15 candidate axes).

    ``X_WA`` is the pose of box A's centre frame, ``half_A`` its half extents along that frame's
    axes; likewise B. ``margin`` grows both boxes by that much on every side.
    """
    RA, RB = rotation(X_WA), rotation(X_WB)
    hA = np.asarray(half_A, dtype=float) + margin
    hB = np.asarray(half_B, dtype=float) + margin
    d = position(X_WB) - position(X_WA)
    axes = [RA[:, i] for i in range(3)] + [RB[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(RA[:, i], RB[:, j])
            if np.linalg.norm(c) > 1e-9:
                axes.append(c / np.linalg.norm(c))
    for u in axes:
        rA = float(np.sum(hA * np.abs(RA.T @ u)))
        rB = float(np.sum(hB * np.abs(RB.T @ u)))
        if abs(float(d @ u)) > rA + rB:
            return False
    return True


def spheres_covering_box(X: Array, extents: ArrayLike, cell: float = 0.02
                         ) -> list[tuple[Array, float]]:
    """Spheres (centre, radius) that cover a box of full ``extents`` at pose X: the box cut
    into a grid of cells at least ``cell`` (or its thinnest side) wide, one circumscribing
    sphere per cell."""
    e = np.asarray(extents, dtype=float)
    side = max(float(e.min()), cell)
    n = np.maximum(1, np.ceil(e / side - 1e-9)).astype(int)
    step = e / n
    r = float(np.linalg.norm(step) / 2)
    return [(X[:3, :3] @ (-e / 2 + step * (np.asarray(i) + 0.5)) + X[:3, 3], r)
            for i in np.ndindex(*n)]
