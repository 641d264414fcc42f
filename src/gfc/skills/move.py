"""Move: the gripper (with what it holds) reaches an end-effector pose (S5.3).

Parameters: X_BE, the end-effector pose in the acting arm's base frame B. ``execute_parallel``
runs two Moves of one step together; when both arms hold the same object (the pot), the
object is carried rigidly: its path is a straight line / geodesic and each arm follows it by
IK, and the two targets must keep the two grasps' relative transform (else Type 1). A Move
whose target has no path from the first IK solution tries others (gfc.skills.motion.reach).
"""

from __future__ import annotations

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.world import World
from gfc.skills.base import (
    ParamSpace,
    Skill,
    SkillOutcome,
    SkillSpec,
    fail1,
    fail2,
    fail3,
    run_guarded,
)
from gfc.skills.motion import (
    _first_that_moves,
    check_holding,
    give_way,
    hand_target,
    reach_held,
    reaim,
)

RIGID_POS_TOL = 0.01
RIGID_ROT_TOL = 0.05


class Move(Skill):
    spec = SkillSpec(
        name="move",
        args=(),
        params=ParamSpace("pose", "arm_base", 9, (-0.9, -0.9, -0.05), (0.9, 0.9, 0.9),
                          description="X_BE: end-effector pose in the acting arm's base frame"),
        pre=("obj", "ee"),
        effect=("obj", "ee"),
        description="move the gripper and the object it holds to a pose",
    )

    @staticmethod
    def execute(world: World, arm: str, X_BE: Array, X_EO: Array | None = None) -> SkillOutcome:
        """Move to X_BE; with the plan's grasp ``X_EO``, the hand aimed so that the held
        object arrives where the plan has it (:func:`gfc.skills.motion.hand_target`), and
        aimed once more where it arrived off (:func:`gfc.skills.motion.reaim`)."""
        def body() -> str:
            X_WE_plan = world.X_WB[arm] @ np.asarray(X_BE, dtype=float)
            give_way(world, arm, hand_target(world, arm, X_WE_plan, X_EO))
            X_WE_plan = reach_held(world, arm, X_WE_plan, X_EO, world.query((arm,)), "move")
            reaim(world, arm, X_WE_plan, X_EO, "move")
            check_holding(world, arm)
            return ""

        return run_guarded("move", world, body)

    @staticmethod
    def propose(rng: np.random.Generator) -> Array:
        """A broad random X_BE over the arm's workspace above the table.

        Position uniform in a box in front of the base (x 0.2–0.75 m, |y| ≤ 0.75 m, z 0.08–0.55
        m: this covers the strip both arms share, base y ≈ ∓0.4 m); orientation: the gripper
        pointing down, turned by a random yaw, then tilted about a random horizontal axis by up
        to 0.5 rad (60%) or 0.5–1.6 rad (40%: sideways grasps, a hammer face down, a mug poured).
        """
        p = rng.uniform((0.2, -0.75, 0.08), (0.75, 0.75, 0.55))
        tilt = rng.uniform(0.0, 0.5) if rng.random() < 0.6 else rng.uniform(0.5, 1.6)
        phi = rng.uniform(-np.pi, np.pi)
        R_tilt = gm.rot_z(phi) @ gm.rot_x(tilt) @ gm.rot_z(-phi)
        R = R_tilt @ gm.rot_z(rng.uniform(-np.pi, np.pi)) @ gm.rot_x(np.pi)
        return gm.make(p, R)

    @staticmethod
    def execute_parallel(world: World, targets: dict[str, Array],
                         X_EO: dict[str, Array] | None = None) -> SkillOutcome:
        """Two Moves in one step: ``targets`` maps arm -> X_BE.

        Both arms holding one object carry it rigidly: each target, read with its arm's grasp
        (``X_EO``: the object in the gripper frame — the grasps a plan assumed — or, if not
        given, the grasps as measured now), implies an object goal; the two must agree, and
        the object is carried there with the grasps the hands actually hold. Two arms holding
        two objects (or one) move one after the other, each hand aimed by its plan's grasp
        where ``X_EO`` has one (:func:`gfc.skills.motion.hand_target`).
        """
        def body() -> str:
            arms = tuple(targets)
            X_WE = {a: world.X_WB[a] @ np.asarray(X, dtype=float) for a, X in targets.items()}
            objs = {a: world.held[a].obj for a in arms if world.held[a] is not None}  # type: ignore
            shared = len(arms) == 2 and len(objs) == 2 and len(set(objs.values())) == 1
            if not shared:
                # independent: one after the other, each avoiding the other's current pose,
                # each hand aimed so that its object arrives where the plan has it, by the
                # plan's grasps and the objects' poses in the fingers now (hand_target)
                grasps = {a: None if X_EO is None else X_EO.get(a) for a in arms}
                reached = serial_moves(world, X_WE, grasps)
                for a in arms:
                    reaim(world, a, reached[a], grasps[a], f"{a} move")
                return ""
            if X_EO is None:
                X_WE = {a: hand_target(world, a, X) for a, X in X_WE.items()}
            a0, a1 = arms
            h0, h1 = world.held[a0], world.held[a1]
            assert h0 is not None and h1 is not None
            grasp = X_EO or {a0: h0.X_EO, a1: h1.X_EO}
            goal = X_WE[a0] @ grasp[a0]
            dp, dr = gm.pose_distance(goal, X_WE[a1] @ grasp[a1])
            if dp > RIGID_POS_TOL or dr > RIGID_ROT_TOL:
                raise fail1(f"the two move targets break the rigid grasp transform "
                            f"({dp * 100:.1f} cm, {dr:.2f} rad)")
            carry_dual(world, (a0, a1), goal)
            return ""

        return run_guarded("move", world, body)


def serial_order(world: World, X_WE: dict[str, Array]) -> tuple[str, ...]:
    """The order in which two independent Moves of one step run, one after the other.

    A plan says that both happen in the step, not which goes first; where one arm's target
    lies where the other arm (or what it holds) still is, only one order can work (Hammer
    Nail's nail carried under the hammer that waits at the hand-over). The first order in
    which each arm has a collision-free IK solution for its target, with the other arm where
    it will be by then (the first at its target when the second moves), else the order given.
    Paths are not planned here: the executed transits still judge those.
    """
    arms = tuple(X_WE)
    if len(arms) != 2:
        return arms
    try:
        for first, second in (arms, arms[::-1]):
            ps = world.sync_planning()
            query = world.query((first,))
            q = world.ik(first, X_WE[first], query)
            if q is None:
                continue
            ps.set_config({first: q}, query)
            if world.ik(second, X_WE[second], world.query((second,))) is not None:
                return first, second
        return arms
    finally:
        world.sync_planning()


def serial_moves(world: World, X_WE: dict[str, Array],
                 X_EO: dict[str, Array | None] | None = None) -> dict[str, Array]:
    """Two independent Moves of one step, one after the other, in :func:`serial_order`; each
    to the plan's hand pose in ``X_WE``, aimed by the plan's grasp in ``X_EO`` and with the
    held object turned about its symmetry axis where that has no solution
    (:func:`gfc.skills.motion.reach_held`). Where the first arm cannot start (no IK, every IK
    solution in collision, no path: nothing has moved), the other order is tried: the second
    arm first, then the first. If that fails too before anything moved, the first order's
    failure is raised (``_first_that_moves``). Returns the plan pose each arm reached."""
    grasps = X_EO or {}
    order = serial_order(world, {a: hand_target(world, a, X, grasps.get(a))
                                 for a, X in X_WE.items()})
    reached: dict[str, Array] = {}

    def start(a: str) -> None:
        reached[a] = reach_held(world, a, X_WE[a], grasps.get(a), world.query((a,)),
                                f"{a} move")

    _first_that_moves(lambda a=a: start(a) for a in order)
    for a in order:
        if a not in reached:
            start(a)
    return reached


def carry_dual(world: World, arms: tuple[str, str], X_WO_goal: Array, step: float = 0.01,
               lift_first: float = 0.0) -> None:
    """Carry an object held by both arms along a straight line to X_WO_goal."""
    a0, a1 = arms
    h0, h1 = world.held[a0], world.held[a1]
    assert h0 is not None and h1 is not None
    ps = world.sync_planning()
    X_WO0 = world.object_pose(h0.obj)
    # the nominal object pose as the grippers see it now (what the IK will reproduce)
    X_WO0 = world.ee_pose(a0) @ h0.X_EO
    X_E1O = gm.inverse(world.ee_pose(a1)) @ X_WO0  # keep the current hand-to-hand transform
    dp, dr = gm.pose_distance(X_WO0, X_WO_goal)
    n = max(1, int(np.ceil(max(dp / step, dr / 0.03))))
    q = {a: world.arm_q(a) for a in arms}
    paths: dict[str, list[Array]] = {a: [q[a]] for a in arms}
    query = world.query(arms)
    for t in np.linspace(0, 1, n + 1)[1:]:
        X_WO = gm.interpolate(X_WO0, X_WO_goal, float(t))
        for a, X_EO in ((a0, h0.X_EO), (a1, X_E1O)):
            X = X_WO @ gm.inverse(X_EO)
            q_new = ps.arms[a].ik(X, q[a], world.rng, restarts=0, refine=6, use_home=False)
            if q_new is None:
                if t == 1.0:
                    raise fail1(f"no IK for the {a} arm at the carry target")
                raise fail2(f"no IK for the {a} arm along the carry")
            if np.max(np.abs(q_new - q[a])) > 0.35:
                raise fail2(f"IK branch jump for the {a} arm along the carry")
            q[a] = q_new
            paths[a].append(q_new)
        if not ps.free(dict(q), query):
            c = ps.contacts(dict(q), query)[0]
            if t == 1.0:
                raise fail1(f"carry target in collision ({c.a} vs {c.b})")
            raise fail2(f"carry blocked ({c.a} vs {c.b})")
    world.execute_path(paths, speed=0.25)
    for a in arms:
        why = world.grip_check(a, tol_pos=0.03, tol_rot=0.3)
        if why:
            raise fail3(why)
