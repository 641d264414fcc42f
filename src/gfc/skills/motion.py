"""Motion building blocks the skill executors share (transit, straight-line, grasp, release).

Each raises :class:`gfc.skills.base.Failure` with the right type, or SimulationFailure.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TypeVar

import numpy as np
from scipy.spatial.transform import Rotation

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.arm import FINGER_OPEN, HOME_Q, Q_HIGH, Q_LOW
from gfc.sim.objects import KINDS
from gfc.sim.planning import Query
from gfc.sim.scene import other_arm
from gfc.sim.world import HOLDING_VEL_FRACTION, VEL_FRACTION, Held, World
from gfc.skills.base import PLANNING_TIMEOUT, Failure, Status, fail1, fail2, fail3

T = TypeVar("T")

APPROACH = 0.10  # m, pre-grasp / pre-place stand-off
LIFT = 0.10
#: the fractions of a stand-off tried in turn where the full one cannot be reached (no IK,
#: every IK solution in collision, or no path to it): a grasp at the edge of the workspace, or
#: with the table behind it, often has a pose 10 cm back that the arm cannot take
STANDOFF_FRACTIONS = (1.0, 0.6, 0.3)


def gripper_query(world: World, arm: str) -> Query:
    """Only the gripper links of ``arm`` (and what it holds) are checked: is a pose itself OK?"""
    return world.query((arm,))


def solve_target(world: World, arm: str, X_WE: Array, query: Query, what: str,
                 q_seed: Array | None = None) -> Array:
    """A collision-free IK solution for X_WE; Type 1 if unreachable or if the gripper (or what
    it holds) collides there whatever the arm does, Type 2 if only the arm links collide."""
    ps = world.sync_planning()
    q_any = world.ik(arm, X_WE, None, q_seed=q_seed)
    if q_any is None:
        raise fail1(f"no IK for the {what} pose")
    q = world.ik(arm, X_WE, query, q_seed=q_any)
    if q is not None:
        return q
    contacts = ps.contacts({arm: q_any}, query)
    gripper_or_held = [c for c in contacts
                       if _is_gripper_or_held(c.a, arm, query) or _is_gripper_or_held(c.b, arm,
                                                                                      query)]
    if gripper_or_held:
        c = gripper_or_held[0]
        raise fail1(f"the {what} pose is in collision ({c.a} vs {c.b})")
    c = contacts[0] if contacts else None
    detail = f" ({c.a} vs {c.b})" if c else ""
    raise fail2(f"every IK solution for the {what} pose collides{detail}")


def _is_gripper_or_held(label: str, arm: str, query: Query) -> bool:
    if label.startswith(f"{arm}:"):
        return int(label.split(":")[1]) >= 7
    return any(c.obj == label for c in query.carry.values())


def transit(world: World, arm: str, q_goal: Array, query: Query, what: str) -> None:
    """Plan a collision-free joint path to q_goal and execute it (Type 2 if none found)."""
    world.sync_planning()
    res = world.plan(arm, q_goal, query, timeout=PLANNING_TIMEOUT)
    if res.path is None:
        raise fail2(f"motion to the {what} pose: {res.reason}")
    world.execute_path({arm: res.path}, speed=arm_speed(world, arm))
    check_holding(world, arm)


def straight(world: World, arm: str, X_WE_goal: Array, query: Query | None, what: str,
             blocked_type: str = "type2") -> None:
    """Straight-line end-effector motion (approach, lift, retreat)."""
    world.sync_planning()
    path, reason = world.cartesian_path(arm, X_WE_goal, query)
    if path is None:
        if blocked_type == "type1":
            raise fail1(f"{what}: {reason}")
        raise fail2(f"{what}: {reason}")
    world.execute_path({arm: path}, speed=arm_speed(world, arm))


def arm_speed(world: World, arm: str) -> float:
    """The fraction of the joint speed limits to move at: slower while holding something, so
    the wrist's accelerations do not turn the object in the fingers, unless the held object's
    kind sets its own carry speed."""
    held = world.held[arm]
    if held is None:
        return VEL_FRACTION
    speed = KINDS[world.kinds[held.obj]].carry_speed
    return HOLDING_VEL_FRACTION if speed is None else speed


#: IK solutions tried in turn for a motion's target where the planner finds no path to one
PATH_ATTEMPTS = 3


def _first_that_moves(attempts: Iterable[Callable[[], T]]) -> T:
    """Run ``attempts`` in turn until one completes, and return what it returns. An attempt
    that fails before anything moved (any failure but Type 3) passes on to the next; a Type 3
    (a slip in an executed motion) ends it. If every attempt fails, the first one's failure
    is raised."""
    first: Failure | None = None
    for attempt in attempts:
        try:
            return attempt()
        except Failure as exc:
            if exc.status == Status.TYPE3:
                raise
            first = first or exc
    assert first is not None
    raise first


def reach(world: World, arm: str, X_WE: Array, query: Query, what: str) -> None:
    """Move to X_WE by a collision-free path: solve_target, then transit. Where no path to that
    IK solution is found, others are tried (IK from random seeds, at least OTHER_SOLUTION rad
    from those tried), up to PATH_ATTEMPTS in all: the arm is redundant, and a path to the same
    pose may exist with the elbow elsewhere. Nothing moves until a path is found; if none is,
    the first attempt's failure is raised."""
    tried = [solve_target(world, arm, X_WE, query, what)]

    def attempts() -> Iterator[Callable[[], None]]:
        yield lambda: transit(world, arm, tried[0], query, what)
        for _ in range(PATH_ATTEMPTS - 1):
            q = _other_solution(world, arm, X_WE, query, tried)
            if q is None:
                return
            tried.append(q)
            yield lambda q=q: transit(world, arm, q, query, what)

    _first_that_moves(attempts())


#: how far (max over the joints, rad) another IK solution must be from those already tried
OTHER_SOLUTION = 0.3
OTHER_SEEDS = 20


def _other_solution(world: World, arm: str, X_WE: Array, query: Query,
                    tried: Sequence[Array]) -> Array | None:
    ps = world.sync_planning()
    kin = ps.arms[arm]
    for _ in range(OTHER_SEEDS):
        q = kin.ik(X_WE, world.rng.uniform(Q_LOW, Q_HIGH), world.rng, restarts=0,
                   use_home=False, accept=lambda q: ps.free({arm: q}, query))
        if q is not None and all(np.max(np.abs(q - t)) > OTHER_SOLUTION for t in tried):
            return q
    return None


def give_way(world: World, arm: str, X_WE: Array) -> None:
    """The other arm, if it holds nothing and stands where ``arm`` must go, goes home first.

    It stands in the way where ``arm`` has no collision-free IK solution for X_WE with the
    other arm as it is, and has one with the other arm at its home configuration. The other
    arm then takes a planned, collision-checked path home. Where no such path is found, nothing
    moves, and the caller's own motion reports its failure. A plan gives an arm's gripper
    poses, not where an idle arm waits between its skills. Without this, Hammer Nail v1's move
    of the hammer to the hand-over after the strike met the arm that had just let the nail go
    (5 of the 7 executions that reached it, in 14 trials).
    """
    other = other_arm(arm)
    if other not in world.arms or world.held[other] is not None:
        return
    world.sync_planning()
    query = world.query((arm,))
    if world.ik(arm, X_WE, query) is not None:
        return
    world.sync_planning().set_config({other: HOME_Q}, world.query((other,)))
    cleared = world.ik(arm, X_WE, query) is not None
    world.sync_planning()
    if not cleared:
        return
    try:
        transit(world, other, HOME_Q, world.query((other,)), f"{other} arm's way home")
    except Failure as exc:
        if exc.status == Status.TYPE3:
            raise


def reach_standoff(world: World, arm: str, X_WE: Array, distance: float,
                   away: Callable[[Array, float], Array], query: Query, what: str,
                   q_seed: Array | None = None) -> None:
    """Move to a stand-off ``away(X_WE, d)`` from X_WE (a pre-grasp, a pre-place), at the first
    d of ``distance`` times STANDOFF_FRACTIONS that has a collision-free IK solution and a path
    to it. Nothing moves until one is found; if none is, the full stand-off's failure is raised.
    """
    def attempt(f: float) -> None:
        q = solve_target(world, arm, away(X_WE, distance * f), query, what, q_seed=q_seed)
        transit(world, arm, q, query, what)

    _first_that_moves(lambda f=f: attempt(f) for f in STANDOFF_FRACTIONS)


def straight_first(world: World, arm: str, goals: Sequence[Array], query: Query | None,
                   what: str) -> None:
    """Straight-line motion to the first of ``goals`` that has a straight-line path (a retreat
    that may be shortened); raises the first goal's failure if none has."""
    _first_that_moves(lambda X=X: straight(world, arm, X, query, what) for X in goals)


def check_holding(world: World, arm: str) -> None:
    if world.held[arm] is not None:
        why = world.grip_check(arm)
        if why:
            world.drop(arm)
            raise fail3(why)


def close_on(world: World, arm: str, obj: str) -> Held:
    """Close the fingers; Type 3 unless both fingers touch ``obj``."""
    world.set_gripper(arm, 0.0, steps=160)
    left, right = world.finger_contacts(arm, obj)
    if not (left and right):
        width = world.finger_width(arm)
        raise fail3(f"grasp did not close on {obj} (finger contacts {left}/{right}, "
                    f"width {width * 100:.1f} cm)")
    X_EO = gm.inverse(world.ee_pose(arm)) @ world.object_pose(obj)
    held = Held(obj, X_EO)
    world.held[arm] = held
    return held


#: the Panda hand is symmetric under half a turn about its approach axis (E's z): the fingers
#: trade places and the grasp is the same
HALF_TURN = gm.make(np.zeros(3), gm.rot_z(np.pi))


def turned_O(angle: float) -> Array:
    """A turn about an object's own z axis (ObjectKind.turns)."""
    return gm.make(np.zeros(3), gm.rot_z(angle))


def joint7_margin(q: Array) -> float:
    """How far (rad) the last joint, which half a turn of the hand moves by pi, is from its
    limits."""
    return float(min(q[6] - Q_LOW[6], Q_HIGH[6] - q[6]))


def symmetric_grasp(world: World, arm: str, X_WG: Array) -> tuple[Array, bool]:
    """Of the grasp X_WG and its half turn (the same grasp, fingers swapped), the one whose
    IK solution (seeded by the arm's configuration now) leaves the last joint farther from its
    limits, and whether that is the half turn. A grasp closed with that joint near a limit
    cannot turn the hand that way afterwards: a carry that turns it goes round the other way,
    the whole arm swinging with the object. A hammer held top-down at the handle's centre,
    joint 7 at -2.66 rad, carried 20 cm with its yaw unchanged: joint 7 swung by 5.3 rad,
    joints 1 and 3 by 1.5 and 2.1, and the hammer turned 0.12 rad in the fingers. Of 8 such
    grasps along the handle (each then carried twice), 2 failed the approach, 2 slipped and 3
    turned 0.13-0.22 rad; closed on their half turns, all 8 held within 0.04 rad. Pick uses
    it; ReGrasp does not: a receiving hand so turned met the giver or the hammer more often
    (eval-skills regrasp_hammer: the re-grasp pose in collision in 7 of 24 trials against 3
    of 25, 12 successes against 18)."""
    q = world.ik(arm, X_WG, None)
    X_flip = X_WG @ HALF_TURN
    q_flip = world.ik(arm, X_flip, None)
    if q_flip is not None and (q is None or joint7_margin(q_flip) > joint7_margin(q)):
        return X_flip, True
    return X_WG, False


def solve_target_or_half_turn(world: World, arm: str, X_WE: Array, query: Query,
                              what: str) -> tuple[Array, Array, bool]:
    """:func:`solve_target` for X_WE or, where it has no collision-free solution, for its
    half turn about the approach axis (the same grasp, fingers swapped): the pose, its
    solution and whether it is the half turn. The plain pose's failure is the outcome where
    neither has a solution. ReGrasp uses it: unlike Pick's :func:`symmetric_grasp`, which
    turns the hand wherever that leaves the last joint more room, only where the grasp as
    sampled cannot be reached."""
    i, X, q = solve_first(world, arm, (X_WE, X_WE @ HALF_TURN), query, what)
    return X, q, i == 1


def solve_first(world: World, arm: str, poses: Iterable[Array], query: Query,
                what: str) -> tuple[int, Array, Array]:
    """:func:`solve_target` for each of ``poses`` in turn (drawn lazily): the index of the
    first with a collision-free solution, the pose and the solution. The first pose's
    failure is raised where none has one."""
    return _first_that_moves(lambda i=i, X=X: (i, X, solve_target(world, arm, X, query, what))
                             for i, X in enumerate(poses))


def hand_target(world: World, arm: str, X_WE: Array, X_EO: Array | None = None) -> Array:
    """The hand pose to command for a planned hand pose X_WE, so that the held object goes
    where the plan has it. With the plan's grasp ``X_EO`` (the object in the gripper's frame
    as the plan has it), the hand is aimed by the object's pose in the fingers now, as Place
    aims (:func:`aimed_target`); an object that turned or slid in the fingers since the
    grasp still arrives at X_WE X_EO (a nail perhaps turned about its shaft), unless no such
    hand pose has IK. Without it, or
    without IK for it: X_WE, turned half a turn about the approach axis if the hand holds
    its object so turned (Held.flipped). Aimed without this fallback, the two carries to
    Hammer Nail's strike lacked IK 14 times in 71 executions (40 trials), against 7 in 66
    unaimed."""
    h = world.held[arm]
    if h is None:
        return X_WE
    aimed = aimed_target(world, arm, X_WE, X_EO)
    return aimed if aimed is not None else _plain(world, arm, X_WE)


def _plain(world: World, arm: str, X_WE: Array) -> Array:
    h = world.held[arm]
    return X_WE @ HALF_TURN if h is not None and h.flipped else X_WE


def turned_about(axis: Array | tuple[float, ...], angle: float) -> Array:
    """The turn by ``angle`` (rad) about ``axis`` through the object frame's origin, as a
    pose in that frame (right-multiply an object pose by it)."""
    a = np.asarray(axis, dtype=float)
    return gm.make(np.zeros(3), Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix())


#: the turns about a held object's symmetry axis an aimed hand pose may take (rad), and how
#: many of them, least turned from the plan's hand first, are tried for IK after the exact aim
AIM_SPINS = np.linspace(-np.pi, np.pi, 16, endpoint=False)
AIM_SPIN_TRIES = 4


def aimed_target(world: World, arm: str, X_WE: Array, X_EO: Array | None) -> Array | None:
    """The hand pose that puts the held object at X_WE X_EO (the plan's hand pose and grasp)
    as it sits in the fingers now: X_WE X_EO inv(X_EO now); None without a grasp or where
    no such pose has IK. An object symmetric about an axis (the nail's shaft) may arrive
    turned about it: where the exact aim has no IK, the AIM_SPIN_TRIES turns (of AIM_SPINS)
    whose hand poses are turned least from the plan's (X_WE, half turned for a flipped hold)
    are tried in turn. Without them, a nail held turned about its shaft from the plan's
    grasp asked the wrist for that turn, had no IK, and went by the plan's hand pose
    (Hammer Nail v1: its top 1.1-1.7 cm from the plan's at all 3 strikes traced in one
    replay of saved plans)."""
    h = world.held[arm]
    if h is None or X_EO is None:
        return None
    X_EO_now = gm.inverse(world.ee_pose(arm)) @ world.object_pose(h.obj)
    X_WO = X_WE @ np.asarray(X_EO, dtype=float)
    aims = [X_WO @ gm.inverse(X_EO_now)]
    axis = KINDS[world.kinds[h.obj]].symmetry_axis
    if axis is not None:
        R_ref = _plain(world, arm, X_WE)[:3, :3]
        spun = [X_WO @ turned_about(axis, t) @ gm.inverse(X_EO_now) for t in AIM_SPINS]
        turns = [gm.rotation_angle(R_ref, X[:3, :3]) for X in spun]
        aims += [spun[i] for i in np.argsort(turns)[:AIM_SPIN_TRIES]]
    return next((X for X in aims if world.ik(arm, X) is not None), None)


#: turns (rad) about a held object's symmetry axis (ObjectKind.symmetry_axis) a Move may give
#: the object where the plan's hand pose has no collision-free IK solution, nearest first; an
#: object that only some turns about its z axis map onto itself gets those (ObjectKind.turns)
SPIN_ANGLES = (np.pi / 4, -np.pi / 4, np.pi / 2, -np.pi / 2, 3 * np.pi / 4, -3 * np.pi / 4,
               np.pi)


def spun_plans(world: World, arm: str, X_WE: Array, X_EO: Array | None = None) -> list[Array]:
    """The plan's hand pose X_WE, then the hand poses that put the held object at the plan's
    pose for it turned about its symmetry axis by each of SPIN_ANGLES (by ObjectKind.turns
    about its z axis for a kind without such an axis; nothing more for the others). The
    object's pose is read with the plan's grasp ``X_EO``, or the grasp as it sits now. A turn
    about the nail's shaft changes nothing a skill or predicate reads of it: Strike aims at
    its axis."""
    h = world.held[arm]
    if h is None:
        return [X_WE]
    kind = KINDS[world.kinds[h.obj]]
    if kind.symmetry_axis is not None:
        axis, angles = np.asarray(kind.symmetry_axis, dtype=float), SPIN_ANGLES
    elif kind.turns:
        axis, angles = np.array([0.0, 0.0, 1.0]), kind.turns
    else:
        return [X_WE]
    X_EO_ref = (gm.inverse(world.ee_pose(arm)) @ world.object_pose(h.obj) if X_EO is None
                else np.asarray(X_EO, dtype=float))
    X_WO = X_WE @ X_EO_ref
    return [X_WE] + [X_WO @ turned_about(axis, t) @ gm.inverse(X_EO_ref) for t in angles]


def reach_held(world: World, arm: str, X_WE: Array, X_EO: Array | None, query: Query,
               what: str) -> Array:
    """Reach the plan's hand pose X_WE, aimed by the plan's grasp (:func:`hand_target`);
    where that has no collision-free IK solution, the first of :func:`spun_plans` that has
    one (the held object turned about its symmetry axis), else X_WE's failure. Returns the
    plan pose reached, for :func:`reaim`."""
    plans = spun_plans(world, arm, X_WE, X_EO)
    chosen = plans[0]
    if len(plans) > 1 and world.ik(arm, hand_target(world, arm, chosen, X_EO), query) is None:
        chosen = next((X for X in plans[1:]
                       if world.ik(arm, hand_target(world, arm, X, X_EO), query) is not None),
                      plans[0])
    reach(world, arm, hand_target(world, arm, chosen, X_EO), query, what)
    return chosen


#: a Move aimed by the plan's grasp aims again, once, where its object arrived further than
#: this from where the plan has it: it turned or slid in the fingers on the way (m, rad)
REAIM_POS_TOL = 0.004
REAIM_ROT_TOL = 0.03


def reaim(world: World, arm: str, X_WE: Array, X_EO: Array | None, what: str) -> None:
    """After a Move to the planned hand pose X_WE, aimed by the plan's grasp ``X_EO``
    (:func:`hand_target`): where the held object lies further than REAIM_POS_TOL /
    REAIM_ROT_TOL from X_WE X_EO, the hand is aimed again by the object's pose in the
    fingers now (:func:`aimed_target`) and moved there. A correction that finds no IK (the
    plan's plain hand pose is not tried: it puts the object no nearer) or no path leaves
    the arm where it arrived (nothing moved): the Move's outcome is judged from there, as
    before; a slip on the way (Type 3) is the Move's outcome."""
    h = world.held[arm]
    if h is None or X_EO is None:
        return
    dp, dr = gm.pose_distance(world.object_pose(h.obj), X_WE @ np.asarray(X_EO, dtype=float))
    if dp <= REAIM_POS_TOL and dr <= REAIM_ROT_TOL:
        return
    aimed = aimed_target(world, arm, X_WE, X_EO)
    if aimed is None:       # no IK to aim by: the plan's plain pose would put it no nearer
        return
    try:
        reach(world, arm, aimed, world.query((arm,)), f"{what} (aimed again)")
    except Failure as exc:
        if exc.status == Status.TYPE3:      # the object slipped on the way: an outcome
            raise


def open_gripper(world: World, arm: str) -> None:
    world.set_gripper(arm, FINGER_OPEN, steps=120)


def backed_off(X_WE: Array, distance: float) -> Array:
    """X_WE moved back along its own approach axis (-z of E)."""
    return X_WE @ gm.make((0.0, 0.0, -distance))


def raised(X_WE: Array, dz: float) -> Array:
    X = X_WE.copy()
    X[2, 3] += dz
    return X


def arm_for_pose_is_free(world: World, arm: str) -> bool:
    return world.held[arm] is None


def moved(a: Array, b: Array) -> float:
    return float(np.linalg.norm(gm.position(a) - gm.position(b)))
