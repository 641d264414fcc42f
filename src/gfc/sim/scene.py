"""Scene descriptions: plain data, no simulator needed.

A :class:`SceneSpec` lists the objects (name, kind, initial pose X_WO) and the arm layout. The
planner reads initial poses from here; :class:`gfc.sim.world.World` builds a simulation from it.
``make_task_scene(task, seed)`` gives the initial scene of one of the paper's tasks (S8),
randomised a little by the seed.

Layout (all in the world frame W; the table top is z = 0):
  the two Pandas stand on the table's near edge (x = 0) facing +x, the left arm at y = +ARM_Y and
  the right arm at y = -ARM_Y. A Panda reaches about 0.8 m (top-down grasps at table height), so
  the left arm covers the table from y ≈ -0.4 to its left edge, the right arm the mirror image;
  both reach the middle strip around y = 0, where hand-overs happen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gfc import geometry as gm
from gfc.errors import GFCError
from gfc.geometry import Array
from gfc.sim.objects import BOX_HEIGHT, KINDS, WALL

ARM_Y = 0.40
#: nominal top-down reach of a Panda at table height (m), measured with gfc.sim.arm IK
REACH = 0.80
TABLE_X = (-0.25, 0.90)
TABLE_Y = (-0.95, 0.95)
TABLE_THICKNESS = 0.05
ARMS = ("left", "right")

TASKS = ("hammer_place", "hammer_nail", "pour_cup", "pot_reorient")


def other_arm(arm: str) -> str:
    """The arm that is not ``arm``."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}")
    return ARMS[1] if arm == ARMS[0] else ARMS[0]


def arm_base_pose(arm: str) -> Array:
    """X_WB of an arm's base."""
    if arm not in ARMS:
        raise ValueError(f"unknown arm {arm!r}")
    return gm.make((0.0, ARM_Y if arm == "left" else -ARM_Y, 0.0))


@dataclass
class ObjectSpec:
    name: str
    kind: str
    X_WO: Array
    static: bool | None = None  # None: the kind's default

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "X_WO": np.asarray(self.X_WO).tolist(),
                "static": self.static}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ObjectSpec:
        return ObjectSpec(d["name"], d["kind"], np.asarray(d["X_WO"], dtype=float),
                          d.get("static"))


@dataclass
class SceneSpec:
    """A reproducible scene: objects and arm layout. ``seed`` is recorded for provenance."""

    task: str
    seed: int
    objects: list[ObjectSpec] = field(default_factory=list)
    arm_bases: dict[str, Array] = field(
        default_factory=lambda: {a: arm_base_pose(a) for a in ARMS})
    #: task-specific data (e.g. the pot's target yaw), plain numbers only
    info: dict[str, Any] = field(default_factory=dict)

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.objects]

    def to_dict(self) -> dict[str, Any]:
        return {"task": self.task, "seed": self.seed,
                "objects": [o.to_dict() for o in self.objects],
                "arm_bases": {a: np.asarray(X).tolist() for a, X in self.arm_bases.items()},
                "info": dict(self.info)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> SceneSpec:
        return SceneSpec(d["task"], int(d["seed"]),
                         [ObjectSpec.from_dict(o) for o in d["objects"]],
                         {a: np.asarray(X, dtype=float) for a, X in d["arm_bases"].items()},
                         dict(d.get("info", {})))


def on_table(kind: str, x: float, y: float, yaw: float = 0.0, z0: float = 0.0) -> Array:
    """X_WO of an object standing in its design pose on a support at height z0."""
    return gm.make((x, y, z0 + KINDS[kind].bottom), gm.rot_z(yaw))


def in_box_pose(kind: str, X_Wbox: Array, dx: float = 0.0, dy: float = 0.0,
                yaw: float = 0.0, box_kind: str = "box") -> Array:
    """X_WO of an object resting on a box's floor, the centre of its footprint offset
    (dx, dy) in the box frame. The footprint's centre, not the object's frame (its centre of
    mass): a hammer's is 8 cm from its footprint's, which put the handle through the wall."""
    z_floor = WALL - float(KINDS[box_kind].com[2])  # the box frame is its COM
    lo, hi = KINDS[kind].aabb_O()
    R = gm.rot_z(yaw)
    c = R @ np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
    return X_Wbox @ gm.make((dx - c[0], dy - c[1], z_floor + KINDS[kind].bottom), R)


def _jit(rng: np.random.Generator, s: float) -> float:
    return float(rng.uniform(-s, s))


def make_task_scene(task: str, seed: int = 0) -> SceneSpec:
    """Initial scene of a task (S8), randomised by ``seed`` (a few cm, a few degrees)."""
    if task not in TASKS:
        raise GFCError(f"unknown task {task!r}; known: {', '.join(TASKS)}")
    rng = np.random.default_rng(seed)
    s = SceneSpec(task, seed)
    add = s.objects.append
    if task == "hammer_place":
        # hammer far left (right arm cannot reach), box far right (left arm cannot reach)
        add(ObjectSpec("hammer", "hammer", on_table(
            "hammer", 0.42 + _jit(rng, 0.04), 0.60 + _jit(rng, 0.04), _jit(rng, 0.3))))
        X_box = on_table("hammer_box", 0.42 + _jit(rng, 0.03), -0.62 + _jit(rng, 0.03),
                         _jit(rng, 0.15))
        add(ObjectSpec("box", "hammer_box", X_box))
    elif task == "hammer_nail":
        X_b1 = on_table("hammer_box", 0.45 + _jit(rng, 0.02), 0.62 + _jit(rng, 0.02),
                        _jit(rng, 0.1))
        add(ObjectSpec("box1", "hammer_box", X_b1))
        add(ObjectSpec("hammer", "hammer", in_box_pose("hammer", X_b1, -0.01, 0.0,
                                                            box_kind="hammer_box")))
        lid_z = BOX_HEIGHT - float(KINDS["hammer_box"].com[2]) + KINDS["lid"].bottom
        add(ObjectSpec("lid", "lid", X_b1 @ gm.make((0, 0, lid_z))))
        X_b2 = on_table("box", 0.68 + _jit(rng, 0.02), 0.30 + _jit(rng, 0.02), _jit(rng, 0.1))
        add(ObjectSpec("box2", "box", X_b2))
        add(ObjectSpec("cube", "cube", in_box_pose("cube", X_b2, yaw=_jit(rng, 0.3))))
        # box3 beside box1's corner, 1-8 cm clear of it (at (0.22, 0.78) with 2 cm and 0.1 rad
        # of jitter, 95% of scenes had the two static boxes' corners inside each other)
        add(ObjectSpec("box3", "box", on_table("box", 0.19 + _jit(rng, 0.01),
                                               0.86 + _jit(rng, 0.01), _jit(rng, 0.05))))
        add(ObjectSpec("nail", "nail", on_table("nail", 0.40 + _jit(rng, 0.03),
                                                0.22 + _jit(rng, 0.03))))
        add(ObjectSpec("brick", "brick", on_table("brick", 0.55 + _jit(rng, 0.03),
                                                  -0.25 + _jit(rng, 0.03), _jit(rng, 0.2))))
    elif task == "pour_cup":
        add(ObjectSpec("mug_pink", "mug_pink", on_table(
            "mug_pink", 0.45 + _jit(rng, 0.03), 0.45 + _jit(rng, 0.03), np.pi)))
        add(ObjectSpec("mug_green", "mug_green", on_table(
            "mug_green", 0.45 + _jit(rng, 0.03), -0.45 + _jit(rng, 0.03), np.pi)))
        add(ObjectSpec("rack", "rack", on_table("rack", 0.72 + _jit(rng, 0.02), 0.0)))
    elif task == "pot_reorient":
        yaw0 = _jit(rng, 0.15)
        add(ObjectSpec("pot", "pot", on_table("pot", 0.50 + _jit(rng, 0.03), _jit(rng, 0.03),
                                              yaw0)))
        s.info["target_yaw"] = float(yaw0 + np.deg2rad(30.0))
        s.info["yaw_tolerance"] = float(np.deg2rad(5.0))
    return s
