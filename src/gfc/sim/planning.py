"""The planning scene: a kinematic copy of the world in its own DIRECT client.

It holds the table, both arms and every object. It is never stepped. Before a query it is synced
from the live world (object poses, arm joints); held objects ride on their gripper through the
grasp transform X_EO. It answers IK (:class:`gfc.sim.arm.KinematicArm`) and collision queries;
the live physics world is never teleported for a query.

A configuration is *in collision* when any moving body (the acting arm(s), what they hold)
penetrates anything else by more than ``PENETRATION_TOL`` or comes closer than ``margin``.
Allowed contacts: a gripper with the object it holds, an arm's base with the table, the
listed ``allow`` pairs (e.g. the support an object is being placed onto).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb
import pybullet_data

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.arm import FINGER_OPEN, GRIPPER_LINKS, PANDA_URDF, KinematicArm
from gfc.sim.objects import KINDS, create_body
from gfc.sim.scene import TABLE_THICKNESS, TABLE_X, TABLE_Y, SceneSpec

PENETRATION_TOL = 5e-4


@dataclass
class CollisionStats:
    calls: int = 0
    seconds: float = 0.0


@dataclass
class Contact:
    a: str
    b: str
    distance: float


@dataclass
class Carry:
    """An object riding on an arm's end-effector: X_WO = X_WE @ X_EO."""

    obj: str
    X_EO: Array


@dataclass
class Query:
    """Which bodies move, what they carry, which pairs may touch."""

    arms: tuple[str, ...]
    carry: dict[str, Carry] = field(default_factory=dict)
    allow: frozenset[frozenset[str]] = frozenset()
    margin: float = 0.0


def create_table(client: int) -> int:
    hx = (TABLE_X[1] - TABLE_X[0]) / 2
    hy = (TABLE_Y[1] - TABLE_Y[0]) / 2
    h = [hx, hy, TABLE_THICKNESS / 2]
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=h, physicsClientId=client)
    vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=h, rgbaColor=[0.82, 0.72, 0.58, 1],
                               physicsClientId=client)
    centre = [(TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_Y[0] + TABLE_Y[1]) / 2,
              -TABLE_THICKNESS / 2]
    body = pb.createMultiBody(0.0, col, vis, centre, physicsClientId=client)
    pb.changeDynamics(body, -1, lateralFriction=0.6, physicsClientId=client)
    return body


def load_panda(client: int, X_WB: Array, self_collision: bool) -> int:
    pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    pos, quat = gm.to_pybullet(X_WB)
    flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT \
        if self_collision else 0
    body = pb.loadURDF(PANDA_URDF, pos, quat, useFixedBase=True, flags=flags,
                       physicsClientId=client)
    if self_collision:  # link7 and the hand always overlap in the meshes
        pb.setCollisionFilterPair(body, body, 6, 8, 0, physicsClientId=client)
        pb.setCollisionFilterPair(body, body, 9, 10, 0, physicsClientId=client)
    return body


class PlanningScene:
    def __init__(self, scene: SceneSpec) -> None:
        self.client = pb.connect(pb.DIRECT)
        self.table = create_table(self.client)
        self.arms: dict[str, KinematicArm] = {}
        self.names: dict[int, str] = {self.table: "table"}
        for arm, X_WB in scene.arm_bases.items():
            body = load_panda(self.client, X_WB, self_collision=True)
            self.arms[arm] = KinematicArm(self.client, body, X_WB)
            self.names[body] = arm
        self.objects: dict[str, int] = {}
        for o in scene.objects:
            # movable objects get their mass: Bullet reports no contacts between two static
            # bodies, and a carried object must collide with everything (never stepped)
            body = create_body(self.client, KINDS[o.kind], o.X_WO, static=o.static,
                               collision_only=True)
            self.objects[o.name] = body
            self.names[body] = o.name
        self.stats = CollisionStats()

    def close(self) -> None:
        try:
            pb.disconnect(self.client)
        except pb.error:
            pass

    # ------------------------------------------------------------------ state
    def set_object_pose(self, name: str, X_WO: Array) -> None:
        pos, quat = gm.to_pybullet(X_WO)
        pb.resetBasePositionAndOrientation(self.objects[name], pos, quat,
                                           physicsClientId=self.client)

    def sync(self, arm_qs: dict[str, Array], object_poses: dict[str, Array],
             fingers: dict[str, float] | None = None) -> None:
        """Arm joints, finger openings (each finger, m; open where not given) and object poses
        from the live world. Collision queries then model each gripper at its synced opening:
        a hand closed on what it holds is checked closed."""
        for arm, q in arm_qs.items():
            self.arms[arm].fingers = (fingers or {}).get(arm, FINGER_OPEN)
            self.arms[arm].set_q(q)
        for name, X in object_poses.items():
            self.set_object_pose(name, X)

    # ------------------------------------------------------------------ collision
    def set_config(self, arm_qs: dict[str, Array], query: Query) -> None:
        for arm, q in arm_qs.items():
            self.arms[arm].set_q(q)
        for arm, c in query.carry.items():
            if arm in arm_qs:
                self.set_object_pose(c.obj, self.arms[arm].ee_pose() @ c.X_EO)

    def contacts(self, arm_qs: dict[str, Array], query: Query) -> list[Contact]:
        """Forbidden contacts at a configuration of the moving arms."""
        t0 = time.perf_counter()
        self.stats.calls += 1
        try:
            self.set_config(arm_qs, query)
            pb.performCollisionDetection(physicsClientId=self.client)
            moving = [self.arms[a].body for a in query.arms]
            moving += [self.objects[c.obj] for c in query.carry.values()]
            moving_set = set(moving)
            # each carried object and the arms that hold it (both, in a two-handed carry)
            carried: dict[int, set[int]] = {}
            for a, c in query.carry.items():
                carried.setdefault(self.objects[c.obj], set()).add(self.arms[a].body)
            out: list[Contact] = []
            seen: set[tuple[int, int, int, int]] = set()
            for body in moving:
                if query.margin > 0:
                    pts: list = []
                    for other in self.names:
                        if other != body:
                            pts.extend(pb.getClosestPoints(body, other, query.margin,
                                                           physicsClientId=self.client))
                    pts.extend(pb.getContactPoints(body, body, physicsClientId=self.client))
                else:
                    pts = list(pb.getContactPoints(bodyA=body, physicsClientId=self.client))
                for cp in pts:
                    a, b, la, lb, d = cp[1], cp[2], cp[3], cp[4], cp[8]
                    if d > -PENETRATION_TOL and not (query.margin > 0 and d < query.margin):
                        continue
                    key = (min(a, b), max(a, b), la if a < b else lb, lb if a < b else la)
                    if key in seen:
                        continue
                    seen.add(key)
                    if self._allowed(a, la, b, lb, carried, query):
                        continue
                    if a in moving_set and b in moving_set and a == b and a in carried:
                        continue
                    out.append(Contact(self._label(a, la), self._label(b, lb), d))
            return out
        finally:
            self.stats.seconds += time.perf_counter() - t0

    def _label(self, body: int, link: int) -> str:
        name = self.names.get(body, str(body))
        return f"{name}:{link}" if name in self.arms else name

    def _allowed(self, a: int, la: int, b: int, lb: int, carried: dict[int, set[int]],
                 query: Query) -> bool:
        for x, lx, y, ly in ((a, la, b, lb), (b, lb, a, la)):
            # a gripper touching what it holds
            if x in carried and y in carried[x] and ly in GRIPPER_LINKS:
                return True
            # an arm's base on the table
            if y == self.table and self.names.get(x) in self.arms and lx in (-1, 0):
                return True
        na, nb = self.names.get(a, ""), self.names.get(b, "")
        for pair in query.allow:
            if {na, nb} == set(pair) or (len(pair) == 1 and (na in pair or nb in pair)):
                return True
        return False

    def free(self, arm_qs: dict[str, Array], query: Query) -> bool:
        return not self.contacts(arm_qs, query)

    def ee_pose(self, arm: str, q: Array) -> Array:
        return self.arms[arm].fk(q)


def allow(*pairs: tuple[str, str] | str) -> frozenset[frozenset[str]]:
    """``allow(("hammer", "box"), "lid")``: pairs that may touch; a lone name may touch all."""
    return frozenset(frozenset([p]) if isinstance(p, str) else frozenset(p) for p in pairs)


def q_distance(q0: Array, q1: Array) -> float:
    return float(np.linalg.norm(np.asarray(q1) - np.asarray(q0)))
