"""Strike, Pour, Push, Pull: hand-chosen parameters that succeed, and typed failures."""

import numpy as np
import pytest

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.objects import KINDS, MUG_RADIUS
from gfc.sim.scene import ObjectSpec, SceneSpec, on_table
from gfc.sim.world import World
from gfc.skills.base import Status
from gfc.skills.move import Move
from gfc.skills.pick import Pick, top_grasp
from gfc.skills.pour import Pour
from gfc.skills.push_pull import Pull, Push
from gfc.skills.scripted import HAMMER_TAIL
from gfc.skills.strike import Strike

FACE_DOWN = np.column_stack([(1, 0, 0), (0, 0, 1), (0, -1, 0)]).astype(float)


def _strike_world() -> World:
    s = SceneSpec("strike_test", 0, [
        ObjectSpec("brick", "brick", on_table("brick", 0.5, -0.15)),
        ObjectSpec("nail", "nail", on_table("nail", 0.5, -0.15, z0=0.06)),
        ObjectSpec("hammer", "hammer", on_table("hammer", 0.55, -0.55))])
    w = World(s)
    assert Pick.execute(w, "right", "hammer", HAMMER_TAIL).ok
    return w


def _hammer_above_nail(w: World, dz: float, dx: float = 0.0):
    top = pr.feature_point("nail", "top", w.object_pose("nail"))
    p = top + np.array([dx, 0, dz]) - FACE_DOWN @ KINDS["hammer"].point_O("face")
    X_WO = gm.make(p, FACE_DOWN)
    return Move.execute(w, "right", gm.inverse(w.X_WB["right"]) @ X_WO
                        @ gm.inverse(w.held["right"].X_EO))


def test_strike_succeeds_when_aligned():
    with _strike_world() as w:
        assert _hammer_above_nail(w, 0.05).ok
        assert pr.head_aligned(w.object_pose("hammer"), w.object_pose("nail"))[0]
        o = Strike.execute(w, "right")
        assert o.ok, o
        assert pr.struck_w(w)


def test_strike_misaligned_is_type1():
    with _strike_world() as w:
        assert _hammer_above_nail(w, 0.05, dx=0.06).ok
        o = Strike.execute(w, "right")
        assert o.status is Status.TYPE1 and "off the nail" in o.reason
        assert not pr.struck_w(w)
        assert Strike.execute(w, "left").status is Status.TYPE1  # holds no hammer


def test_strike_miss_names_what_the_arm_met(monkeypatch):
    """A miss reports what the striking arm or the hammer touched on the way down (here the
    execution is made to report the forearm on the table and no hit)."""
    with _strike_world() as w:
        assert _hammer_above_nail(w, 0.05).ok
        seen = {}

        def fake(self, paths, *a, watch=(), **kw):
            seen["watch"] = watch
            return {("right", "table")}

        monkeypatch.setattr(World, "execute_path", fake)
        o = Strike.execute(w, "right")
    assert o.status is Status.TYPE3
    assert o.reason == "the hammer head did not hit the nail (right met table)"
    assert ("hammer", "nail") in seen["watch"] and ("hammer", "brick") in seen["watch"]


def _pour_world() -> World:
    s = SceneSpec("pour_test", 0, [
        ObjectSpec("mug_pink", "mug_pink", on_table("mug_pink", 0.45, 0.35, np.pi * 0.75)),
        ObjectSpec("mug_green", "mug_green", on_table("mug_green", 0.5, 0.0, np.pi))])
    w = World(s)
    handle = np.array([MUG_RADIUS + 0.02, 0, 0.045]) - KINDS["mug_pink"].com
    G = gm.make(handle, np.column_stack([(0, 0, 1), (0, 1, 0), (-1, 0, 0)]).astype(float)
                @ gm.rot_y(-np.pi / 4))
    assert Pick.execute(w, "left", "mug_pink", G).ok
    return w


# 7.5 cm beside the target's axis, no 120° tilt can reach (the lip lies 2.3 cm behind the
# opening): a steeper tilt's lip does (3.2 or 3.9 cm behind)
@pytest.mark.parametrize("offset, expect", [(0.0, Status.SUCCESS), (0.05, Status.SUCCESS),
                                            (0.075, Status.SUCCESS), (0.25, Status.TYPE1)])
def test_pour(offset, expect):
    with _pour_world() as w:
        op = KINDS["mug_pink"].point_O("opening")
        b = pr.feature_point("mug_green", "opening", w.object_pose("mug_green"))
        R = gm.rot_z(np.pi * 0.75)
        X_WO = gm.make(b + np.array([0, offset, 0.12]) - R @ op, R)
        assert Move.execute(w, "left", gm.inverse(w.X_WB["left"]) @ X_WO
                            @ gm.inverse(w.held["left"].X_EO)).ok
        o = Pour.execute(w, "left", "mug_pink", "mug_green")
        assert o.status is expect, o
        assert pr.poured_w(w, "mug_pink", "mug_green") == (expect is Status.SUCCESS)


def _hook_world() -> World:
    s = SceneSpec("hook_test", 0, [ObjectSpec("hook", "hook", on_table("hook", 0.35, 0.55)),
                                   ObjectSpec("cube", "cube", on_table("cube", 0.65, 0.25))])
    w = World(s)
    assert Pick.execute(w, "left", "hook", top_grasp(0.0, 0.0, x=-0.1)).ok
    return w


def _hook_params(w: World, radial_back: float, r: float, lateral: float = 0.045):
    c = gm.inverse(w.X_WB["left"]) @ w.object_pose("cube")
    th = float(np.arctan2(c[1, 3], c[0, 3]))
    u, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    p = c[:2, 3] - u * radial_back - n * lateral
    return np.array([p[0], p[1], r, th]), u


def _radial(w: World, X0) -> float:
    c0 = gm.inverse(w.X_WB["left"]) @ X0
    c1 = gm.inverse(w.X_WB["left"]) @ w.object_pose("cube")
    u = c0[:2, 3] / np.linalg.norm(c0[:2, 3])
    return float((c1[:2, 3] - c0[:2, 3]) @ u)


def test_pull_brings_the_cube_closer():
    with _hook_world() as w:
        X0 = w.object_pose("cube")
        params, _ = _hook_params(w, 0.0565, 0.15)  # hook bar just beyond the cube
        o = Pull.execute(w, "left", "hook", "cube", params)
        assert o.ok, o
        assert _radial(w, X0) < -0.08
        assert pr.on_table_w(w, "cube")


def test_push_sends_the_cube_away():
    with _hook_world() as w:
        X0 = w.object_pose("cube")
        params, _ = _hook_params(w, 0.1535, 0.10)  # hook bar just before the cube
        o = Push.execute(w, "left", "hook", "cube", params)
        assert o.ok, o
        assert _radial(w, X0) > 0.04


def test_hook_failures():
    with _hook_world() as w:
        params, _ = _hook_params(w, 0.0565, 0.15, lateral=0.25)  # bar misses the cube
        assert Pull.execute(w, "left", "hook", "cube", params).status is Status.TYPE1
        assert Push.execute(w, "left", "hook", "cube", np.array([1.3, 0.0, 0.1, 0.0])).status \
            is Status.TYPE1  # unreachable
        assert Pull.execute(w, "right", "hook", "cube", params).status is Status.TYPE1


def test_eval_skills_hook_candidates_keep_off_the_object():
    """eval-skills' Push / Pull choice: a candidate that sets the hook down on the cube is not
    clear, one with the bar beyond the cube is; the first clear and reached one is taken."""
    from gfc.data.evaluate import choose_candidate, hook_clear

    with _hook_world() as w:
        beyond, _ = _hook_params(w, 0.0565, 0.15)
        on_cube, _ = _hook_params(w, 0.0, 0.15, lateral=0.0)
        far = np.array([1.3, 0.0, 0.1, 0.0])
        checks = [hook_clear(w, "left", "hook", "cube", p) for p in (on_cube, far, beyond)]
        assert checks == [(False, True), (False, False), (True, True)]
        assert choose_candidate(checks) == 2
        assert choose_candidate(checks[:2]) == 0
        assert choose_candidate(checks[1:2]) == 0
        assert Pull.execute(w, "left", "hook", "cube", on_cube).status is Status.TYPE1


def test_a_nail_turned_about_its_shaft_is_still_held():
    """The grip check counts a turn of the nail about its own axis as no slip (its tip and top
    lie on that axis), a tilt of the axis as one; the hook's turn about its z is a slip."""
    with _strike_world() as w:
        side = gm.make((0.0, 0.0, 0.0), gm.rot_y(np.pi / 2))   # from the side, on the shaft
        o = Pick.execute(w, "left", "nail", side)
        assert o.ok, o
        h = w.held["left"]
        X_EO = h.X_EO
        assert w.grip_check("left") == ""
        h.X_EO = X_EO @ gm.make((0, 0, 0), gm.rot_z(0.6))       # as if grasped turned 0.6 rad
        assert w.grip_check("left") == ""
        h.X_EO = X_EO @ gm.make((0, 0, 0), gm.rot_x(0.3))       # the axis tilted 0.3 rad
        assert "slipped" in w.grip_check("left") and "rad of its axis" in w.grip_check("left")
    with _hook_world() as w:                                    # the hook has no such axis
        h = w.held["left"]
        h.X_EO = h.X_EO @ gm.make((0, 0, 0), gm.rot_z(0.6))
        assert "slipped" in w.grip_check("left") and "axis" not in w.grip_check("left")


def test_a_move_turns_the_nail_about_its_shaft_where_the_planned_hand_pose_has_no_solution(
        monkeypatch):
    """The plan's hand pose for the carried nail is refused (as one without a collision-free
    IK solution): the Move puts the nail at the plan's pose turned about its shaft, its tip
    and top where the plan has them; the hammer, which has no such axis, has no turned
    poses. The aim's own turns of the nail, tried where its exact aim has no IK, are
    switched off here (they are tested in test_skills_basic)."""
    from gfc.skills import motion

    monkeypatch.setattr(motion, "AIM_SPIN_TRIES", 0)
    with _strike_world() as w:
        side = gm.make((0.0, 0.0, 0.0), gm.rot_y(np.pi / 2))
        assert Pick.execute(w, "left", "nail", side).ok
        X_EO = w.held["left"].X_EO
        X_WO_plan = gm.make((0.45, 0.15, 0.25))
        X_WE_plan = X_WO_plan @ gm.inverse(X_EO)
        refused = motion.hand_target(w, "left", X_WE_plan, X_EO)
        real = w.ik

        def ik(arm, X_WE, query=None, q_seed=None, **kw):
            if max(gm.pose_distance(X_WE, refused)) < 1e-6 or \
                    max(gm.pose_distance(X_WE, X_WE_plan)) < 1e-6:
                return None
            return real(arm, X_WE, query, q_seed, **kw)

        monkeypatch.setattr(w, "ik", ik)
        plans = motion.spun_plans(w, "left", X_WE_plan, X_EO)
        assert len(plans) == 1 + len(motion.SPIN_ANGLES)
        o = Move.execute(w, "left", gm.inverse(w.X_WB["left"]) @ X_WE_plan, X_EO)
        assert o.ok, o
        X_WO = w.object_pose("nail")
        for name in ("tip", "top"):
            d = np.linalg.norm(pr.feature_point("nail", name, X_WO)
                               - pr.feature_point("nail", name, X_WO_plan))
            assert d < 0.01, (name, d)
        assert gm.pose_distance(X_WO, X_WO_plan)[1] > 0.5      # turned about the shaft
        X_BE_hammer = gm.inverse(w.X_WB["right"]) @ w.ee_pose("right")
        X_BE_hammer[2, 3] += 0.1
        target = w.X_WB["right"] @ X_BE_hammer
        assert len(motion.spun_plans(w, "right", target)) == 1
