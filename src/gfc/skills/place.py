"""Place: put the held object at a pose in the place target's frame (S5.2).

Parameters: X_TO, the object's pose in the target's support frame T (the table: the world frame,
top at z = 0; a box: the centre of its floor's top face, see gfc.sim.predicates.support_frame).
Execution: transit to 8 cm above the goal (or 4.8 or 2.4 cm where 8 cm cannot be reached),
straight descent, open, straight retreat (shorter where the full one has no IK); success
if the object then rests on the table / inside the box and is no longer held. An object that
a turn about its z axis maps onto itself is set down so turned where the planned placement
has no collision-free release pose (:func:`place_pose`).
"""

from __future__ import annotations

import functools

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim import predicates as pr
from gfc.sim.objects import KINDS
from gfc.sim.planning import Query, allow
from gfc.sim.world import World
from gfc.skills.base import (
    ParamSpace,
    Skill,
    SkillOutcome,
    SkillSpec,
    fail1,
    fail3,
    run_guarded,
)
from gfc.skills.motion import (
    STANDOFF_FRACTIONS,
    backed_off,
    open_gripper,
    raised,
    reach_standoff,
    solve_first,
    straight,
    straight_first,
    turned_O,
)

PRE_PLACE = 0.08
SUPPORT_PENETRATION = 0.012  # how deep a placement may dig into its support (m)


def in_hand(world: World, arm: str, obj: str) -> Array:
    """X_EO: the held object's pose in the gripper's frame as it is now (the grasp as first
    closed is ``world.held[arm].X_EO``; the grip check measures the difference)."""
    return gm.inverse(world.ee_pose(arm)) @ world.object_pose(obj)


def covering(kind: str, target_kind: str) -> bool:
    """Placing a lid on a box covers the box (it rests on the rim, not inside)."""
    return kind == "lid" and target_kind in pr.BOX_INNER


def target_frame(world: World, target: str) -> Array:
    """X_WT of a place target ("table" or a box name)."""
    if target == "table":
        return pr.support_frame(None)
    return pr.support_frame(world.kinds[target], world.object_pose(target))


#: the table as an obstacle: a slab under its top face (z = 0 in W), centre and half extents
TABLE_SLAB_W = ((0.0, 0.0, -0.05), (2.0, 2.0, 0.05))


def gripper_clears_table(X_WE: Array, margin: float = 0.0) -> bool:
    """Whether the open gripper at the release pose ``X_WE`` keeps clear of the table (gripper
    boxes: gfc.skills.regrasp.GRIPPER_BOXES_E). A side grasp that puts a finger under a lying
    object fails this: Place's IK at the release pose then finds the finger in the table, a
    type-1 failure. (A box's walls: :func:`gripper_clears_walls`.) Geometry only, no
    simulator."""
    from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_meets

    return not gripper_meets(X_WE, GRIPPER_BOXES_E,
                              [(gm.make(TABLE_SLAB_W[0]), TABLE_SLAB_W[1])], margin)


def hand_boxes_E() -> tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]:
    """The hand and the wrist of the gripper (gfc.skills.regrasp), without the open fingers:
    a Place lowers its fingers closed on what it holds, which the placement's region keeps
    off the box's walls; they open only at the release."""
    from gfc.skills.regrasp import HAND_BOX_E, WRIST_BOX_E

    return (HAND_BOX_E, WRIST_BOX_E)


@functools.cache
def box_walls_O(box_kind: str) -> tuple[tuple[Array, tuple[float, float, float]], ...]:
    """A box kind's walls as oriented boxes in its frame (pose, half extents), its floor left
    out."""
    from gfc.compose.spatial import part_boxes_O

    kind = KINDS[box_kind]
    return tuple((np.asarray(X, dtype=float), h) for (X, h), part in
                 zip(part_boxes_O(kind), kind.parts, strict=True) if part.name.startswith("wall"))


def gripper_clears_walls(X_WE: Array, box_kind: str, X_W_box: Array,
                         margin: float = 0.0) -> bool:
    """Whether the hand at the release pose ``X_WE`` of a Place into a box keeps clear of the
    box's walls: neither the hand nor the wrist (:func:`hand_boxes_E`) meets a wall. The
    walls stand on the box's floor, so a hand clear of them at the release pose is clear on
    the straight descent above it too. The Panda's hand is 21 cm wide across its fingers and
    the hammer's box 20 cm inside: held across the handle and lowered below the rim, the hand
    meets the walls on the way down (Hammer Place, 20 trials: 11 of the 35 failed places).
    Geometry only, no simulator."""
    X_W_box = np.asarray(X_W_box, dtype=float)
    from gfc.skills.regrasp import gripper_meets

    walls_W = [(X_W_box @ X, h) for X, h in box_walls_O(box_kind)]
    return not gripper_meets(X_WE, hand_boxes_E(), walls_W, margin)


def place_pose(world: World, arm: str, obj: str, target: str,
               X_WO: Array) -> tuple[Array, Array]:
    """The placement to execute for the planned X_WO, and the IK solution of its release
    pose. The hand goes where the object, as it sits in the fingers now, lands at X_WO. An
    object that a turn about its z axis maps onto itself (ObjectKind.turns: the lid by half
    a turn, the cube and the nail by a quarter) is set down so turned where the placement as
    planned has no collision-free release pose: the same placement, the hand turned about
    the object. A Pick that closed on its grasp's half turn
    (gfc.skills.motion.symmetric_grasp) otherwise asks for the half-turned hand here; the
    plan's own hand pose is the half-turned placement's. The planned placement's failure is
    the outcome where none has a solution."""
    query = world.query((arm,), ((target, obj),))
    X_OE = gm.inverse(in_hand(world, arm, obj))
    placements = [X_WO @ turned_O(a) for a in (0.0, *KINDS[world.kinds[obj]].turns)]
    i, _, q = solve_first(world, arm, (X @ X_OE for X in placements), query, "place")
    return placements[i], q


class Place(Skill):
    spec = SkillSpec(
        name="place",
        args=("obj", "target"),
        params=ParamSpace("pose", "target", 9, (-0.6, -0.95, -0.02), (0.9, 0.95, 0.3),
                          description="X_TO: the object's pose in the target's support frame"),
        pre=("obj", "ee", "target"),
        effect=("obj", "ee"),
        description="place the held object on the table or into a box",
    )

    @staticmethod
    def execute(world: World, arm: str, obj: str, target: str, X_TO: Array) -> SkillOutcome:
        def body() -> str:
            held = world.held[arm]
            if held is None or held.obj != obj:
                raise fail1(f"{arm} arm does not hold {obj}")
            X_WO = target_frame(world, target) @ np.asarray(X_TO, dtype=float)
            kind = world.kinds[obj]
            # the placement itself: may touch (but not dig into) its support
            lo, _ = pr.world_aabb(kind, gm.inverse(target_frame(world, target)) @ X_WO)
            if lo[2] < -SUPPORT_PENETRATION:
                raise fail1(f"placement digs {-lo[2] * 100:.1f} cm into the {target}")
            # the hand goes where the object, as it sits in the fingers now, lands at X_TO:
            # a grasp turns a little in the fingers on the way (within the grip check's
            # tolerance), and a hand placed by the grasp as first closed sets the object
            # down turned by as much; a symmetric object perhaps turned (place_pose)
            X_WO, q_place = place_pose(world, arm, obj, target, X_WO)
            X_WE = X_WO @ gm.inverse(in_hand(world, arm, obj))
            query = world.query((arm,))
            reach_standoff(world, arm, X_WE, PRE_PLACE, raised, query, "pre-place",
                           q_seed=q_place)
            X_WE = X_WO @ gm.inverse(in_hand(world, arm, obj))   # as it sits after the carry
            descend = Query((arm,), query.carry, allow((obj, target)), 0.0)
            straight(world, arm, X_WE, descend, "descent")
            open_gripper(world, arm)
            world.drop(arm)
            X_now = world.ee_pose(arm)
            straight_first(world, arm, [backed_off(X_now, PRE_PLACE * f)
                                        for f in STANDOFF_FRACTIONS], None, "retreat")
            world.settle_until_still(240)
            X_WO_now = world.object_pose(obj)
            if target == "table":
                ok, where = pr.on_table(kind, X_WO_now), "on"
            elif covering(kind, world.kinds[target]):
                ok = pr.covers(kind, X_WO_now, world.kinds[target], world.object_pose(target))
                where = "covering"
            else:
                ok = pr.in_box(kind, X_WO_now, world.kinds[target], world.object_pose(target))
                where = "in"
            if not ok:
                raise fail3(f"{obj} did not come to rest {where} the {target}")
            return ""

        return run_guarded("place", world, body)

    @staticmethod
    def propose(world: World, obj: str, target: str, rng: np.random.Generator) -> Array:
        """A random placement: keep the object's current roll/pitch, random yaw and spot."""
        held = [h for h in world.held.values() if h is not None and h.obj == obj]
        X_WO = world.object_pose(obj)
        R = gm.rot_z(rng.uniform(-np.pi, np.pi)) @ X_WO[:3, :3] if not held else X_WO[:3, :3]
        kind = world.kinds[obj]
        if target == "table":
            xy = rng.uniform((0.15, -0.8), (0.8, 0.8))
        else:
            ix, iy = pr.BOX_INNER[world.kinds[target]]
            xy = rng.uniform((-ix / 4, -iy / 4), (ix / 4, iy / 4))
        X = gm.make((xy[0], xy[1], 0.0), R)
        lo, _ = pr.world_aabb(kind, X)
        X[2, 3] = -lo[2] + 0.005
        return X
