"""Pick / Place / Move / ReGrasp: hand-chosen parameters that succeed, and failures of the
right type (unreachable -> type1, only through an obstacle -> type2, cannot hold -> type3)."""

import numpy as np
import pytest

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.arm import HOME_Q
from gfc.sim.scene import ObjectSpec, SceneSpec, make_task_scene, on_table
from gfc.sim.world import World
from gfc.skills.base import Status
from gfc.skills.move import Move
from gfc.skills.pick import Pick, top_grasp
from gfc.skills.place import Place
from gfc.skills.regrasp import ReGrasp
from gfc.skills.scripted import HAMMER_NEAR_HEAD, HAMMER_TAIL, HANDOVER_X_WO

CUBE_TOP = top_grasp(0.0)


def _cube_scene(with_cage: bool = False) -> SceneSpec:
    objs = [ObjectSpec("cube", "cube", on_table("cube", 0.35, 0.35)),
            ObjectSpec("box", "box", on_table("box", 0.45, 0.10))]
    if with_cage:
        objs.append(ObjectSpec("caged", "cube", on_table("cube", 0.65, 0.75)))
        objs.append(ObjectSpec("cage", "cage", on_table("cage", 0.60, 0.75)))
    return SceneSpec("cube_test", 0, objs)


@pytest.fixture()
def cube_world():
    w = World(_cube_scene(with_cage=True))
    yield w
    w.close()


def test_spec_declarations():
    assert Pick.spec.params.dim == 9 and Pick.spec.params.frame == "object"
    assert Place.spec.params.frame == "target" and Move.spec.params.frame == "arm_base"
    assert ReGrasp.spec.pre == ("obj", "other_ee", "ee")
    X = top_grasp(0.01, 0.3)
    assert np.allclose(Pick.spec.params.from_vector(Pick.spec.params.to_vector(X)), X)


def test_pick_and_place_cube_succeed(cube_world):
    w = cube_world
    o = Pick.execute(w, "left", "cube", CUBE_TOP)
    assert o.ok, o
    assert pr.held_by_w(w, "cube", "left")
    assert o.object_poses["cube"][2, 3] > 0.08
    o = Place.execute(w, "left", "cube", "box", gm.make((0.0, 0.0, 0.0235)))
    assert o.ok, o
    assert pr.in_box_w(w, "cube", "box") and pr.upright_w(w, "cube")
    assert w.held["left"] is None


def test_pick_unreachable_is_type1(cube_world):
    o = Pick.execute(cube_world, "right", "caged", CUBE_TOP)  # far out of the right arm's reach
    assert o.status is Status.TYPE1 and "IK" in o.reason


def test_pick_inside_cage_is_type2(cube_world):
    o = Pick.execute(cube_world, "left", "caged", CUBE_TOP)
    assert o.status is Status.TYPE2, o


def test_pick_that_cannot_hold_is_type3(cube_world):
    # fingers close beside the cube: a grasp that cannot hold it
    o = Pick.execute(cube_world, "left", "cube", top_grasp(0.0, np.pi / 2, x=0.0, y=0.06))
    assert o.status is Status.TYPE3, o
    assert cube_world.held["left"] is None


def test_place_failures(cube_world):
    w = cube_world
    assert Place.execute(w, "left", "cube", "table", np.eye(4)).status is Status.TYPE1  # not held
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    dig = gm.make((0.5, 0.4, 0.0))  # half the cube below the table top
    assert Place.execute(w, "left", "cube", "table", dig).status is Status.TYPE1
    far = gm.make((0.85, -0.9, 0.0225))
    assert Place.execute(w, "left", "cube", "table", far).status is Status.TYPE1
    # on the table where the box stands: the cube may touch the table, nothing else
    q0 = w.arm_q("left")
    o = Place.execute(w, "left", "cube", "table", gm.make((0.45, 0.10, 0.0235)))
    assert o.status is Status.TYPE1 and "cube vs box" in o.reason, o
    assert np.max(np.abs(w.arm_q("left") - q0)) < 1e-3 and w.held["left"] is not None
    caged = gm.make((0.50, 0.75, 0.0235))
    assert Place.execute(w, "left", "cube", "table", caged).status is Status.TYPE2
    # released over the box wall from above: falls off, does not end in the box
    over_wall = gm.make((0.09, 0.0, 0.10))
    o = Place.execute(w, "left", "cube", "box", over_wall)
    assert o.status is Status.TYPE3, o


def test_move_outcomes(cube_world):
    w = cube_world
    X_BE = gm.make((0.45, 0.0, 0.3), gm.rot_x(np.pi))
    assert Move.execute(w, "left", X_BE).ok
    dp, _ = gm.pose_distance(w.X_BE("left"), X_BE)
    assert dp < 0.01
    assert Move.execute(w, "left", gm.make((1.2, 0, 0.3), gm.rot_x(np.pi))).status \
        is Status.TYPE1
    inside = gm.inverse(w.X_WB["left"]) @ gm.make((0.50, 0.75, 0.12), gm.rot_x(np.pi))
    assert Move.execute(w, "left", inside).status is Status.TYPE2


def test_timeout_and_simulator_exception_are_type3():
    with World(_cube_scene()) as w:
        w.budget.max_steps = 0
        real = w.budget

        class Tiny:  # a step budget of 5 steps for the next skill
            def __setattr__(self, k, v):
                object.__setattr__(self, k, 5 if k == "max_steps" else v)

        tiny = Tiny()
        tiny.used = real.used
        w.budget = tiny  # type: ignore[assignment]
        o = Move.execute(w, "left", gm.make((0.45, 0.0, 0.3), gm.rot_x(np.pi)))
        assert o.status is Status.TYPE3 and "budget" in o.reason
        w.budget = real
        import pybullet as pb

        pb.disconnect(w.client)
        o = Pick.execute(w, "left", "cube", CUBE_TOP)
        assert o.status is Status.TYPE3 and "exception" in o.reason


@pytest.fixture()
def handover_world():
    w = World(make_task_scene("hammer_place", 0))
    assert Pick.execute(w, "left", "hammer", HAMMER_NEAR_HEAD).ok
    X_BE = gm.inverse(w.X_WB["left"]) @ HANDOVER_X_WO @ HAMMER_NEAR_HEAD
    assert Move.execute(w, "left", X_BE).ok
    yield w
    w.close()


def test_regrasp_succeeds(handover_world):
    w = handover_world
    o = ReGrasp.execute(w, "right", "hammer", HAMMER_TAIL)
    assert o.ok, o
    assert pr.held_by_w(w, "hammer", "right") and w.held["left"] is None


def test_regrasp_failures(handover_world):
    w = handover_world
    assert ReGrasp.execute(w, "left", "hammer", HAMMER_TAIL).status is Status.TYPE1
    far = gm.make((0.6, 0.0, 0.0)) @ top_grasp(0.0)  # 0.6 m past the head: unreachable
    assert ReGrasp.execute(w, "right", "hammer", far).status is Status.TYPE1
    # from below, through the left hand holding the hammer: the gripper collides -> type1;
    # beside the handle: the fingers close on nothing -> type3
    miss = top_grasp(0.0, 0.0, x=-0.27)
    o = ReGrasp.execute(w, "right", "hammer", miss)
    assert o.status is Status.TYPE3, o
    assert w.held["left"] is not None  # the giver still holds it


def test_regrasp_blocked_is_type2():
    spec = make_task_scene("hammer_place", 0)
    # a cage standing around the receiving arm's shoulder: every way to reach goes through it
    spec.objects.append(ObjectSpec("cage", "cage", on_table("cage", 0.05, -0.40)))
    with World(spec) as w:
        assert Pick.execute(w, "left", "hammer", HAMMER_NEAR_HEAD).ok
        X_BE = gm.inverse(w.X_WB["left"]) @ HANDOVER_X_WO @ HAMMER_NEAR_HEAD
        assert Move.execute(w, "left", X_BE).ok
        o = ReGrasp.execute(w, "right", "hammer", HAMMER_TAIL)
        assert o.status is Status.TYPE2, o


def test_collision_checks_model_a_holding_hand_closed(cube_world):
    """A hand that holds something is checked at its opening, closed on what it holds; an
    empty hand open. Placed 2 cm off the box's centre, towards a wall, the cube's fingers
    clear the wall closed (success); checked fully open, a finger would be in the wall and
    the descent blocked (type 2), as it was when every hand was checked open."""
    from gfc.sim.arm import FINGER_OPEN

    w = cube_world
    assert w.sync_planning().arms["left"].fingers == FINGER_OPEN
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    kin = w.sync_planning().arms["left"]
    assert abs(kin.fingers - w.finger_width("left") / 2) < 1e-9 and kin.fingers < 0.03
    o = Place.execute(w, "left", "cube", "box", gm.make((0.0, 0.02, 0.0235)))
    assert o.ok, o
    assert w.sync_planning().arms["left"].fingers == FINGER_OPEN


def test_eval_skills_place_and_move_candidates_by_geometry(cube_world):
    """eval-skills' Place and Move choice, by geometry alone: a placement on the box or out of
    reach is not clear, one on free table is; a carry that puts the cube into the table or
    into the box is not clear, one above them is."""
    from gfc.data.evaluate import move_clear, place_clear

    w = cube_world
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    free = gm.make((0.30, 0.45, 0.0235))
    assert place_clear(w, "left", "cube", "table", free) == (True, True)
    assert place_clear(w, "left", "cube", "table", gm.make((0.45, 0.10, 0.0235)))[0] is False
    assert place_clear(w, "left", "cube", "table", gm.make((0.85, -0.9, 0.0225))) == \
        (False, False)
    assert Place.execute(w, "left", "cube", "table", free).ok
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    X_BW = gm.inverse(w.X_WB["left"])
    X_EO = w.held["left"].X_EO

    def carry_to(p):           # the gripper pose in B that puts the cube's frame at p in W
        return X_BW @ gm.make(p) @ gm.inverse(X_EO)

    assert move_clear(w, "left", carry_to((0.35, 0.35, 0.25))) == (True, True)
    assert move_clear(w, "left", carry_to((0.35, 0.35, 0.005)))[0] is False   # in the table
    assert move_clear(w, "left", carry_to((0.45, 0.10, 0.03)))[0] is False    # in the box
    assert move_clear(w, "left", carry_to((0.45, 0.10, 0.25)))[0] is True     # over it


def test_place_sets_the_object_down_as_it_sits_in_the_fingers_now(cube_world):
    # the grasp recorded at the pick is 0.2 rad off the cube's pose in the fingers now (as a
    # grasp that turned on a carry, within the grip check's tolerance): the cube still lands
    # at the commanded yaw, not 0.2 rad off it
    from gfc.sim.world import Held

    w = cube_world
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    h = w.held["left"]
    w.held["left"] = Held(h.obj, gm.make((0.0, 0.0, 0.0), gm.rot_z(0.2)) @ h.X_EO)
    yaw = 0.3
    o = Place.execute(w, "left", "cube", "table", gm.make((0.35, 0.35, 0.0235), gm.rot_z(yaw)))
    assert o.ok, o
    d = (gm.yaw_of(w.object_pose("cube")) - yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4
    assert abs(d) < 0.05, d


def test_a_move_with_the_plans_grasp_puts_the_object_where_the_plan_has_it(cube_world):
    # the plan's grasp is 0.2 rad (about the gripper's axis) and 1 cm off the cube's pose in
    # the fingers now, as an object that turned in the fingers since the plan's grasp: aimed
    # by the plan's grasp, the cube arrives where the plan has it (X_WE X_EO); aimed by the
    # hand pose alone, 0.2 rad off it, until aimed again
    from gfc.skills.motion import reaim
    from gfc.skills.place import in_hand

    w = cube_world
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    X_EO_plan = gm.make((0.01, 0.0, 0.0), gm.rot_z(0.2)) @ in_hand(w, "left", "cube")
    X_BE = gm.make((0.45, 0.0, 0.3), gm.rot_z(0.4) @ gm.rot_x(np.pi))
    X_WE = w.X_WB["left"] @ X_BE
    assert Move.execute(w, "left", X_BE, X_EO_plan).ok
    dp, dr = gm.pose_distance(w.object_pose("cube"), X_WE @ X_EO_plan)
    assert dp < 0.01 and dr < 0.05, (dp, dr)
    assert Move.execute(w, "left", X_BE).ok
    dp, dr = gm.pose_distance(w.object_pose("cube"), X_WE @ X_EO_plan)
    assert dr > 0.15, dr
    # arrived off (as an object that turned in the fingers on the way): aimed again, once
    reaim(w, "left", X_WE, X_EO_plan, "move")
    dp, dr = gm.pose_distance(w.object_pose("cube"), X_WE @ X_EO_plan)
    assert dp < 0.01 and dr < 0.05, (dp, dr)
    # a plan's grasp whose aimed hand pose has no IK (1 m off): the plan's hand pose instead
    far = gm.make((0.0, 0.0, 1.0)) @ in_hand(w, "left", "cube")
    assert Move.execute(w, "left", X_BE, far).ok
    dp, dr = gm.pose_distance(w.ee_pose("left"), X_WE)
    assert dp < 0.01 and dr < 0.05, (dp, dr)


def test_eval_skills_pick_candidates_by_geometry(cube_world):
    """eval-skills' Pick choice, by the planner's Pick factors alone: a grasp from above is
    clear and reached; one with its fingers beside the cube (nothing between them), one from
    below (the hand in the table) are not clear; the caged cube is out of the right arm's
    reach; a cube in the box grasped with the open fingers in the box's walls is not clear."""
    from gfc.data.evaluate import pick_clear

    w = cube_world
    assert pick_clear(w, "left", "cube", CUBE_TOP) == (True, True)
    assert pick_clear(w, "left", "cube", top_grasp(0.0, np.pi / 2, x=0.0, y=0.06))[0] is False
    below = gm.make((0.0, 0.0, 0.0), gm.rot_x(np.pi)) @ CUBE_TOP
    assert pick_clear(w, "left", "cube", below)[0] is False
    assert pick_clear(w, "right", "caged", CUBE_TOP)[1] is False
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    assert Place.execute(w, "left", "cube", "box", gm.make((0.0, 0.0, 0.0235))).ok
    # in the box (14 cm inside): the open fingers across the box reach its walls, along
    # its diagonal they do not
    assert pick_clear(w, "left", "cube", CUBE_TOP)[0] is False
    assert pick_clear(w, "left", "cube", top_grasp(0.0, np.pi / 4)) == (True, True)


def test_a_symmetric_pick_leaves_joint_7_room_and_the_moves_turn_with_it():
    # the hammer picked top-down at its centre with the hand yawed so that joint 7 would close
    # near its limit: the plan's executor closes on the half turn (the same grasp, fingers
    # swapped) instead, and a Move to the plan's hand pose, made for the grasp as commanded,
    # still puts the hammer where the plan has it
    from gfc.skills.motion import joint7_margin

    w = World(SceneSpec("sym", 0, [ObjectSpec("hammer", "hammer",
                                              on_table("hammer", 0.5, 0.3, yaw=0.3))]))
    try:
        w.settle(30)
        X_OG = top_grasp(0.003, np.pi)
        q = w.ik("left", w.object_pose("hammer") @ X_OG)
        assert q is not None and joint7_margin(q) < 0.5           # the premise
        assert Pick.execute(w, "left", "hammer", X_OG, symmetric=True).ok
        assert w.held["left"].flipped and joint7_margin(w.arm_q("left")) > 1.0
        X_WE = gm.make((0.5, 0.1, 0.35), gm.rot_z(0.3 + np.pi) @ gm.rot_x(np.pi))
        o = Move.execute(w, "left", gm.inverse(w.X_WB["left"]) @ X_WE)
        assert o.ok, o
        dp, dr = gm.pose_distance(w.object_pose("hammer"), X_WE @ gm.inverse(X_OG))
        assert dp < 0.015 and dr < 0.06, (dp, dr)
    finally:
        w.close()


def test_reaim_passes_on_a_slip_and_keeps_quiet_where_nothing_moved(cube_world, monkeypatch):
    # the correction's own failures: no path (nothing moved) leaves the Move as it was; a
    # slip on the way (Type 3) is an outcome and reaches the caller
    from gfc.skills import motion
    from gfc.skills.base import Failure, fail2, fail3

    w = cube_world
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    X_WE = w.ee_pose("left")
    off = gm.make((0.0, 0.0, 0.0), gm.rot_z(0.2)) @ gm.inverse(X_WE) \
        @ w.object_pose("cube")

    def no_path(*a, **k):
        raise fail2("motion to the move pose: no path")

    def slips(*a, **k):
        raise fail3("cube slipped in the left gripper")

    monkeypatch.setattr(motion, "reach", no_path)
    motion.reaim(w, "left", X_WE, off, "move")
    monkeypatch.setattr(motion, "reach", slips)
    with pytest.raises(Failure, match="slipped"):
        motion.reaim(w, "left", X_WE, off, "move")


def test_symmetric_kinds_map_onto_themselves_under_their_turns():
    # ObjectKind.turns: the kind's parts (in O) are the same boxes after each of its turns
    # about O's z axis; the hammer's and the mug's are not after half a turn
    from gfc.compose.spatial import part_boxes_O
    from gfc.sim.objects import KINDS
    from gfc.skills.motion import turned_O

    def boxes(kind, turn):
        out = []
        for X, h in part_boxes_O(kind):
            Y = turn @ X
            # a box's extents as seen along O's axes (the turns are about z)
            ext = np.abs(Y[:3, :3]) @ np.asarray(h, dtype=float)
            out.append((tuple(np.round(gm.position(Y), 6)), tuple(np.round(ext, 6))))
        return sorted(out)

    flagged = {k.name: k for k in KINDS.values() if k.turns}
    assert set(flagged) >= {"lid", "cube", "nail"}
    assert len(flagged["nail"].turns) == 3 and len(flagged["lid"].turns) == 1
    for k in flagged.values():
        for angle in k.turns:
            assert boxes(k, turned_O(angle)) == boxes(k, np.eye(4)), (k.name, angle)
    assert boxes(KINDS["lid"], turned_O(np.pi / 2)) != boxes(KINDS["lid"], np.eye(4))
    for name in ("hammer", "mug_pink"):
        assert boxes(KINDS[name], turned_O(np.pi)) != boxes(KINDS[name], np.eye(4)), name


def test_place_sets_a_symmetric_object_down_turned_where_the_planned_one_has_no_ik(
        cube_world, monkeypatch):
    # the release pose as planned is refused (as one without IK): the cube, which half a turn
    # maps onto itself, is set down so turned, the hand half a turn away; a kind without that
    # symmetry, and a cube refused every way, fail with the planned placement's reason
    import dataclasses

    from gfc.sim.objects import KINDS
    from gfc.skills import motion, place
    from gfc.skills.base import Failure, fail1
    from gfc.skills.motion import turned_O

    w = cube_world
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    X_TO = gm.make((0.40, 0.30, 0.0235), gm.rot_z(0.3))
    X_WE_plain = X_TO @ gm.inverse(place.in_hand(w, "left", "cube"))
    real = motion.solve_target
    refused = []

    def refuse_plain(world, arm, X_WE, query, what, q_seed=None):
        if gm.pose_distance(X_WE, X_WE_plain)[0] < 1e-6 and \
                gm.pose_distance(X_WE, X_WE_plain)[1] < 1e-6:
            refused.append(what)
            raise fail1(f"no IK for the {what} pose")
        return real(world, arm, X_WE, query, what, q_seed)

    monkeypatch.setattr(motion, "solve_target", refuse_plain)
    X_WO, q = place.place_pose(w, "left", "cube", "table", X_TO)
    assert refused == ["place"] and q is not None
    assert np.allclose(X_WO, X_TO @ turned_O(np.pi))
    # the hand half a turn about its approach axis from the planned one
    X_WE = X_WO @ gm.inverse(place.in_hand(w, "left", "cube"))
    assert gm.pose_distance(X_WE, X_WE_plain)[0] < 0.02
    assert abs(gm.pose_distance(X_WE, X_WE_plain)[1] - np.pi) < 0.05
    cube = KINDS["cube"]
    monkeypatch.setitem(place.KINDS, "cube", dataclasses.replace(cube, turns=()))
    with pytest.raises(Failure, match="no IK for the place pose"):
        place.place_pose(w, "left", "cube", "table", X_TO)
    monkeypatch.setitem(place.KINDS, "cube", cube)
    monkeypatch.setattr(motion, "solve_target",
                        lambda *a, **k: (_ for _ in ()).throw(fail1("no IK for the place pose")))
    with pytest.raises(Failure, match="no IK for the place pose"):
        place.place_pose(w, "left", "cube", "table", X_TO)
    # executed: the cube lands on the table, turned, with the planned one refused
    monkeypatch.setattr(motion, "solve_target", refuse_plain)
    o = Place.execute(w, "left", "cube", "table", X_TO)
    assert o.ok, o
    assert gm.pose_distance(w.object_pose("cube"), X_TO @ turned_O(np.pi))[0] < 0.02


def test_regrasp_turns_the_hand_half_a_turn_where_the_sampled_grasp_has_no_solution(
        handover_world, monkeypatch):
    # the re-grasp pose as sampled is refused (as one without IK): the receiving hand takes
    # the same grasp with its fingers swapped, and the hand-over succeeds; refused both ways,
    # the sampled pose's failure is the outcome
    from gfc.skills import motion
    from gfc.skills.base import fail1

    w = handover_world
    X_WG = w.object_pose("hammer") @ HAMMER_TAIL
    real = motion.solve_target

    def refuse_plain(world, arm, X_WE, query, what, q_seed=None):
        dp, dr = gm.pose_distance(X_WE, X_WG)
        if what == "re-grasp" and dp < 1e-6 and dr < 1e-6:
            raise fail1("no IK for the re-grasp pose")
        return real(world, arm, X_WE, query, what, q_seed)

    monkeypatch.setattr(motion, "solve_target", lambda *a, **k: (_ for _ in ()).throw(
        fail1("no IK for the re-grasp pose")))
    o = ReGrasp.execute(w, "right", "hammer", HAMMER_TAIL)
    assert o.status is Status.TYPE1 and "no IK for the re-grasp pose" in o.reason, o
    assert w.held["left"] is not None and w.held["right"] is None
    monkeypatch.setattr(motion, "solve_target", refuse_plain)
    o = ReGrasp.execute(w, "right", "hammer", HAMMER_TAIL)
    assert o.ok, o
    assert w.held["right"].flipped and w.held["left"] is None
    X_GE = gm.inverse(X_WG) @ w.ee_pose("right")       # the hand half a turn from X_WG
    dp, dr = gm.pose_distance(X_GE, motion.HALF_TURN)
    assert dp < 0.02 and dr < 0.1, (dp, dr)


def test_a_symmetric_pick_takes_the_other_half_turn_where_its_choice_has_no_solution(
        cube_world, monkeypatch):
    from gfc.skills import motion
    from gfc.skills.base import fail1

    w = cube_world
    grasp = top_grasp(0.0, np.pi / 4)
    X_WG = w.object_pose("cube") @ grasp
    X_first, flipped_first = motion.symmetric_grasp(w, "left", X_WG)
    real = motion.solve_target

    def refuse_first(world, arm, X_WE, query, what, q_seed=None):
        dp, dr = gm.pose_distance(X_WE, X_first)
        if what == "grasp" and dp < 1e-6 and dr < 1e-6:
            raise fail1("no IK for the grasp pose")
        return real(world, arm, X_WE, query, what, q_seed)

    monkeypatch.setattr(motion, "solve_target", refuse_first)
    o = Pick.execute(w, "left", "cube", grasp, symmetric=True)
    assert o.ok, o
    assert w.held["left"].flipped is (not flipped_first)
    dp, dr = gm.pose_distance(gm.inverse(X_first) @ w.ee_pose("left"), motion.HALF_TURN)
    assert dr < 0.1, dr


def test_a_symmetric_pick_takes_the_grasp_on_the_turned_object_where_neither_half_turn_can(
        cube_world, monkeypatch):
    # both half turns of the planned grasp are refused: the Pick closes on the same grasp of
    # the cube turned a quarter; refused every way, the planned grasp's failure is the
    # outcome
    from gfc.sim.objects import KINDS
    from gfc.skills import motion
    from gfc.skills.base import fail1
    from gfc.skills.pick import grasp_solution

    w = cube_world
    grasp = top_grasp(0.0, np.pi / 4)
    X_WO = w.object_pose("cube")
    X_WG = X_WO @ grasp
    real = motion.solve_target

    def refuse(poses):
        def solve(world, arm, X_WE, query, what, q_seed=None):
            if what == "grasp" and any(max(gm.pose_distance(X_WE, X)) < 1e-6 for X in poses):
                raise fail1("no IK for the grasp pose")
            return real(world, arm, X_WE, query, what, q_seed)
        return solve

    monkeypatch.setattr(motion, "solve_target", refuse([X_WG, X_WG @ motion.HALF_TURN]))
    X, q, _ = grasp_solution(w, "left", "cube", X_WO, grasp, w.query(("left",)))
    # a grasp from above at the centre: the cube's half turn is the hand's (refused), so the
    # quarter turn it is
    quarter = motion.turned_O(KINDS["cube"].turns[1])
    assert any(max(gm.pose_distance(X, X_WO @ quarter @ grasp @ T)) < 1e-6
               for T in (np.eye(4), motion.HALF_TURN))
    everything = [X_WO @ motion.turned_O(a) @ grasp @ T for a in (0.0, *KINDS["cube"].turns)
                  for T in (np.eye(4), motion.HALF_TURN)]
    monkeypatch.setattr(motion, "solve_target", refuse(everything))
    o = Pick.execute(w, "left", "cube", grasp, symmetric=True)
    assert o.status is Status.TYPE1 and o.reason == "no IK for the grasp pose", o
    monkeypatch.setattr(motion, "solve_target", refuse([X_WG, X_WG @ motion.HALF_TURN]))
    o = Pick.execute(w, "left", "cube", grasp, symmetric=True)
    assert o.ok, o


def _hold_constraints(w: World) -> int:
    """Constraints in the world beyond each hand's finger gear."""
    import pybullet as pb

    return pb.getNumConstraints(physicsClientId=w.client) - len(w.arms)


def test_firm_hold_fixes_a_verified_grasp_until_the_fingers_open():
    import pybullet as pb

    with pytest.raises(ValueError, match="unknown hold 'glue'"):
        World(_cube_scene(), hold="glue")
    with World(_cube_scene(), hold="firm") as w:
        assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
        h = w.held["left"]
        assert h is not None and h.constraint is not None and _hold_constraints(w) == 1
        assert w.grip_check("left") == ""
        # the grip check still measures where the object is under a firm hold
        X = w.object_pose("cube")
        p, q = gm.to_pybullet(gm.make((0.0, 0.0, 0.05)) @ X)
        pb.resetBasePositionAndOrientation(w.objects["cube"], p, q, physicsClientId=w.client)
        assert "slipped" in w.grip_check("left")
        p, q = gm.to_pybullet(X)
        pb.resetBasePositionAndOrientation(w.objects["cube"], p, q, physicsClientId=w.client)
        o = Place.execute(w, "left", "cube", "box", gm.make((0.0, 0.0, 0.0235)))
        assert o.ok, o
        assert _hold_constraints(w) == 0 and pr.in_box_w(w, "cube", "box")
    with World(_cube_scene(), hold="firm") as w:   # a grasp that does not hold gets none
        assert Pick.execute(w, "left", "cube", top_grasp(0.0, np.pi / 2, y=0.06)).status \
            is Status.TYPE3
        assert _hold_constraints(w) == 0
    with World(_cube_scene()) as w:      # the friction hold never adds one
        assert w.hold == "friction"
        assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
        assert w.held["left"].constraint is None and _hold_constraints(w) == 0  # type: ignore


def test_firm_hold_passes_from_the_giver_to_the_receiver():
    with World(make_task_scene("hammer_place", 0), hold="firm") as w:
        assert Pick.execute(w, "left", "hammer", HAMMER_NEAR_HEAD).ok
        X_BE = gm.inverse(w.X_WB["left"]) @ HANDOVER_X_WO @ HAMMER_NEAR_HEAD
        assert Move.execute(w, "left", X_BE).ok
        assert w.held["left"].constraint is not None  # type: ignore[union-attr]
        o = ReGrasp.execute(w, "right", "hammer", HAMMER_TAIL)
        assert o.ok, o
        assert w.held["left"] is None and _hold_constraints(w) == 1
        assert w.held["right"].constraint is not None  # type: ignore[union-attr]


def test_an_idle_arm_in_the_way_of_a_move_goes_home_first(cube_world):
    w = cube_world
    X_WE = gm.make((0.45, 0.0, 0.25), gm.rot_x(np.pi))   # between the two bases
    assert Move.execute(w, "left", gm.inverse(w.X_WB["left"]) @ X_WE).ok
    q_left = w.arm_q("left")
    # the right hand to the very spot the idle left hand holds: the left goes home first
    o = Move.execute(w, "right", gm.inverse(w.X_WB["right"]) @ X_WE)
    assert o.ok, o
    assert gm.pose_distance(w.ee_pose("right"), X_WE)[0] < 0.01
    assert np.max(np.abs(w.arm_q("left") - HOME_Q)) < 0.05
    assert np.max(np.abs(q_left - HOME_Q)) > 0.3
    # an arm that holds something is never moved out of the way
    assert Pick.execute(w, "left", "cube", CUBE_TOP).ok
    X_WE = gm.make((0.40, 0.05, 0.30), gm.rot_x(np.pi))
    assert Move.execute(w, "left", gm.inverse(w.X_WB["left"]) @ X_WE).ok
    q_left = w.arm_q("left")
    o = Move.execute(w, "right", gm.inverse(w.X_WB["right"]) @ X_WE)
    assert o.status is Status.TYPE1 and "left" in o.reason, o
    assert np.max(np.abs(w.arm_q("left") - q_left)) < 0.02
    assert pr.held_by_w(w, "cube", "left")


class _HeldNail:
    """Just what the aim reads of a world: a left hand at X_WE holding a nail at X_WO, and
    an IK that solves the poses ``solvable(X)`` accepts."""

    def __init__(self, X_WE, X_WO, solvable=lambda X: True):
        from gfc.sim.world import Held

        self.X_WE, self.X_WO, self.solvable = X_WE, X_WO, solvable
        self.held = {"left": Held("nail", gm.inverse(X_WE) @ X_WO)}
        self.kinds = {"nail": "nail"}

    def ee_pose(self, arm):
        return self.X_WE

    def object_pose(self, obj):
        return self.X_WO

    def ik(self, arm, X, query=None):
        return np.zeros(7) if self.solvable(X) else None

    def query(self, arms):
        return None


def test_a_nail_is_aimed_modulo_a_turn_about_its_shaft(monkeypatch):
    # the nail sits in the fingers a quarter turn about its shaft from the plan's grasp. The
    # exact aim turns the wrist a quarter turn; where that has no IK, the aim puts the shaft
    # where the plan has it with the hand as the plan has it
    from gfc.skills import motion

    X_EO_plan = gm.make((0.0, 0.0, 0.03), gm.rot_y(np.pi / 2))  # across the fingers
    X_EO_now = X_EO_plan @ gm.make((0.0, 0.0, 0.004), gm.rot_z(np.pi / 2))
    X_WE_now = gm.make((0.5, 0.1, 0.3), gm.rot_x(np.pi))
    X_WE_plan = gm.make((0.45, 0.2, 0.25), gm.rot_z(0.3) @ gm.rot_x(np.pi))
    exact = X_WE_plan @ X_EO_plan @ gm.inverse(X_EO_now)
    assert gm.pose_distance(exact, X_WE_plan)[1] > 1.4                # the premise
    w = _HeldNail(X_WE_now, X_WE_now @ X_EO_now)
    assert np.allclose(motion.aimed_target(w, "left", X_WE_plan, X_EO_plan), exact)
    w.solvable = lambda X: gm.pose_distance(X, X_WE_plan)[1] < 1.0   # the wrist's limit
    aimed = motion.aimed_target(w, "left", X_WE_plan, X_EO_plan)
    X_arrived, X_planned = aimed @ X_EO_now, X_WE_plan @ X_EO_plan   # the nail's poses
    assert np.allclose(X_arrived[:3, 3], X_planned[:3, 3])            # the same shaft
    assert np.allclose(X_arrived[:3, 2], X_planned[:3, 2])
    assert gm.pose_distance(aimed, X_WE_plan)[1] < np.deg2rad(3)
    w.solvable = lambda X: False
    assert motion.aimed_target(w, "left", X_WE_plan, X_EO_plan) is None
    # arrived 2 cm off, and no IK to aim by: aimed again, nothing moves (no plain fallback)
    reached = []
    monkeypatch.setattr(motion, "reach", lambda *a, **k: reached.append(a))
    off = _HeldNail(X_WE_plan, gm.make((0.02, 0.0, 0.0)) @ X_WE_plan @ X_EO_plan,
                    solvable=lambda X: False)
    motion.reaim(off, "left", X_WE_plan, X_EO_plan, "move")
    assert not reached
    off.solvable = lambda X: True
    motion.reaim(off, "left", X_WE_plan, X_EO_plan, "move")
    assert len(reached) == 1
