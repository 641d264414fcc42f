"""ReGrasp: the acting arm grasps an object the other arm holds; the other releases (S5.4).

The model sees the object and the giving gripper (pre nodes ``obj``, ``other_ee``) and predicts
the receiving grasp and gripper pose. S5 builds ReGrasp data from Pick and Move data; that data
does not know where the giver's hand is, and its grasps collided with it in every trial we ran.
S5 leaves collecting real hand-overs open ("with appropriate skill level data, we can train this
skill separately too"), which is what the collector does (gfc.data.episodes, ``run_regrasp``).

Parameters: the new grasp X_OG in the object frame (as Pick). Execution: transit to a pre-grasp
10 cm back along the approach axis (or 6 or 3 cm; the other arm and the object are obstacles),
straight approach (the grasp's half turn about the approach axis where the grasp as sampled has
no collision-free IK solution), close, the other arm opens and retreats 8 cm (or less) along its own
approach axis; success if the object then stays in the acting gripper.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gfc.geometry import Array
from gfc.sim.world import World
from gfc.skills.base import ParamSpace, Skill, SkillOutcome, SkillSpec, fail1, fail3, run_guarded
from gfc.skills.motion import (
    APPROACH,
    STANDOFF_FRACTIONS,
    backed_off,
    close_on,
    open_gripper,
    reach_standoff,
    solve_target_or_half_turn,
    straight,
    straight_first,
)
from gfc.skills.pick import Pick

RETREAT = 0.08


class ReGrasp(Skill):
    spec = SkillSpec(
        name="regrasp",
        args=("obj",),
        params=ParamSpace("pose", "object", 9, (-0.25, -0.25, -0.25), (0.25, 0.25, 0.25),
                          description="grasp X_OG of the receiving gripper in the object frame"),
        pre=("obj", "other_ee", "ee"),
        effect=("ee", "other_ee"),
        description="hand-over: take an object from the other arm's gripper",
        model_pre=("obj", "other_ee"),
        model_effect=("ee",),
    )

    @staticmethod
    def execute(world: World, arm: str, obj: str, X_OG: Array) -> SkillOutcome:
        def body() -> str:
            giver = world.other(arm)
            if world.held[arm] is not None:
                raise fail1(f"{arm} arm already holds {world.held[arm].obj}")  # type: ignore
            gh = world.held[giver]
            if gh is None or gh.obj != obj:
                raise fail1(f"{obj} is not held by the {giver} arm")
            X_WG = world.object_pose(obj) @ np.asarray(X_OG, dtype=float)
            query = world.query((arm,))
            X_WG, q_grasp, flipped = solve_target_or_half_turn(world, arm, X_WG, query,
                                                               "re-grasp")
            reach_standoff(world, arm, X_WG, APPROACH, backed_off, query, "pre-re-grasp",
                           q_seed=q_grasp)
            straight(world, arm, X_WG, query, "re-grasp approach")
            close_on(world, arm, obj).flipped = flipped
            open_gripper(world, giver)
            world.drop(giver)
            X_WE_giver = world.ee_pose(giver)
            straight_first(world, giver, [backed_off(X_WE_giver, RETREAT * f)
                                          for f in STANDOFF_FRACTIONS], None, "giver retreat")
            world.settle(60)
            why = world.grip_check(arm)
            if why:
                world.drop(arm)
                raise fail3(why)
            world.secure(arm)   # the receiving hand held it alone: under the firm hold, fixed
            return ""

        return run_guarded("regrasp", world, body)

    propose = Pick.propose


#: the open Panda gripper as boxes in its grasp frame E (centre, half extents; from the
#: links' bounding boxes with E axis-aligned): the hand, each open finger (links 9 and 10:
#: y from 3.6 to 7 cm either side, the gap between them free, where the object and another
#: gripper's fingertips may be), and the wrist behind the hand (the last arm links, which a
#: receiving hand also must not touch)
BoxE = tuple[tuple[float, float, float], tuple[float, float, float]]
HAND_BOX_E: BoxE = ((0.0, 0.0, -0.085), (0.036, 0.106, 0.05))
FINGER_BOXES_E: tuple[BoxE, BoxE] = (((0.0, 0.053, -0.0195), (0.0145, 0.017, 0.0305)),
                                     ((0.0, -0.053, -0.0195), (0.0145, 0.017, 0.0305)))
WRIST_BOX_E: BoxE = ((0.0, 0.0, -0.2), (0.06, 0.06, 0.065))
GRIPPER_BOXES_E: tuple[BoxE, ...] = (HAND_BOX_E, *FINGER_BOXES_E, WRIST_BOX_E)


def gripper_meets(X_WE: Array, boxes_E: Sequence[tuple[Sequence[float], Sequence[float]]],
                  obstacles_W: Sequence[tuple[Array, Sequence[float]]], margin: float) -> bool:
    """Whether any gripper box (centre, half extents axis-aligned in E) at ``X_WE`` overlaps
    any obstacle box (pose in W, half extents) within ``margin``. No simulator."""
    from gfc import geometry as gm

    X_WE = np.asarray(X_WE, dtype=float)
    return any(gm.boxes_overlap(X_WE @ gm.make(c), h, X_WO, h_o, margin)
               for c, h in boxes_E for X_WO, h_o in obstacles_W)


def grippers_clear(X_WE_a: Array, X_WE_b: Array, margin: float = 0.01) -> bool:
    """Whether two open grippers at these grasp-frame poses keep ``margin`` apart (no simulator:
    boxes of the hand and fingers, see GRIPPER_BOXES_E). A hand-over needs this of the receiving
    grasp and the giving gripper."""
    from gfc import geometry as gm

    X_WE_b = np.asarray(X_WE_b, dtype=float)
    return not gripper_meets(X_WE_a, GRIPPER_BOXES_E,
                             [(X_WE_b @ gm.make(c), h) for c, h in GRIPPER_BOXES_E], margin)


def gripper_spheres_E(cell: float = 0.03) -> list[tuple[Array, float]]:
    """Spheres covering the gripper boxes (GRIPPER_BOXES_E) in E: the other gripper as an
    obstacle of a clearance factor (gfc.compose.spatial.GripperClear)."""
    from gfc import geometry as gm

    out: list[tuple[Array, float]] = []
    for c, h in GRIPPER_BOXES_E:
        out += gm.spheres_covering_box(gm.make(c), 2 * np.asarray(h), cell)
    return out
