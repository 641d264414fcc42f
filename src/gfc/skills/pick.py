"""Pick: the gripper picks an object up from where it rests (S5.1).

Parameters: the grasp X_OG (pose of the gripper frame E in the object frame O when grasped).
Execution: collision-free transit to a pre-grasp 10 cm back along the approach axis (6 or 3 cm
where 10 cm cannot be reached: gfc.skills.motion.reach_standoff),
straight-line approach, close the fingers (friction grasp), lift 10 cm straight up.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.objects import KINDS
from gfc.sim.planning import Query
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
    APPROACH,
    HALF_TURN,
    LIFT,
    backed_off,
    close_on,
    raised,
    reach_standoff,
    solve_first,
    solve_target,
    solve_target_or_half_turn,
    straight,
    symmetric_grasp,
    turned_O,
)


class Pick(Skill):
    spec = SkillSpec(
        name="pick",
        args=("obj",),
        params=ParamSpace("pose", "object", 9, (-0.25, -0.25, -0.25), (0.25, 0.25, 0.25),
                          description="grasp X_OG: gripper frame E in the object frame O"),
        pre=("obj", "ee"),
        effect=("obj", "ee"),
        description="pick an object up from its support with a friction grasp",
    )

    @staticmethod
    def execute(world: World, arm: str, obj: str, X_OG: Array,
                symmetric: bool = False) -> SkillOutcome:
        """``symmetric``: close the hand on X_OG or its half turn, or on X_OG on the object
        turned by one of its symmetries (:func:`grasp_solution`; a plan's executor does, the
        data collector does not: its records are of the grasp commanded)."""
        def body() -> str:
            if world.held[arm] is not None:
                raise fail1(f"{arm} arm already holds {world.held[arm].obj}")  # type: ignore
            if world.holder_of(obj):
                raise fail1(f"{obj} is held by the {world.holder_of(obj)[0]} arm")
            X_WO0 = world.object_pose(obj)
            X_WG = X_WO0 @ np.asarray(X_OG, dtype=float)
            flipped = False
            query = world.query((arm,))
            if symmetric:
                X_WG, q_grasp, flipped = grasp_solution(world, arm, obj, X_WO0,
                                                        np.asarray(X_OG, dtype=float), query)
            else:
                q_grasp = solve_target(world, arm, X_WG, query, "grasp")
            reach_standoff(world, arm, X_WG, APPROACH, backed_off, query, "pre-grasp",
                           q_seed=q_grasp)
            straight(world, arm, X_WG, query, "approach")
            close_on(world, arm, obj).flipped = flipped
            straight(world, arm, raised(world.ee_pose(arm), LIFT), None, "lift")
            why = world.grip_check(arm)
            if why:
                world.drop(arm)
                raise fail3(why)
            if world.object_pose(obj)[2, 3] < X_WO0[2, 3] + LIFT / 2:
                world.drop(arm)
                raise fail3(f"{obj} did not come up with the gripper")
            world.secure(arm)   # verified by friction: under the firm hold, held by it now
            return ""

        return run_guarded("pick", world, body)

    @staticmethod
    def propose(kind: str, rng: np.random.Generator) -> Array:
        """A broad random grasp: top-down or sideways, anywhere over the object's bounds."""
        lo, hi = KINDS[kind].aabb_O()
        p = rng.uniform(lo, hi)
        if rng.random() < 0.7:  # from above: E's z points down
            R = gm.rot_z(rng.uniform(-np.pi, np.pi)) @ gm.rot_x(np.pi)
            p[2] = hi[2] - rng.uniform(0.005, 0.03)
        else:
            R = gm.rot_z(rng.uniform(-np.pi, np.pi)) @ gm.rot_y(np.pi / 2) \
                @ gm.rot_z(rng.choice([0.0, np.pi / 2]))
        return gm.make(p, R)


def grasp_solution(world: World, arm: str, obj: str, X_WO: Array, X_OG: Array,
                   query: Query) -> tuple[Array, Array, bool]:
    """The grasp a symmetric Pick closes on, its collision-free IK solution, and whether the
    hand is half a turn from the grasp (Held.flipped): X_WO X_OG or its half turn about the
    approach axis, the one that leaves the last joint more room first
    (motion.symmetric_grasp), the other where that one has no solution; where neither has,
    the same for the grasp on the object turned by each of the turns that map it onto
    itself (ObjectKind.turns: the nail's and the cube's quarter turns, the lid's half
    turn), the same grasp of the same object. The grasp as planned's failure is the
    outcome where none has a solution."""
    flips: list[bool] = []

    def grasps() -> Iterator[Array]:
        for angle in (0.0, *KINDS[world.kinds[obj]].turns):
            X_WG, flipped = symmetric_grasp(world, arm, X_WO @ turned_O(angle) @ X_OG)
            flips.extend((flipped, not flipped))
            yield X_WG
            yield X_WG @ HALF_TURN

    i, X_WG, q = solve_first(world, arm, grasps(), query, "grasp")
    return X_WG, q, flips[i]


def top_grasp(z_O: float, yaw: float = 0.0, x: float = 0.0, y: float = 0.0) -> Array:
    """A top-down grasp at (x, y, z_O) in O; fingers close along O's rotated y by ``yaw``.

    E's z points down (-z of O), E's y (finger travel) along O's (cos(yaw+90°), sin(yaw+90°)).
    """
    return gm.make((x, y, z_O), gm.rot_z(yaw) @ gm.rot_x(np.pi))


def execute_parallel(world: World, grasps: dict[str, tuple[str, Array]]) -> SkillOutcome:
    """Two Picks in one step (``grasps``: arm -> (obj, X_OG)).

    Each arm approaches and closes in turn, on its grasp or, where that has no collision-free
    solution, on the grasp's half turn about the approach axis; an object grasped by both arms
    is then lifted by both together (a rigid two-handed carry), any other by its own arm.
    """
    from gfc.skills.move import carry_dual

    def body() -> str:
        arms = tuple(grasps)
        X_WO0 = {}
        for arm, (obj, X_OG) in grasps.items():
            if world.held[arm] is not None:
                raise fail1(f"{arm} arm already holds {world.held[arm].obj}")  # type: ignore
            X_WO0[obj] = world.object_pose(obj)
            X_WG = X_WO0[obj] @ np.asarray(X_OG, dtype=float)
            query = world.query((arm,))
            # or its half turn where it has no solution, as the ranking's IK check allows
            X_WG, q_grasp, flipped = solve_target_or_half_turn(world, arm, X_WG, query,
                                                               f"{arm} grasp")
            reach_standoff(world, arm, X_WG, APPROACH, backed_off, query, f"{arm} pre-grasp",
                           q_seed=q_grasp)
            straight(world, arm, X_WG, query, f"{arm} approach")
            close_on(world, arm, obj).flipped = flipped
        objs = {grasps[a][0] for a in arms}
        if len(arms) == 2 and len(objs) == 1:
            obj = objs.pop()
            carry_dual(world, arms, gm.make((0, 0, LIFT)) @ world.object_pose(obj))
        else:
            for arm in arms:
                straight(world, arm, raised(world.ee_pose(arm), LIFT), None, f"{arm} lift")
        for arm in arms:
            why = world.grip_check(arm)
            if why:
                raise fail3(why)
        for obj, X in X_WO0.items():
            if world.object_pose(obj)[2, 3] < X[2, 3] + LIFT / 2:
                raise fail3(f"{obj} did not come up with the grippers")
        for arm in arms:
            world.secure(arm)
        return ""

    return run_guarded("pick", world, body)


Pick.execute_parallel = staticmethod(execute_parallel)  # type: ignore[attr-defined]
