"""Scripted end-to-end sequences with hand-written parameters (the world can do the tasks)."""

import pytest

from gfc.sim.render import save_animation
from gfc.sim.scene import make_task_scene
from gfc.sim.world import Recorder, World
from gfc.skills import scripted


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hammer_place_with_handover(seed):
    with World(make_task_scene("hammer_place", seed), seed=seed) as w:
        outs = scripted.hammer_place(w)
        assert [o.skill for o in outs] == ["pick", "move", "regrasp", "place"], outs
        assert all(o.ok for o in outs), [str(o) for o in outs]
        assert scripted.hammer_place_done(w)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pot_reorientation_with_both_arms(seed):
    with World(make_task_scene("pot_reorient", seed), seed=seed) as w:
        outs = scripted.pot_reorient(w)
        assert all(o.ok for o in outs), [str(o) for o in outs]
        assert scripted.pot_reorient_done(w)


@pytest.mark.slow
def test_sequence_frames_save_as_gif(tmp_path):
    with World(make_task_scene("pot_reorient", 0)) as w:
        w.recorder = Recorder(every=40, width=160, height=120)
        assert all(o.ok for o in scripted.pot_reorient(w))
        path = save_animation(w.recorder.frames, tmp_path / "pot.gif")
        assert len(w.recorder.frames) > 5 and path.stat().st_size > 1000


@pytest.mark.slow
def test_two_arm_carry_goes_to_the_planned_object_pose():
    """Targets computed with the planned (nominal) grasps, not the ones the hands ended up
    with: read with those grasps, the carry takes the pot to the planned pose."""
    import numpy as np

    from gfc import geometry as gm
    from gfc.skills.move import Move
    from gfc.skills.pick import Pick
    from gfc.skills.scripted import pot_handle_grasp

    with World(make_task_scene("pot_reorient", 1), seed=1) as w:
        grasps = {"left": pot_handle_grasp("+"), "right": pot_handle_grasp("-")}
        assert Pick.execute_parallel(w, {a: ("pot", g) for a, g in grasps.items()}).ok
        X_WO = w.object_pose("pot")
        X_goal = gm.make(gm.position(X_WO) + np.array([0, 0, 0.05]),
                         gm.rot_z(w.scene.info["target_yaw"]))
        targets = {a: gm.inverse(w.X_WB[a]) @ X_goal @ g for a, g in grasps.items()}
        out = Move.execute_parallel(w, targets, X_EO={a: gm.inverse(g) for a, g in grasps.items()})
        assert out.ok, str(out)
        assert scripted.pot_reorient_done(w)
        dp, _ = gm.pose_distance(w.object_pose("pot"), X_goal)
        assert dp < 0.03


def test_parallel_moves_run_in_the_order_that_leaves_room():
    """Two independent Moves of one step: the right arm's target is where the left hand still
    is, so the left must go first, whichever order the plan lists them in."""
    import numpy as np

    from gfc import geometry as gm
    from gfc.skills.move import Move, serial_order

    with World(make_task_scene("hammer_place", 0), seed=0) as world:
        down = gm.rot_x(np.pi)
        here = gm.make((0.45, 0.0, 0.35), down)
        assert Move.execute(world, "left", gm.inverse(world.X_WB["left"]) @ here).ok
        targets = {"right": gm.make((0.45, 0.02, 0.35), down),
                   "left": gm.make((0.45, 0.35, 0.35), down)}
        assert serial_order(world, targets) == ("left", "right")
        out = Move.execute_parallel(world, {a: gm.inverse(world.X_WB[a]) @ X
                                            for a, X in targets.items()})
        assert out.ok, out.reason
        for a, X in targets.items():
            assert gm.pose_distance(world.ee_pose(a), X)[0] < 0.01


def test_parallel_moves_take_the_other_order_when_the_first_arm_cannot_start(monkeypatch):
    """The same two Moves with the wrong order chosen: the right arm cannot start (its target
    is where the left hand is, and nothing moves), so the left goes first, then the right."""
    import numpy as np

    from gfc import geometry as gm
    from gfc.skills import move as move_mod
    from gfc.skills.base import Failure
    from gfc.skills.motion import reach

    monkeypatch.setattr(move_mod, "serial_order", lambda world, X_WE: ("right", "left"))
    with World(make_task_scene("hammer_place", 0), seed=0) as world:
        down = gm.rot_x(np.pi)
        here = gm.make((0.45, 0.0, 0.35), down)
        assert move_mod.Move.execute(world, "left", gm.inverse(world.X_WB["left"]) @ here).ok
        targets = {"right": gm.make((0.45, 0.02, 0.35), down),
                   "left": gm.make((0.45, 0.35, 0.35), down)}
        q_right = world.arm_q("right")
        with pytest.raises(Failure):           # the chosen order's first Move cannot start
            reach(world, "right", targets["right"], world.query(("right",)), "right move")
        assert np.allclose(world.arm_q("right"), q_right, atol=1e-3)   # and nothing moved
        out = move_mod.Move.execute_parallel(world, {a: gm.inverse(world.X_WB[a]) @ X
                                                     for a, X in targets.items()})
        assert out.ok, out.reason
        for a, X in targets.items():
            assert gm.pose_distance(world.ee_pose(a), X)[0] < 0.01
