"""The objects of the paper's tasks, built from primitive shapes.

Every object kind is a list of :class:`Part` (box / cylinder / sphere) given in a *design* frame.
The object's frame O is its centre of mass with the design frame's axes: parts are shifted so
that the composite COM is at the origin, and the body is created with a zero inertial offset. So
``getBasePositionAndOrientation`` (a COM frame, DESIGN.md §6) is exactly X_WO, with no hidden
offset. Static kinds (boxes, rack) use the same convention with their nominal part masses.

Named points an executor or predicate needs (the hammer's striking face, the nail's tip, a mug's
opening) are stored in O as ``features``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as pb

from gfc import geometry as gm
from gfc.geometry import Array

WALL = 0.01  # box wall thickness (m)


@dataclass(frozen=True)
class Part:
    """A primitive in an object's design frame. ``size``: box full extents (x, y, z);
    cylinder (radius, length along local z); sphere (radius,)."""

    shape: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    mass: float
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""
    #: for a segment of a ring wall, the ring's centre (design frame; its axis along z): a
    #: grasp on the part closes along the ring's radius through the grasp. Closed along the
    #: ring's tangent, the fingers met the wall outside it at glancing angles (Pour Cup, 20
    #: trials: 17 of 21 such mug grasps slipped, none held). The mugs' walls only: with the
    #: pot's too, Pot Reorientation fell from 96% to 91% (any of the top 5, 100 trials), its
    #: two radial hands meeting over the pot (43 of 500 picks)
    ring_centre: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class ObjectKind:
    name: str
    parts: tuple[Part, ...]
    color: tuple[float, float, float, float]
    static: bool = False
    friction: float = 1.0
    #: the fraction of the joint speed limits an arm carrying this object moves at; None: the
    #: world's ``HOLDING_VEL_FRACTION``
    carry_speed: float | None = None
    #: a direction in O, through the centre of mass, about which a turn of the object changes
    #: nothing a skill or predicate reads (the nail: its tip and top lie on its shaft's axis).
    #: The grip check measures how far the object turned in the fingers by this axis's tilt,
    #: not by the whole rotation: of four Hammer Nail nails that "slipped" on the carry to the
    #: brick (turned 0.27-0.44 rad), one had turned about its shaft alone (its axis 0.016 rad
    #: off, of 0.33) and one mostly (0.20 of 0.39); the other two had tilted 0.26 and 0.36
    symmetry_axis: tuple[float, float, float] | None = None
    #: the turns (rad) about O's z axis that map the object onto itself (its parts centred on
    #: that axis and symmetric under them), the identity left out: a Pick may close on a
    #: grasp so turned, a Place set it down so turned, a Move carry it so turned (a kind
    #: without a symmetry_axis), where the planned one has no collision-free IK solution
    #: (gfc.skills.pick.grasp_solution, gfc.skills.place.place_pose,
    #: gfc.skills.motion.spun_plans)
    turns: tuple[float, ...] = ()
    #: named points (design frame) and directions (unit vectors in O)
    points: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    dirs: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def mass(self) -> float:
        return float(sum(p.mass for p in self.parts))

    @property
    def com(self) -> Array:
        """Design-frame centre of mass."""
        m = np.array([p.mass for p in self.parts])
        pos = np.array([p.pos for p in self.parts])
        if m.sum() <= 0:
            return pos.mean(axis=0)
        return (m[:, None] * pos).sum(axis=0) / m.sum()

    def part_pose_O(self, part: Part) -> Array:
        """Pose of a part in the object (COM) frame."""
        return gm.make(np.asarray(part.pos) - self.com, gm.rpy_to_matrix(part.rpy))

    def ring_centre_O(self, part: Part) -> Array | None:
        """The centre of the ring wall ``part`` belongs to, in O (None if it is no segment)."""
        if part.ring_centre is None:
            return None
        return np.asarray(part.ring_centre) - self.com

    def point_O(self, name: str) -> Array:
        return np.asarray(self.points[name]) - self.com

    def clearance_spheres_O(self, cell: float = 0.03) -> list[tuple[Array, float]]:
        """Spheres (centre in O, radius) covering every part's box (gfc.geometry.
        spheres_covering_box; a mug: some 50 spheres of 1.5-2.5 cm)."""
        out = []
        for part in self.parts:
            if part.shape == "box":
                e = np.asarray(part.size, dtype=float)
            elif part.shape == "cylinder":
                e = np.array([2 * part.size[0], 2 * part.size[0], part.size[1]])
            else:
                e = np.full(3, 2 * part.size[0])
            out += gm.spheres_covering_box(self.part_pose_O(part), e, cell)
        return out

    def aabb_O(self) -> tuple[Array, Array]:
        """Axis-aligned bounds of the parts in O (approximate for rotated parts)."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for p in self.parts:
            X = self.part_pose_O(p)
            if p.shape == "box":
                h = np.asarray(p.size) / 2
            elif p.shape == "cylinder":
                h = np.array([p.size[0], p.size[0], p.size[1] / 2])
            else:
                h = np.full(3, p.size[0])
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                for sz in (-1, 1)]) * h
            c = corners @ X[:3, :3].T + X[:3, 3]
            lo, hi = np.minimum(lo, c.min(0)), np.maximum(hi, c.max(0))
        return lo, hi

    @property
    def bottom(self) -> float:
        """Height of O above the support plane when the object stands in its design pose."""
        return float(-self.aabb_O()[0][2])


def _inertia(kind: ObjectKind) -> list[float]:
    """Diagonal of the composite inertia about the COM (off-diagonal terms dropped)."""
    inertia = np.zeros((3, 3))
    for p in kind.parts:
        if p.mass <= 0:
            continue
        if p.shape == "box":
            a, b, c = p.size
            Ic = p.mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        elif p.shape == "cylinder":
            r, h = p.size
            ixx = p.mass * (3 * r * r + h * h) / 12
            Ic = np.diag([ixx, ixx, p.mass * r * r / 2])
        else:
            Ic = np.eye(3) * 0.4 * p.mass * p.size[0] ** 2
        X = kind.part_pose_O(p)
        R, d = X[:3, :3], X[:3, 3]
        inertia += R @ Ic @ R.T + p.mass * (d @ d * np.eye(3) - np.outer(d, d))
    return np.maximum(np.diag(inertia), 1e-6).tolist()


def _ring(radius: float, height: float, z0: float, n: int, thick: float, mass: float,
          name: str, radial_grasp: bool = True) -> list[Part]:
    """n box segments approximating a cylindrical wall from z0 to z0 + height."""
    seg = 2 * radius * np.tan(np.pi / n) + 0.002
    return [Part("box", (thick, seg, height),
                 (radius * np.cos(a), radius * np.sin(a), z0 + height / 2), mass / n,
                 (0.0, 0.0, float(a)), f"{name}{i}",
                 ring_centre=(0.0, 0.0, z0 + height / 2) if radial_grasp else None)
            for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False))]


def _open_box(inner_x: float, inner_y: float, height: float, mass: float = 1.0) -> list[Part]:
    ox, oy = inner_x + 2 * WALL, inner_y + 2 * WALL
    m = mass / 5
    return [
        Part("box", (ox, oy, WALL), (0, 0, WALL / 2), m, name="floor"),
        Part("box", (WALL, oy, height), ((ox - WALL) / 2, 0, height / 2), m, name="wall+x"),
        Part("box", (WALL, oy, height), (-(ox - WALL) / 2, 0, height / 2), m, name="wall-x"),
        Part("box", (inner_x, WALL, height), (0, (oy - WALL) / 2, height / 2), m, name="wall+y"),
        Part("box", (inner_x, WALL, height), (0, -(oy - WALL) / 2, height / 2), m,
             name="wall-y"),
    ]


BOX_HEIGHT = 0.06
HAMMER_BOX_INNER = (0.36, 0.20)
SMALL_BOX_INNER = (0.14, 0.14)
MUG_RADIUS = 0.045
MUG_HEIGHT = 0.09
POT_RADIUS = 0.09
POT_HEIGHT = 0.10


def _kinds() -> dict[str, ObjectKind]:
    k: dict[str, ObjectKind] = {}
    k["cube"] = ObjectKind("cube", (Part("box", (0.045, 0.045, 0.045), (0, 0, 0.0225), 0.1),),
                           (0.85, 0.15, 0.15, 1), turns=(np.pi, np.pi / 2, -np.pi / 2))
    # lid: a plate that covers the hammer box, with a bar handle on top (grasped across x)
    lx, ly = HAMMER_BOX_INNER[0] + 2 * WALL + 0.02, HAMMER_BOX_INNER[1] + 2 * WALL + 0.02
    k["lid"] = ObjectKind("lid", (
        Part("box", (lx, ly, 0.012), (0, 0, 0.006), 0.25, name="plate"),
        Part("box", (0.03, 0.12, 0.03), (0, 0, 0.012 + 0.015), 0.05, name="knob"),
    ), (0.55, 0.4, 0.25, 1), turns=(np.pi,))
    # hammer (a mallet): handle along +x, head along y at the +x end, heavier head
    k["hammer"] = ObjectKind("hammer", (
        Part("box", (0.24, 0.024, 0.03), (0, 0, 0.015), 0.12, name="handle"),
        Part("box", (0.05, 0.11, 0.03), (0.145, 0, 0.015), 0.30, name="head"),
    ), (0.35, 0.25, 0.15, 1),
        points={"face": (0.145, -0.055, 0.015), "handle_end": (-0.12, 0, 0.015)},
        dirs={"face": (0.0, -1.0, 0.0)})
    # nail / stake: square shaft with a flat head, standing on its tip
    k["nail"] = ObjectKind("nail", (
        Part("box", (0.02, 0.02, 0.12), (0, 0, 0.06), 0.05, name="shaft"),
        Part("box", (0.04, 0.04, 0.012), (0, 0, 0.126), 0.02, name="head"),
    ), (0.7, 0.7, 0.75, 1), points={"tip": (0, 0, 0.0), "top": (0, 0, 0.132)},
        symmetry_axis=(0.0, 0.0, 1.0), turns=(np.pi, np.pi / 2, -np.pi / 2))
    k["brick"] = ObjectKind("brick", (Part("box", (0.2, 0.1, 0.06), (0, 0, 0.03), 2.0),),
                            (0.7, 0.25, 0.15, 1), points={"top": (0, 0, 0.06)})
    k["hammer_box"] = ObjectKind("hammer_box", tuple(_open_box(*HAMMER_BOX_INNER, BOX_HEIGHT)),
                                 (0.3, 0.45, 0.75, 1), static=True)
    k["box"] = ObjectKind("box", tuple(_open_box(*SMALL_BOX_INNER, BOX_HEIGHT)),
                          (0.3, 0.55, 0.85, 1), static=True)
    # pot: round open pot, two handles along +-y at the rim
    hy = POT_RADIUS + 0.04
    k["pot"] = ObjectKind("pot", (
        Part("cylinder", (POT_RADIUS + 0.004, 0.01), (0, 0, 0.005), 0.3, name="base"),
        *_ring(POT_RADIUS, POT_HEIGHT - 0.01, 0.01, 12, 0.008, 0.5, "wall", radial_grasp=False),
        Part("box", (0.03, 0.07, 0.02), (0, hy, POT_HEIGHT - 0.02), 0.05, name="handle+y"),
        Part("box", (0.03, 0.07, 0.02), (0, -hy, POT_HEIGHT - 0.02), 0.05, name="handle-y"),
    ), (0.5, 0.5, 0.55, 1), points={"handle+y": (0, hy, POT_HEIGHT - 0.02),
                                    "handle-y": (0, -hy, POT_HEIGHT - 0.02)})
    for name, color in (("mug_pink", (1.0, 0.45, 0.7, 1)), ("mug_green", (0.2, 0.75, 0.3, 1))):
        k[name] = ObjectKind(name, (
            Part("cylinder", (MUG_RADIUS + 0.003, 0.008), (0, 0, 0.004), 0.05, name="base"),
            *_ring(MUG_RADIUS, MUG_HEIGHT - 0.008, 0.008, 10, 0.006, 0.1, "wall"),
            Part("box", (0.012, 0.012, 0.05), (MUG_RADIUS + 0.02, 0, 0.045), 0.02,
                 name="handle"),
        ), color, points={"opening": (0, 0, MUG_HEIGHT)}, dirs={"axis": (0.0, 0.0, 1.0)},
            # held at the rim, a mug slips on the slower carry the hammer needs: of 8 Pour
            # Cup moves that had slipped at a quarter of the speed limits, replayed, 4 held
            # at half and none at a quarter
            carry_speed=0.5)
    k["rack"] = ObjectKind("rack", (
        Part("box", (0.12, 0.30, 0.012), (0, 0, 0.15), 0.5, name="shelf"),
        Part("box", (0.12, 0.012, 0.144), (0, 0.144, 0.072), 0.3, name="leg+y"),
        Part("box", (0.12, 0.012, 0.144), (0, -0.144, 0.072), 0.3, name="leg-y"),
    ), (0.55, 0.45, 0.35, 1), static=True)
    # hook: an L-tool, handle along x, hook along +y at the +x end
    k["hook"] = ObjectKind("hook", (
        Part("box", (0.32, 0.022, 0.022), (0, 0, 0.011), 0.12, name="handle"),
        Part("box", (0.022, 0.12, 0.022), (0.149, 0.049, 0.011), 0.05, name="hook"),
    ), (0.25, 0.25, 0.3, 1), points={"tip": (0.16, 0.109, 0.011)})
    # test fixtures: a 1 cm wall, and a closed cage (roof + four walls, open at the bottom)
    k["wall"] = ObjectKind("wall", (Part("box", (0.01, 0.5, 0.12), (0, 0, 0.06), 1.0),),
                           (0.6, 0.6, 0.6, 1), static=True)
    c, h = 0.40, 0.30
    k["cage"] = ObjectKind("cage", (
        Part("box", (c + 0.02, c + 0.02, 0.01), (0, 0, h + 0.005), 1.0, name="roof"),
        Part("box", (0.01, c, h), (c / 2 + 0.005, 0, h / 2), 1.0, name="wall+x"),
        Part("box", (0.01, c, h), (-c / 2 - 0.005, 0, h / 2), 1.0, name="wall-x"),
        Part("box", (c + 0.02, 0.01, h), (0, c / 2 + 0.005, h / 2), 1.0, name="wall+y"),
        Part("box", (c + 0.02, 0.01, h), (0, -c / 2 - 0.005, h / 2), 1.0, name="wall-y"),
    ), (0.6, 0.6, 0.6, 0.5), static=True)
    return k


KINDS: dict[str, ObjectKind] = _kinds()


def create_body(client: int, kind: ObjectKind, X_WO: Array, *, static: bool | None = None,
                collision_only: bool = False) -> int:
    """Create one object in a pybullet client; returns the body id."""
    static = kind.static if static is None else static
    col_kwargs: dict[str, list] = {"shapeTypes": [], "halfExtents": [], "radii": [],
                                   "lengths": [], "collisionFramePositions": [],
                                   "collisionFrameOrientations": []}
    vis_kwargs: dict[str, list] = {"shapeTypes": [], "halfExtents": [], "radii": [],
                                   "lengths": [], "visualFramePositions": [],
                                   "visualFrameOrientations": [], "rgbaColors": []}
    for p in kind.parts:
        pos, quat = gm.to_pybullet(kind.part_pose_O(p))
        if p.shape == "box":
            st, he, r, ln = pb.GEOM_BOX, [s / 2 for s in p.size], 0.0, 0.0
        elif p.shape == "cylinder":
            st, he, r, ln = pb.GEOM_CYLINDER, [0, 0, 0], p.size[0], p.size[1]
        else:
            st, he, r, ln = pb.GEOM_SPHERE, [0, 0, 0], p.size[0], 0.0
        for kw, fp, fo in ((col_kwargs, "collisionFramePositions", "collisionFrameOrientations"),
                           (vis_kwargs, "visualFramePositions", "visualFrameOrientations")):
            kw["shapeTypes"].append(st)
            kw["halfExtents"].append(he)
            kw["radii"].append(r)
            kw["lengths"].append(ln)
            kw[fp].append(pos)
            kw[fo].append(quat)
        vis_kwargs["rgbaColors"].append(list(kind.color))
    col = pb.createCollisionShapeArray(physicsClientId=client, **col_kwargs)
    vis = -1 if collision_only else pb.createVisualShapeArray(physicsClientId=client,
                                                              **vis_kwargs)
    pos, quat = gm.to_pybullet(X_WO)
    body = pb.createMultiBody(baseMass=0.0 if static else kind.mass,
                              baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                              basePosition=pos, baseOrientation=quat,
                              baseInertialFramePosition=[0, 0, 0], physicsClientId=client)
    dyn = {"lateralFriction": kind.friction, "spinningFriction": 0.002,
           "rollingFriction": 0.0, "restitution": 0.0}
    if not static:
        dyn["localInertiaDiagonal"] = _inertia(kind)
    pb.changeDynamics(body, -1, physicsClientId=client, **dyn)
    return body
