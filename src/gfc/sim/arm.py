"""Franka Panda constants, and inverse kinematics on a kinematic copy (DESIGN.md §6).

IK runs on an arm in a separate DIRECT client (the planning scene), never in the live world:
resetting joints in the physics world disturbs contacts. The recipe that solves ~100% of
reachable poses: ``jointDamping`` 0.01 on every movable joint, 200 iterations, clip to the joint
limits, a few refine calls from the last answer, then random restarts. Not the null-space
variant (it ignores the damping) and never ``solver=IK_SDLS`` (segfaults).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb

from gfc import geometry as gm
from gfc.geometry import Array

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS: tuple[int, int] = (9, 10)
MOVABLE_JOINTS: tuple[int, ...] = ARM_JOINTS + FINGER_JOINTS
HAND_LINK = 8
EE_LINK = 11  # panda_grasptarget: z out of the hand, fingers travel along y
GRIPPER_LINKS: frozenset[int] = frozenset({8, 9, 10})
Q_LOW = np.array([-2.9671, -1.8326, -2.9671, -3.1416, -2.9671, -0.0873, -2.9671])
Q_HIGH = np.array([2.9671, 1.8326, 2.9671, 0.0, 2.9671, 3.8223, 2.9671])
#: a little inside the limits, so that clipped solutions stay strictly feasible
Q_MARGIN = 0.01
HOME_Q = np.array([0.0, -0.7, 0.0, -2.4, 0.0, 1.7, 0.785])
FINGER_OPEN = 0.04
MAX_TORQUE = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
MAX_VEL = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])

IK_POS_TOL = 1e-3
IK_ROT_TOL = 1e-2
#: random restarts after the seeds. Of the poses that 12 restarts declared unreachable in
#: Pour Cup and Hammer Place executions, half (10 of 17, low grasps close to the base) were
#: solved with more: up to 140 restarts were needed. Only a failing pose pays for them (100
#: restarts of a truly unreachable pose: about 0.4 s)
IK_RESTARTS = 100


@dataclass
class IKStats:
    calls: int = 0
    solved: int = 0
    seconds: float = 0.0


class KinematicArm:
    """An arm body in a kinematic (never stepped) pybullet client."""

    def __init__(self, client: int, body: int, X_WB: Array) -> None:
        self.client = client
        self.body = body
        self.X_WB = np.asarray(X_WB, dtype=float)
        self.X_BW = gm.inverse(self.X_WB)
        self.stats = IKStats()
        #: each finger's opening (m) that collision queries model: the live gripper's, as
        #: last synced (open until then)
        self.fingers = FINGER_OPEN

    def set_q(self, q: Array, fingers: float | None = None) -> None:
        """Joints at q; fingers at ``fingers`` (each, m), else at the synced opening."""
        w = self.fingers if fingers is None else fingers
        for j, v in zip(ARM_JOINTS, q, strict=True):
            pb.resetJointState(self.body, j, float(v), physicsClientId=self.client)
        for j in FINGER_JOINTS:
            pb.resetJointState(self.body, j, w, physicsClientId=self.client)

    def ee_pose(self) -> Array:
        """X_WE at the current joint state."""
        ls = pb.getLinkState(self.body, EE_LINK, computeForwardKinematics=True,
                             physicsClientId=self.client)
        return gm.from_pybullet(ls[4], ls[5])

    def fk(self, q: Array) -> Array:
        """X_WE at joint configuration q (leaves the copy at q)."""
        self.set_q(q)
        return self.ee_pose()

    def _solve_from(self, q0: Array, pos: list[float], quat: list[float], refine: int) -> Array:
        self.set_q(q0)
        q = q0
        for _ in range(1 + refine):
            sol = pb.calculateInverseKinematics(
                self.body, EE_LINK, pos, quat, jointDamping=[0.01] * len(MOVABLE_JOINTS),
                maxNumIterations=200, residualThreshold=1e-6, physicsClientId=self.client)
            q = np.clip(np.asarray(sol[:7]), Q_LOW + Q_MARGIN, Q_HIGH - Q_MARGIN)
            self.set_q(q)
        return q

    def ik(self, X_WE: Array, q_seed: Array | None = None, rng: np.random.Generator | None = None,
           restarts: int = IK_RESTARTS, refine: int = 3, accept: object = None,
           use_home: bool = True) -> Array | None:
        """Joint angles reaching X_WE within 1 mm / 0.01 rad, or None.

        Tries the seed first (continuity), then random restarts. ``accept(q) -> bool`` (e.g. a
        collision check) filters solutions: a rejected solution counts as a failed try.
        """
        import time

        t0 = time.perf_counter()
        self.stats.calls += 1
        rng = rng if rng is not None else np.random.default_rng(0)
        pos, quat = gm.to_pybullet(X_WE)
        seeds = [np.asarray(q_seed, dtype=float)] if q_seed is not None else []
        if use_home or not seeds:
            seeds.append(HOME_Q)
        try:
            for k in range(len(seeds) + restarts):
                q0 = seeds[k] if k < len(seeds) else rng.uniform(Q_LOW, Q_HIGH)
                q = self._solve_from(q0, pos, quat, refine)
                X = self.ee_pose()
                dp, dr = gm.pose_distance(X, X_WE)
                if dp < IK_POS_TOL and dr < IK_ROT_TOL:
                    if accept is None or accept(q):  # type: ignore[operator]
                        self.stats.solved += 1
                        return q
            return None
        finally:
            self.stats.seconds += time.perf_counter() - t0
