"""Simulator-free geometry used to choose hand-over grasps, and the lid-covers-box predicate."""

from __future__ import annotations

import numpy as np

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.scene import on_table
from gfc.skills.regrasp import grippers_clear


def test_boxes_overlap_uses_orientation_not_just_bounds() -> None:
    h = (0.5, 0.5, 0.5)
    assert gm.boxes_overlap(gm.make(), h, gm.make((0.9, 0, 0)), h)
    assert not gm.boxes_overlap(gm.make(), h, gm.make((1.1, 0, 0)), h)
    assert gm.boxes_overlap(gm.make(), h, gm.make((1.1, 0, 0)), h, margin=0.06)
    # a thin plank turned 45° about z: its world bounds reach the cube, the plank does not
    plank = (0.5, 0.02, 0.5)
    assert not gm.boxes_overlap(gm.make(), h, gm.make((0.85, 0.45, 0), gm.rot_z(-np.pi / 4)),
                                plank)
    assert gm.boxes_overlap(gm.make(), h, gm.make((0.85, 0.45, 0), gm.rot_z(np.pi / 4)), plank)


def test_grippers_clear_for_hand_over_grasps() -> None:
    X_a = gm.make((0.5, 0.0, 0.3))
    facing = gm.rot_x(np.pi)  # the other gripper's approach axis points back at this one
    assert not grippers_clear(X_a, X_a @ gm.make((0, 0, 0.03), facing))
    assert grippers_clear(X_a, X_a @ gm.make((0, 0, 0.12), facing))
    assert not grippers_clear(X_a, X_a @ gm.make((0, 0.15, 0)))   # side by side, hands overlap
    assert grippers_clear(X_a, X_a @ gm.make((0, 0.3, 0)))


def test_lid_covers_box_only_centred_and_aligned() -> None:
    X_box = on_table("hammer_box", 0.5, 0.1, yaw=0.4)
    X_WT = pr.support_frame("hammer_box", X_box)
    on = X_WT @ pr.cover_pose_T("lid", "hammer_box")
    assert pr.covers("lid", on, "hammer_box", X_box)
    assert pr.covers("lid", X_WT @ pr.cover_pose_T("lid", "hammer_box", np.pi), "hammer_box",
                     X_box)
    assert not pr.covers("lid", on @ gm.make((0.03, 0, 0)), "hammer_box", X_box)
    assert not pr.covers("lid", on @ gm.make(R=gm.rot_z(0.5)), "hammer_box", X_box)
    assert not pr.covers("lid", on @ gm.make((0, 0, -0.03)), "hammer_box", X_box)
    assert not pr.in_box("lid", on, "hammer_box", X_box)
