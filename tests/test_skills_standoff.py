"""The executors' fallbacks: a stand-off the arm cannot take is shortened, a retreat likewise,
and a motion with no path to one IK solution tries others. Nothing moves before a fallback is
chosen, and when none works the first attempt's failure is the one reported."""

import numpy as np
import pytest

import gfc.skills.motion as motion
from gfc import geometry as gm
from gfc.sim.scene import ObjectSpec, SceneSpec, on_table
from gfc.sim.world import World
from gfc.skills.base import Failure, Status, fail2
from gfc.skills.motion import backed_off, reach, reach_standoff, straight_first
from gfc.skills.pick import top_grasp

FAR = gm.make((5.0, 0.0, 0.0))  # 5 m away: no IK for any pose moved by it


@pytest.fixture()
def world():
    w = World(SceneSpec("standoff_test", 0, [ObjectSpec("cube", "cube",
                                                         on_table("cube", 0.35, 0.35))]))
    yield w
    w.close()


def _grasp(w: World) -> np.ndarray:
    return w.object_pose("cube") @ top_grasp(0.0)


def test_unreachable_standoff_is_shortened(world):
    X_WG = _grasp(world)
    tried: list[float] = []

    def away(X: np.ndarray, d: float) -> np.ndarray:   # the full 10 cm is out of reach
        tried.append(d)
        return FAR @ X if d > 0.09 else backed_off(X, d)

    reach_standoff(world, "left", X_WG, 0.10, away, world.query(("left",)), "pre-grasp")
    assert tried == pytest.approx([0.10, 0.06])
    dp, dr = gm.pose_distance(world.ee_pose("left"), backed_off(X_WG, 0.06))
    assert dp < 0.01 and dr < 0.05


def test_no_reachable_standoff_reports_the_full_one_and_moves_nothing(world):
    q0 = world.arm_q("left").copy()
    with pytest.raises(Failure) as exc:
        reach_standoff(world, "left", _grasp(world), 0.10, lambda X, d: FAR @ X,
                       world.query(("left",)), "pre-grasp")
    assert exc.value.status is Status.TYPE1 and "pre-grasp" in exc.value.reason
    assert np.allclose(world.arm_q("left"), q0, atol=1e-3)


def test_straight_first_takes_the_first_goal_with_a_path(world):
    X_WE = world.ee_pose("left")
    X_up = gm.make((0.0, 0.0, 0.05)) @ X_WE
    straight_first(world, "left", [FAR @ X_WE, X_up], None, "retreat")
    assert gm.pose_distance(world.ee_pose("left"), X_up)[0] < 0.01
    q0 = world.arm_q("left").copy()
    with pytest.raises(Failure) as exc:
        straight_first(world, "left", [FAR @ X_WE, FAR @ X_up], None, "retreat")
    assert exc.value.reason.startswith("retreat:")
    assert np.allclose(world.arm_q("left"), q0, atol=1e-3)


def test_reach_tries_another_ik_solution_where_no_path_is_found(world, monkeypatch):
    calls: list[np.ndarray] = []
    real_transit = motion.transit

    def transit(w, arm, q, query, what):   # no path to the first solution, one to the second
        calls.append(np.asarray(q).copy())
        if len(calls) == 1:
            raise fail2(f"motion to the {what} pose: no collision-free path found")
        real_transit(w, arm, q, query, what)

    monkeypatch.setattr(motion, "transit", transit)
    X_WE = gm.make((0.0, 0.0, 0.08)) @ _grasp(world)
    reach(world, "left", X_WE, world.query(("left",)), "move")
    assert len(calls) == 2
    assert gm.pose_distance(world.ee_pose("left"), X_WE)[0] < 0.01

    calls.clear()

    def no_path(w, arm, q, query, what):
        calls.append(np.asarray(q).copy())
        raise fail2(f"no path ({len(calls)})")

    monkeypatch.setattr(motion, "transit", no_path)
    with pytest.raises(Failure) as exc:
        reach(world, "left", X_WE, world.query(("left",)), "move")
    assert exc.value.reason == "no path (1)" and len(calls) == motion.PATH_ATTEMPTS
    assert not np.allclose(calls[0], calls[1], atol=1e-3)   # other IK solutions were tried


def test_carry_speed_follows_the_held_kind():
    """An arm moves at VEL_FRACTION when empty, at HOLDING_VEL_FRACTION holding most objects,
    and at the kind's own carry speed holding a mug (held at the rim, it creeps when slow)."""
    from gfc.sim.objects import KINDS
    from gfc.sim.world import HOLDING_VEL_FRACTION, VEL_FRACTION, Held

    w = World(SceneSpec("speed_test", 0, [
        ObjectSpec("cube", "cube", on_table("cube", 0.35, 0.35)),
        ObjectSpec("mug_pink", "mug_pink", on_table("mug_pink", 0.35, -0.35))]))
    try:
        assert motion.arm_speed(w, "left") == VEL_FRACTION
        w.held["left"] = Held("cube", np.eye(4))
        assert motion.arm_speed(w, "left") == HOLDING_VEL_FRACTION < VEL_FRACTION
        w.held["left"] = Held("mug_pink", np.eye(4))
        assert motion.arm_speed(w, "left") == KINDS["mug_pink"].carry_speed
        assert KINDS["mug_pink"].carry_speed != HOLDING_VEL_FRACTION
    finally:
        w.close()
