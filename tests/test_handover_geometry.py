"""Simulator-free geometry used to choose hand-over grasps, and the lid-covers-box predicate."""

from __future__ import annotations

import numpy as np
import pytest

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


def _e(energy, *poses: np.ndarray) -> float:
    import torch

    x = torch.tensor(np.concatenate([gm.pose_to_vec9(X) for X in poses])[None])
    return float(energy.energy(x)[0])


def test_gripper_clear_energy_matches_the_geometry() -> None:
    """GripperClear is zero where the object keeps clear of the gripper boxes and positive
    where it reaches in, deep inside included; gripper against gripper agrees with the
    box test of grippers_clear."""
    from gfc.compose.spatial import GripperClear
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_spheres_E

    X_WE = gm.make((0.5, 0.0, 0.3), gm.rot_x(np.pi))     # pointing down
    mug = GripperClear(GRIPPER_BOXES_E, KINDS["mug_pink"].clearance_spheres_O(), 0.01)
    far = gm.make((0.5, 0.4, 0.0))
    assert _e(mug, X_WE, far) == 0.0
    top = float(KINDS["mug_pink"].aabb_O()[1][2])
    tips = 0.3 - 0.011                                    # the fingertips' lowest point
    gap = gm.make((0.5, 0.0, tips - top - 0.02))          # the rim 2 cm under the fingertips
    touching = gm.make((0.5, 0.0, tips - top - 0.005))    # within the 1 cm margin
    inside = gm.make((0.5, 0.0, tips - top + 0.04))       # the fingers deep in the mug
    assert _e(mug, X_WE, gap) == 0.0
    assert 0.0 < _e(mug, X_WE, touching) < _e(mug, X_WE, inside)
    hand = GripperClear(GRIPPER_BOXES_E, gripper_spheres_E(), 0.01)
    overlap = X_WE @ gm.make((0.0, 0.05, 0.0))
    apart = X_WE @ gm.make((0.0, 0.0, 0.15), gm.rot_x(np.pi))
    assert not grippers_clear(X_WE, overlap) and grippers_clear(X_WE, apart)
    assert _e(hand, X_WE, overlap) > 0.0 and _e(hand, X_WE, apart) == 0.0


def test_spheres_cover_the_object() -> None:
    """Every corner of every part lies inside some clearance sphere."""
    from gfc.sim.objects import KINDS

    for kind in ("mug_pink", "hammer", "cube", "pot", "nail"):
        k = KINDS[kind]
        spheres = k.clearance_spheres_O()
        C = np.array([c for c, _ in spheres])
        r = np.array([rr for _, rr in spheres])
        for part in k.parts:
            if part.shape != "box":
                continue
            X = k.part_pose_O(part)
            h = np.asarray(part.size) / 2
            for s in np.ndindex(2, 2, 2):
                corner = X[:3, :3] @ (h * (2 * np.asarray(s) - 1)) + X[:3, 3]
                assert (np.linalg.norm(C - corner, axis=1) <= r + 1e-9).any(), (kind, part)


def test_pour_family_is_a_ring_beside_the_target() -> None:
    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import POUR_BESIDE, POUR_HEIGHT, pour_aligned

    e = pour_aligned("mug_green", "mug_pink")
    op_d = KINDS["mug_green"].point_O("opening")
    op_s = KINDS["mug_pink"].point_O("opening")
    X_d = gm.make((0.5, 0.0, 0.2))

    def source(dx: float, dy: float, tilt: float = 0.0) -> np.ndarray:
        R = gm.rot_x(tilt)
        return gm.make(X_d[:3, 3] + op_d + np.array([dx, dy, POUR_HEIGHT]) - R @ op_s, R)

    mid = sum(POUR_BESIDE) / 2
    for ang in np.linspace(0, 2 * np.pi, 5):                 # any direction
        assert _e(e, X_d, source(mid * np.cos(ang), mid * np.sin(ang))) < 1e-9
    assert _e(e, X_d, source(0.0, 0.0)) > 0.0                # straight above: not a member
    assert _e(e, X_d, source(0.0, POUR_BESIDE[1] + 0.03)) > 0.0
    assert _e(e, X_d, source(mid, 0.0, tilt=0.4)) > 0.0      # the source tilted
    tilted_target = gm.make(X_d[:3, 3], gm.rot_x(0.4))
    assert _e(e, tilted_target, source(mid, 0.0)) > 0.0      # the target tilted



def test_rests_flat_and_within_reach() -> None:
    """RestsFlat: zero for the design pose (any yaw) and, ``any_face``, for a cube on its side;
    positive once tilted. WithinReach: zero inside the radius, growing outside it."""
    from gfc.compose.spatial import RestsFlat, WithinReach

    flat, face = RestsFlat(), RestsFlat(any_face=True)
    upright = gm.make((0.5, 0.1, 0.02), gm.rot_z(1.0))
    on_side = gm.make((0.5, 0.1, 0.02), gm.rot_z(0.4) @ gm.rot_x(np.pi / 2))
    tilted = gm.make((0.5, 0.1, 0.02), gm.rot_y(0.3))
    assert _e(flat, upright) < 1e-12 and _e(face, upright) < 1e-12
    assert _e(face, on_side) < 1e-12 < 1.0 < _e(flat, on_side)
    assert _e(flat, tilted) > 0.05 and _e(face, tilted) > 0.05
    reach = WithinReach((0.0, 0.5, 0.333), 0.85)
    near, edge, far = (gm.make((0.0, 0.5 + d, 0.333)) for d in (0.5, 0.9, 1.1))
    assert _e(reach, near) == 0.0 < _e(reach, edge) < _e(reach, far)
    # the wrist 0.21 m behind the grasp frame: at one grasp position 0.85 m from the shoulder,
    # a hand reaching outward (approach +y, wrist 0.64 m out) is within 0.8 m, a hand
    # pointing back at the shoulder (wrist 1.06 m out) is not
    wrist = WithinReach((0.0, 0.5, 0.333), 0.80, (0.0, 0.0, -0.21))
    outward = gm.make((0.0, 1.35, 0.333), gm.rot_x(-np.pi / 2))    # E's z along world +y
    back = gm.make((0.0, 1.35, 0.333), gm.rot_x(np.pi / 2))        # E's z along world -y
    assert _e(wrist, outward) == 0.0 < _e(wrist, back)
    assert _e(reach, outward) > 0.0      # the grasp-frame limit would refuse both
    shell = WithinReach((0.0, 0.5, 0.333), 0.80, (0.0, 0.0, -0.21), inner=0.24)
    close, fine = (gm.make((0.0, 0.5 + d, 0.333), gm.rot_x(-np.pi / 2)) for d in (0.3, 0.5))
    assert _e(shell, fine) == 0.0 == _e(wrist, close) < _e(shell, close)   # wrist 9 cm out


def test_footprints_apart_by_the_separating_axes() -> None:
    """Two rectangles side by side with a gap keep clear of each other where circles around
    them would not; overlapping, or within the margin, they are pushed apart, deeper costing
    more; turned by 90°, the gap is along the other axis."""
    from gfc.compose.spatial import FootprintsApart

    plate = FootprintsApart((0.0, 0.0), (0.2, 0.05), (0.0, 0.0), (0.2, 0.05), 0.02)
    A = gm.make((0.5, 0.0, 0.01))
    beside = gm.make((0.5, 0.13, 0.01))               # 3 cm gap along y: clear
    close = gm.make((0.5, 0.11, 0.01))                # 1 cm gap: inside the 2 cm margin
    deep = gm.make((0.5, 0.05, 0.01))                 # overlapping by 5 cm
    assert _e(plate, A, beside) == 0.0
    assert 0.0 < _e(plate, A, close) < _e(plate, A, deep)
    ahead = gm.make((0.95, 0.0, 0.01))                # 5 cm gap end to end: clear
    assert _e(plate, A, ahead) == 0.0
    turned = gm.make((0.5, 0.26, 0.01), gm.rot_z(np.pi / 2))  # 1 cm from A in y
    assert _e(plate, A, turned) > 0.0
    assert _e(plate, A, gm.make((0.5, 0.32, 0.01), gm.rot_z(np.pi / 2))) == 0.0


def _sat_depth(X_A: np.ndarray, h_A: np.ndarray, X_B: np.ndarray, h_B: np.ndarray) -> float:
    """Penetration depth of two oriented boxes: the least overlap over the 15 axes (numpy)."""
    RA, RB, d = X_A[:3, :3], X_B[:3, :3], X_B[:3, 3] - X_A[:3, 3]
    axes = [RA[:, i] for i in range(3)] + [RB[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(RA[:, i], RB[:, j])
            if np.linalg.norm(c) > 1e-6:
                axes.append(c / np.linalg.norm(c))
    return max(0.0, min(float(np.sum(h_A * np.abs(RA.T @ u)) + np.sum(h_B * np.abs(RB.T @ u))
                              - abs(d @ u)) for u in axes))


def test_grasp_clear_is_the_boxes_penetration_depth() -> None:
    """GraspClear equals Σ depth² over (gripper box, part) pairs of an independent
    separating-axis computation, is zero exactly when no box overlaps (gm.boxes_overlap), and
    tells a grasp that closes on the pot's wall from one that puts a finger in it."""
    from gfc.compose.spatial import GraspClear, part_boxes_O
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    parts = part_boxes_O(KINDS["pot"])
    energy = GraspClear(GRIPPER_BOXES_E, parts, 0.0)
    rng = np.random.default_rng(0)
    n_clear = 0
    for _ in range(30):
        X = gm.make(rng.normal(0.0, 0.08, 3), gm.rpy_to_matrix(rng.uniform(-3, 3, 3)))
        pairs = [(X @ gm.make(c), np.asarray(h), np.asarray(XB), np.asarray(hb))
                 for c, h in GRIPPER_BOXES_E for XB, hb in parts]
        want = sum(_sat_depth(*pr_) ** 2 for pr_ in pairs) / POS_SCALE**2
        got = _e(energy, X)
        assert abs(got - want) <= 1e-9 + 1e-9 * want
        overlapping = any(gm.boxes_overlap(a, ha, b, hb) for a, ha, b, hb in pairs)
        assert (got > 0) == overlapping
        n_clear += not overlapping
    assert 0 < n_clear < 30, "the random grasps should include clear and colliding ones"
    # top-down on the rim of a pot wall segment, the wall between the fingers, and the same
    # grasp 1.5 cm inward (the finger in the wall)
    X_wall, h_wall = (np.asarray(v) for v in max(parts, key=lambda p: p[0][0, 3]))
    top = X_wall[:3, 3] + X_wall[:3, :3] @ np.array([0.0, 0.0, h_wall[2]])
    down = gm.rot_x(np.pi) @ gm.rot_z(np.pi / 2)    # approach -z, fingers closing along x
    on_wall = gm.make(top - np.array([0.0, 0.0, 0.02]), down)
    assert _e(energy, on_wall) == 0.0
    assert _e(energy, gm.make(top - np.array([0.015 + 0.02, 0.0, 0.02]), down)) > 0.0


def test_grasp_clear_terms_with_and_without_hold_stack_into_one_batch() -> None:
    """Grasps that must close on a part (on the hammer, with the centring and square terms)
    and grasps only kept clear (of the pot's walls, no closing) evaluate as one stacked batch,
    row by row equal to each energy alone."""
    import torch

    from gfc.compose.spatial import GraspClear, part_boxes_O
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E
    from gfc.tasks.compile import grasp_clear

    members = [grasp_clear("hammer"), GraspClear(GRIPPER_BOXES_E, part_boxes_O(KINDS["pot"]),
                                                 0.0), grasp_clear("cube")]
    rows = 12
    stacked = members[0].stacked(members, rows)
    assert stacked.hold and stacked.hold_mask is not None
    rng = np.random.default_rng(3)
    x = torch.tensor(np.stack([gm.pose_to_vec9(gm.make(rng.normal(0.0, 0.04, 3),
                                                       gm.rpy_to_matrix(rng.uniform(-3, 3, 3))))
                               for _ in range(rows * len(members))]))
    got = stacked.energy(x)
    want = torch.cat([m.energy(x[i * rows:(i + 1) * rows]) for i, m in enumerate(members)])
    assert (want > 0).any() and (want == 0).any()
    assert torch.allclose(got, want, rtol=1e-9, atol=1e-12)


def test_grasp_clear_with_hold_needs_the_object_between_the_fingers() -> None:
    """Kept clear alone, a grasp lifted off the wall costs nothing; with the finger gap's hold
    it costs the shortfall of the wall's reach into the gap, and nothing on the wall."""
    from gfc.compose.spatial import GraspClear, part_boxes_O
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E
    from gfc.tasks.compile import FINGER_GAP_E, GRASP_HOLD_DEPTH, grasp_clear

    parts = part_boxes_O(KINDS["pot"])
    clear_only = GraspClear(GRIPPER_BOXES_E, parts, 0.0)
    holding = grasp_clear("pot")
    assert holding.hold and holding.hold_depth == GRASP_HOLD_DEPTH
    X_wall, h_wall = (np.asarray(v) for v in max(parts, key=lambda p: p[0][0, 3]))
    top = X_wall[:3, 3] + X_wall[:3, :3] @ np.array([0.0, 0.0, h_wall[2]])
    down = gm.rot_x(np.pi) @ gm.rot_z(np.pi / 2)
    on_wall = gm.make(top - np.array([0.0, 0.0, 0.02]), down)
    shallow = gm.make(top + np.array([0.0, 0.0, 0.006]), down)   # the wall 5 mm into the gap
    lifted = gm.make(top + np.array([0.0, 0.0, 0.08]), down)     # nothing between the fingers
    assert _e(holding, on_wall) == 0.0 == _e(clear_only, on_wall)
    assert _e(clear_only, lifted) == 0.0 < _e(holding, shallow) < _e(holding, lifted)
    # clear of the object altogether, the shortfall still grows with the distance (a
    # clamped overlap made it a constant: no gradient back to the object)
    further = gm.make(top + np.array([0.0, 0.0, 0.12]), down)
    assert _e(holding, lifted) < _e(holding, further)
    # the hold box is the open fingers' gap: inside the finger boxes' inner faces
    (c, h) = FINGER_GAP_E
    finger = GRIPPER_BOXES_E[1]
    assert abs(c[1] + h[1] - (finger[0][1] - finger[1][1])) < 1e-9


def test_mug_rim_grasp_is_held_between_the_pads() -> None:
    """A mug's hold is measured between the fingers' pads: a hand tilted along the rim wall
    whose finger gap box reaches the wall's 10 mm with a pad's corner (it met the mugs' former
    hold exactly) is 4 mm or more short of the pads' 8 mm; a hand straight down on the rim,
    the wall 12 mm up between the pads, meets both."""
    from gfc.compose.spatial import GraspClear, part_boxes_O
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E
    from gfc.tasks.compile import (
        FINGER_GAP_E,
        FINGER_PADS_E,
        GRASP_CENTRE_TOL,
        GRASP_HOLD_PADS_KIND,
        GRASP_SQUARE_COS,
        grasp_clear,
        part_rings_O,
    )

    kind = "mug_pink"
    parts = part_boxes_O(KINDS[kind])
    pads = grasp_clear(kind)
    assert pads.hold_depth == GRASP_HOLD_PADS_KIND[kind] == 0.008
    gap = GraspClear(GRIPPER_BOXES_E, parts, 0.0, hold_E=FINGER_GAP_E, hold_depth=0.010,
                     centre_tol=GRASP_CENTRE_TOL, rings_O=part_rings_O(KINDS[kind]),
                     square_cos=GRASP_SQUARE_COS)
    X_wall, h = max(parts, key=lambda p: np.asarray(p[0])[1, 3])
    X_wall = np.asarray(X_wall)
    top = X_wall[:3, 3] + X_wall[:3, 2] * h[2]          # the wall's top, mid-segment
    radial, tangent = X_wall[:3, 0], X_wall[:3, 1]       # the wall's thin side and its length

    def grasp(tilt: float, dz: float) -> np.ndarray:     # closing across the wall
        ez = np.cos(tilt) * np.array([0.0, 0.0, -1.0]) + np.sin(tilt) * tangent
        return gm.make(top + np.array([0.0, 0.0, dz]), np.c_[np.cross(radial, ez), radial, ez])

    tilted, straight_down = grasp(0.8, 0.008), grasp(0.0, -0.012)
    assert _e(gap, tilted) == 0.0
    assert np.sqrt(_e(pads, tilted)) * POS_SCALE > 0.004
    assert _e(gap, straight_down) == 0.0 == _e(pads, straight_down)
    # the pads' box lies inside the gap's, within the fingers' reach along the approach
    (cp, hp), (cg, hg) = FINGER_PADS_E, FINGER_GAP_E
    assert all(cg[i] - hg[i] - 1e-9 <= cp[i] - hp[i] and cp[i] + hp[i] <= cg[i] + hg[i] + 1e-9
               for i in range(3))


def test_gripper_above_is_the_hands_lowest_point_over_the_surface() -> None:
    """GripperAbove on (X_WO, X_OG): zero for a hand from above with its fingertips over the
    surface; for a hand from below, the squared shortfall of each box's lowest corner, the
    same as the boxes' corners computed here; and its gradient moves the grasp."""
    import torch

    from gfc.compose.spatial import GripperAbove
    from gfc.geometry import POS_SCALE
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    floor = 0.01
    e = GripperAbove(GRIPPER_BOXES_E, floor, 0.005)
    X_WO = gm.make((0.5, 0.1, 0.03), gm.rot_z(0.3))            # a handle 2 cm over the floor
    from_above = gm.make((0.0, 0.0, 0.0), gm.rot_x(np.pi))      # E's z (approach) down
    from_below = gm.make((0.0, 0.0, 0.0), gm.rot_x(0.2))        # approach up, tilted
    x = torch.tensor(np.concatenate([gm.pose_to_vec9(X_WO), gm.pose_to_vec9(from_above)]))
    assert float(e.energy(x[None])[0]) == 0.0
    x = torch.tensor(np.concatenate([gm.pose_to_vec9(X_WO), gm.pose_to_vec9(from_below)]),
                     requires_grad=True)
    E = e.energy(x[None])[0]
    X_WE = X_WO @ from_below
    want = 0.0
    for c, h in GRIPPER_BOXES_E:
        corners = [np.asarray(c) + np.asarray(h) * np.array(s) for s in
                   np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T]
        low = min((X_WE[:3, :3] @ k + X_WE[:3, 3])[2] for k in corners)
        want += (max(0.0, floor + 0.005 - low) / POS_SCALE) ** 2
    assert want > 0.1 and abs(float(E.detach()) - want) < 1e-9 * want
    E.backward()
    assert x.grad is not None and float(x.grad[9:].abs().max()) > 0.0   # reaches the grasp


def test_placements_keep_clear_of_the_arm_bases() -> None:
    """A table placement's footprint against each arm's base link, a rectangle in the
    table's frame: a lid set down against the left base costs, one 30 cm in front does not;
    a turned base frame gives the bounds of its turned footprint."""
    from gfc.compose.spatial import FootprintsApart
    from gfc.tasks.compile import BASE_FOOTPRINT, PLACE_CLEARANCE, footprint, footprint_in_W

    X_WB = gm.make((0.0, 0.4, 0.0))
    cb, hb = footprint_in_W(X_WB, *BASE_FOOTPRINT)
    np.testing.assert_allclose(cb, [-0.041, 0.4])
    np.testing.assert_allclose(hb, BASE_FOOTPRINT[1])
    e = FootprintsApart(*footprint("lid"), cb, hb, PLACE_CLEARANCE)
    table = np.eye(4)
    assert _e(e, gm.make((0.1, 0.4, 0.01)), table) > 0.0 == _e(e, gm.make((0.4, 0.4, 0.01)), table)
    _, h90 = footprint_in_W(gm.make((0.0, 0.0, 0.0), gm.rot_z(np.pi / 2)), *BASE_FOOTPRINT)
    np.testing.assert_allclose(h90, BASE_FOOTPRINT[1][::-1], atol=1e-12)


def test_wrist_within_reach_is_the_shell_around_the_shoulder() -> None:
    from gfc.tasks.compile import REACH, REACH_INNER, SHOULDER_B, WRIST_E, wrist_within_reach

    down = gm.rot_x(np.pi)                        # E's z down: the wrist 0.21 m above E
    shoulder = np.asarray(SHOULDER_B)
    for d, inside in ((REACH_INNER - 0.02, False), (0.5, True), (REACH - 0.01, True),
                      (REACH + 0.01, False)):
        wrist = shoulder + np.array([d, 0.0, 0.0])
        X_BE = gm.make(wrist - down @ np.asarray(WRIST_E), down)
        assert wrist_within_reach(X_BE) is inside, d


def test_hand_over_candidate_is_clear_and_reachable_first() -> None:
    """eval-skills' hand-over choice: clear of the giver, reached and closing on the object
    (as a Pick's grasp), else clear and reached, else clear, else the first candidate."""
    from gfc.data.evaluate import choose_regrasp

    X_WB = gm.make((0.0, -0.6, 0.0))              # the receiver's base
    X_WO = gm.make((0.45, -0.1, 0.3))             # the cube at the hand-over
    X_WE_giver = X_WO @ gm.make((0.0, 0.0, -0.05))        # holding it from below
    top = gm.make((0.0, 0.0, 0.015), gm.rot_x(np.pi))     # across it from above
    above = gm.make((0.0, 0.0, 0.07), gm.rot_x(np.pi))    # clear, but closing on nothing
    on_giver = gm.make((0.0, 0.0, -0.04))                 # inside the giver's hand
    acts = np.stack([gm.pose_to_vec9(X) for X in (on_giver, above, top)])
    assert choose_regrasp(X_WB, X_WO, X_WE_giver, acts, "cube") == 2
    assert choose_regrasp(X_WB, X_WO, X_WE_giver, acts[:2], "cube") == 1   # clear, reached
    assert choose_regrasp(X_WB, X_WO, X_WE_giver, acts[:1], "cube") == 0
    far = gm.make((0.0, -2.0, 0.0))               # a receiver that reaches none of them
    assert choose_regrasp(far, X_WO, X_WE_giver, acts, "cube") == 1       # the first clear


def test_grasp_off_the_hammer_handle_violates_the_hold() -> None:
    """A top grasp at the handle's centre holds. One whose finger gap reaches 8 mm into the
    handle (as the hand-over grasps did that Hammer Place's projection had slid up the
    hammer, 7-9 mm) met a 10 mm hold in the gap within the planner's tolerance, and violates
    a 15 mm one beyond it; the hammer's hold between the pads (4 mm of handle there) too."""
    from gfc.compose.spatial import GraspClear
    from gfc.eval.planner import CONSTRAINT_TOL
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E
    from gfc.tasks.compile import (
        FINGER_GAP_E,
        FINGER_PADS_E,
        GRASP_HOLD_DEPTH,
        GRASP_HOLD_PADS_KIND,
        grasp_clear,
        part_boxes_O,
    )

    holding = grasp_clear("hammer")
    assert holding.hold_depth == GRASP_HOLD_PADS_KIND["hammer"]
    assert np.allclose(holding.ca[-1].numpy(), FINGER_PADS_E[0])
    down = gm.rot_x(np.pi)               # top-down, the fingers closing across the handle
    assert _e(holding, gm.make((-0.1, 0.0, 0.0), down)) == 0.0
    tip = FINGER_GAP_E[0][2] + FINGER_GAP_E[1][2]           # the gap's end beyond E (z_E)
    shallow = gm.make((-0.1, 0.0, 0.015 + tip - 0.008), down)  # the handle 8 mm into the gap
    assert _e(holding, shallow) > CONSTRAINT_TOL
    in_gap = GraspClear(GRIPPER_BOXES_E, part_boxes_O(KINDS["hammer"]), 0.0,
                        hold_E=FINGER_GAP_E, hold_depth=0.010)
    assert _e(in_gap, gm.make((-0.1, 0.0, 0.0), down)) == 0.0
    assert _e(in_gap, shallow) < CONSTRAINT_TOL
    in_gap.hold_depth = GRASP_HOLD_DEPTH
    assert _e(in_gap, shallow) > CONSTRAINT_TOL


def test_grasp_hold_keeps_the_part_centred_between_the_fingers() -> None:
    """The part a grasp closes on lies centred between the fingers: a top grasp on the hammer's
    handle 5 mm off its centre line along the closing axis costs nothing, 15 mm off it costs
    the squared excess over GRASP_CENTRE_TOL (the handle still clear of the fingers and deep in
    the gap), and a shift along the handle or the approach axis changes nothing."""
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import GRASP_CENTRE_TOL, grasp_clear

    holding = grasp_clear("hammer")
    assert GRASP_CENTRE_TOL == 0.01
    down = gm.rot_x(np.pi)               # top-down: E's y (closing) along -y of O, across it
    handle_y = float(KINDS["hammer"].part_pose_O(KINDS["hammer"].parts[0])[1, 3])
    assert _e(holding, gm.make((-0.1, handle_y + 0.005, 0.0), down)) == 0.0
    off = _e(holding, gm.make((-0.1, handle_y + 0.015, 0.0), down))
    assert off == pytest.approx(((0.015 - GRASP_CENTRE_TOL) / POS_SCALE) ** 2, rel=1e-9)
    assert _e(holding, gm.make((-0.05, handle_y + 0.015, -0.005), down)) == pytest.approx(off)
    holding.centre_tol = None
    assert _e(holding, gm.make((-0.1, handle_y + 0.015, 0.0), down)) == 0.0


def test_grasp_on_a_ring_wall_closes_across_it() -> None:
    """A top grasp on a mug's rim closing across the wall (radially) costs nothing, at a
    segment's middle and between two segments. A grasp of a Pour Cup plan that slipped — from
    above, 1.2 cm outside the wall, closing along its tangent — met every other term of
    GraspClear; now it costs the squared shortfall of |cos| to the radius over SQUEEZE_LEVER,
    and the term varies continuously round the ring. The handle and the base are no ring
    segments, and a batch of two kinds' terms (the stacked path) gives each row its parts."""
    import torch

    from gfc.compose.spatial import SQUEEZE_LEVER, part_rings_O
    from gfc.eval.planner import CONSTRAINT_TOL
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS, MUG_RADIUS
    from gfc.tasks.compile import grasp_clear

    mug = KINDS["mug_pink"]
    rings = part_rings_O(mug)
    names = [p.name for p in mug.parts]
    assert rings[names.index("handle")] is None and rings[names.index("base")] is None
    walls = [k for k, n in enumerate(names) if n.startswith("wall")]
    assert len(walls) == 10 and all(np.allclose(rings[k][:2], rings[walls[0]][:2]) for k in walls)
    assert np.allclose(rings[walls[0]][:2], -mug.com[:2])         # the mug's axis, in O
    holding = grasp_clear("mug_pink")
    wall = mug.part_pose_O(mug.parts[walls[0]])
    z = float(wall[2, 3]) + mug.parts[walls[0]].size[2] / 2 - 0.02  # 2 cm below the rim
    centre = np.asarray(rings[walls[0]])
    for deg in (180.0, 198.0):                 # at wall5's middle, and between wall5 and 6
        u = np.array([np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg)), 0.0])
        radial = gm.grasp_frame(tuple(centre + MUG_RADIUS * u + [0, 0, z - centre[2]]), (0, 0, -1),
                       tuple(u))
        assert _e(holding, radial) == 0.0
    slipped = gm.grasp_frame((-0.011, 0.057, 0.048), (0.0, -0.22, -0.98), (-1.0, 0.05, -0.01))
    got = _e(holding, slipped)
    holding.sq = holding.sq * 0.0                   # no ring segments: the energy before
    holding.square_cos = None                       # (nor the squareness they are exempt from)
    before = _e(holding, slipped)
    assert before <= CONSTRAINT_TOL < 10 * CONSTRAINT_TOL < got
    u = slipped[:2, 3] - centre[:2]
    cos = abs(slipped[:2, 1] @ u) / np.linalg.norm(u)
    assert got - before == pytest.approx(
        ((holding.squeeze_cos - cos) * SQUEEZE_LEVER / POS_SCALE) ** 2, rel=1e-6)
    terms = [grasp_clear("mug_pink"), grasp_clear("hammer")]
    batch = terms[0].stacked(terms, 1)
    x = torch.tensor(np.stack([gm.pose_to_vec9(slipped),
                               gm.pose_to_vec9(gm.make((-0.1, 0.0, 0.0), gm.rot_x(np.pi)))]))
    e = batch.energy(x).detach().numpy()
    assert e[0] == pytest.approx(got) and e[1] == 0.0


def test_grasp_below_keeps_the_hand_under_the_struck_top() -> None:
    """GraspBelow on X_OG: a side grasp on the nail's shaft, its hand and fingers below the
    nail's top, costs nothing; the same grasp raised until the hand's top passes the top by
    2 cm costs exactly that excess squared; a top-down grasp at the head costs more still."""
    from gfc.compose.spatial import GraspBelow
    from gfc.geometry import POS_SCALE
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    top = 0.132
    e = GraspBelow(GRIPPER_BOXES_E[:3], top)
    side = gm.rot_y(-np.pi / 2)          # approach along -x of O, E's x pointing up (O's z)
    assert np.allclose(side[:3, 2], (-1, 0, 0)) and np.allclose(side[:3, 0], (0, 0, 1))
    hand_half = GRIPPER_BOXES_E[0][1][0]  # the hand box's half extent along E's x
    z_ok = top - hand_half - 0.01
    assert _e(e, gm.make((-0.01, 0.0, z_ok), side)) == 0.0
    raised = _e(e, gm.make((-0.01, 0.0, top - hand_half + 0.02), side))
    assert raised == pytest.approx((0.02 / POS_SCALE) ** 2, rel=1e-9)
    from gfc.skills.pick import top_grasp
    assert _e(e, top_grasp(0.126)) > raised


def test_clear_of_column_keeps_the_wrist_off_the_arm_base() -> None:
    """ClearOfColumn: a gripper pointing away from its base with the wrist 0.1 m from the base's
    axis costs the squared shortfall to 0.2 m; the same wrist above the column's top is
    measured to the top's end; far in front of the base it costs nothing."""
    from gfc.compose.spatial import ClearOfColumn
    from gfc.geometry import POS_SCALE
    from gfc.tasks.compile import WRIST_E

    e = ClearOfColumn((0.0, 0.4), 0.4, 0.2, WRIST_E)
    out = gm.rot_y(np.pi / 2)            # approach along +x of W: the wrist 0.21 m behind, at -x
    near = gm.make((0.31, 0.4, 0.2), out)                  # wrist at x = 0.10 from the axis
    assert _e(e, near) == pytest.approx(((0.2 - 0.1) / POS_SCALE) ** 2, rel=1e-6)
    high = gm.make((0.31, 0.4, 0.4 + 0.1), out)            # 0.1 above the top as well
    assert _e(e, high) == pytest.approx(((0.2 - np.hypot(0.1, 0.1)) / POS_SCALE) ** 2,
                                        rel=1e-6)
    assert _e(e, gm.make((0.6, 0.4, 0.2), out)) == 0.0
    # on (object, grasp): the same energy as on the gripper X_WO X_OG
    from gfc.compose.spatial import GraspClearOfColumn

    g = GraspClearOfColumn((0.0, 0.4), 0.4, 0.2, WRIST_E)
    X_WO = gm.make((0.35, 0.45, 0.05), gm.rot_z(0.7))
    X_OG = gm.inverse(X_WO) @ near
    assert _e(g, X_WO, X_OG) == pytest.approx(_e(e, near), rel=1e-9)


def test_footprint_inside_keeps_the_object_in_from_the_walls() -> None:
    """A cube in the small box (14 cm inside): free at the centre, turned or not; 4 cm off
    centre its side comes within 0.75 cm of the wall, short of the 2 cm slack; and the cost
    grows with the excess, along the box's own axes."""
    import torch

    from gfc.compose.spatial import FootprintInside
    from gfc.tasks.compile import footprint

    c, h = footprint("cube")
    yaw = 0.4                                    # the box turned on the table
    u = np.array([np.cos(yaw), np.sin(yaw)])
    f = FootprintInside(c, h, (0.6, 0.3), u, (0.07, 0.07), 0.02)

    def e(dx: float, dy: float, turn: float) -> float:
        p = np.r_[np.array([0.6, 0.3]) + dx * u + dy * np.array([-u[1], u[0]]), 0.02]
        X = gm.make(p, gm.rot_z(yaw + turn))
        return float(f.energy(torch.as_tensor(gm.pose_to_vec9(X))[None]).numpy()[0])

    assert e(0.0, 0.0, 0.0) == 0.0 == e(0.0, 0.0, np.pi / 4) == e(0.02, 0.0, 0.0)
    assert 0.0 < e(0.04, 0.0, 0.0) < e(0.05, 0.0, 0.0)
    assert e(0.0, -0.04, 0.0) == pytest.approx(e(0.04, 0.0, 0.0)) and e(0.04, 0.0, 0.0) > 0
    np.testing.assert_allclose(e(0.04, 0.0, 0.0), ((0.04 + 0.0225 + 0.02 - 0.07) / 0.5) ** 2,
                               rtol=1e-5)
    assert e(0.025, 0.0, np.pi / 4) > e(0.025, 0.0, 0.0) == 0.0  # turned, it reaches further


def test_footprint_inside_agrees_with_the_simulators_in_box_test() -> None:
    """The hammer's footprint kept inside the hammer box's walls (no slack) costs nothing
    exactly when the simulator's in-box test (without its tolerance) holds, over poses turned
    and shifted at random in a turned box."""
    import torch

    from gfc.compose.spatial import FootprintInside
    from gfc.sim.scene import in_box_pose
    from gfc.tasks.compile import footprint

    X_Wbox = gm.make((0.6, -0.3, 0.0), gm.rot_z(0.3))
    X_WT = pr.support_frame("hammer_box", X_Wbox)
    f = FootprintInside(*footprint("hammer"), X_WT[:2, 3], X_WT[:2, 0],
                        np.asarray(pr.BOX_INNER["hammer_box"]) / 2, 0.0)
    rng = np.random.default_rng(0)
    agree, inside = 0, 0
    for _ in range(300):
        X_WO = in_box_pose("hammer", X_Wbox, rng.uniform(-0.04, 0.04), rng.uniform(-0.05, 0.05),
                           rng.uniform(-0.4, 0.4), box_kind="hammer_box")
        ok = pr.in_box("hammer", X_WO, "hammer_box", X_Wbox, tol=1e-9)
        cost = float(f.energy(torch.as_tensor(gm.pose_to_vec9(X_WO))[None])[0])
        agree += (cost == 0.0) == ok
        inside += ok
    assert agree == 300
    assert 30 < inside < 270


def test_grasp_on_a_bar_closes_square_across_it() -> None:
    """A grasp of the hammer's handle from above, its fingers across the handle, costs
    nothing, and so does one rolled 10 degrees about the handle or turned 40 degrees about its
    own approach axis (the pads still flat on the handle's sides). Rolled 40 degrees about the
    handle — the fingers on two of its edges, the grasp that fell out of the receiving hand
    at Hammer Place's hand-overs — it costs the squared shortfall of |cos| to the nearest
    side over SQUEEZE_LEVER, above the ranking's tolerance. A cube (no long axis) is free
    of the term: along its diagonal too, which a cube in a box is grasped by."""
    from gfc.compose.spatial import SQUEEZE_LEVER
    from gfc.eval.planner import CONSTRAINT_TOL
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import GRASP_SQUARE_COS, grasp_clear

    k = KINDS["hammer"]
    handle = next(p for p in k.parts if p.name == "handle")
    X_OP = k.part_pose_O(handle)
    holding = grasp_clear("hammer")

    def on_handle(roll_deg: float, yaw_deg: float = 0.0) -> np.ndarray:
        # E 1 cm under the handle's top face, approaching down, then rolled about the
        # handle's axis (x) through its centre line and turned about E's own z
        R = gm.rot_x(np.deg2rad(roll_deg)) @ gm.rot_x(np.pi) @ gm.rot_z(np.deg2rad(yaw_deg))
        p = gm.rot_x(np.deg2rad(roll_deg)) @ np.array([0.0, 0.0, handle.size[2] / 2 - 0.01])
        return X_OP @ gm.make(p, R)

    assert _e(holding, on_handle(0.0)) == 0.0
    assert _e(holding, on_handle(10.0)) == 0.0
    assert _e(holding, on_handle(0.0, 40.0)) == 0.0
    rolled = on_handle(40.0)
    got = _e(holding, rolled)
    holding.square_cos = None
    before = _e(holding, rolled)
    assert before == 0.0 and got > CONSTRAINT_TOL
    cos = np.cos(np.deg2rad(40.0))
    assert got == pytest.approx(((GRASP_SQUARE_COS - cos) * SQUEEZE_LEVER / POS_SCALE) ** 2,
                                rel=1e-6)
    cube = grasp_clear("cube")
    assert float(cube.lax.abs().sum()) == 0.0          # no long axis
    top = KINDS["cube"].aabb_O()[1][2]
    for R in (gm.rot_x(np.pi), gm.rot_y(np.pi / 2), gm.rot_x(np.pi / 2),
              gm.rot_x(np.pi) @ gm.rot_z(np.pi / 4)):
        X = gm.make(R @ np.array([0.0, 0.0, -(top - 0.01)]), R)
        assert _e(cube, X) == 0.0


def test_grasp_on_a_bar_does_not_close_along_it() -> None:
    """A grasp from above turned about its approach axis keeps costing nothing up to 45
    degrees from square; turned 70 degrees, its fingers closing nearly along the handle
    (those slipped in Hammer Place's pick and hand-over scans), it costs the squared excess
    of |cos| to the handle's axis over BAR_ALONG_COS, over SQUEEZE_LEVER, which the
    projected square term alone left at zero. On the head (its long axis O's y) the same.
    Other kinds keep the projected term alone."""
    from gfc.compose.spatial import BAR_ALONG_COS, SQUEEZE_LEVER
    from gfc.eval.planner import CONSTRAINT_TOL
    from gfc.geometry import POS_SCALE
    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import grasp_clear

    k = KINDS["hammer"]
    holding = grasp_clear("hammer")

    def from_above(part_name: str, yaw_deg: float) -> np.ndarray:
        part = next(p for p in k.parts if p.name == part_name)
        X_OP = k.part_pose_O(part)
        # square across the part: closing along O's y on the handle, O's x on the head
        base = 0.0 if part_name == "handle" else 90.0
        R = gm.rot_x(np.pi) @ gm.rot_z(np.deg2rad(base + yaw_deg))
        return X_OP @ gm.make(np.array([0.0, 0.0, part.size[2] / 2 - 0.01]), R)

    assert _e(holding, from_above("handle", 44.0)) == 0.0
    square_cos = holding.square_cos
    want = ((np.sin(np.deg2rad(70.0)) - BAR_ALONG_COS) * SQUEEZE_LEVER / POS_SCALE) ** 2
    assert want > CONSTRAINT_TOL
    for part_name in ("handle", "head"):
        X = from_above(part_name, 70.0)
        got = _e(holding, X)
        holding.square_cos = None      # the finger boxes and the hold alone
        rest = _e(holding, X)
        holding.square_cos = square_cos
        # seen along the bar the closing axis lies on a side: the along term is all it adds
        assert got - rest == pytest.approx(want, rel=1e-6), part_name
    # measured on the hammer alone: the other kinds' grasp energies are as they were
    assert all(grasp_clear(kind).along_cos is None for kind in ("nail", "lid", "pot"))


def test_centring_a_grasp_moves_it_rather_than_rolling_it() -> None:
    """A side grasp of the handle closing across its height, 2 cm above its centre line, is
    off centre between the fingers; the term's gradient moves the grasp's position, not its
    closing axis (rolled, the fingers met the term by pinching the handle's edges)."""
    import torch

    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import grasp_clear

    k = KINDS["hammer"]
    handle = next(p for p in k.parts if p.name == "handle")
    X_OP = k.part_pose_O(handle)
    # approach along -y of the handle, fingers closing along its z, E 2 cm above the centre
    R = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    X = X_OP @ gm.make((0.0, 0.004, 0.02), R)
    holding = grasp_clear("hammer")
    x = torch.tensor(gm.pose_to_vec9(X)[None], requires_grad=True)
    e = holding.energy(x)
    assert float(e.detach()[0]) > 0.0
    (g,) = torch.autograd.grad(e.sum(), x)
    g = g[0].numpy()
    assert abs(g[2]) > 0.0 and g[2] > 0.0               # descent lowers it toward the centre
    assert np.abs(g[3:]).max() < 1e-9                   # and leaves the rotation as it is


def test_placing_hand_clear_of_the_box_walls_is_the_rankings_check() -> None:
    """Hammer Place's place into the box carries a constraint on the releasing gripper: its
    hand and wrist clear of the box's walls. It costs nothing exactly where the ranking's
    wall check (gripper_clears_walls) passes, over release poses around the box, turned and
    tilted at random; a hand lowered across a wall costs more the deeper it goes."""
    from gfc.sim.scene import make_task_scene
    from gfc.skills.place import gripper_clears_walls
    from gfc.tasks import task_path
    from gfc.tasks.compile import compile_task
    from gfc.tasks.spec import load_task
    from test_tasks import StubLibrary

    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, make_task_scene("hammer_place", 0), StubLibrary())
    (f,) = [f for f in ct.graph.spatial if f.name.startswith("hand clear of box's walls")]
    box = ct.scene.object("box")
    rng = np.random.default_rng(0)
    agree = clear = 0
    for _ in range(300):
        p = box.X_WO[:3, 3] + rng.uniform((-0.2, -0.2, -0.08), (0.2, 0.2, 0.1))
        R = gm.rot_x(np.pi) @ gm.rot_z(rng.uniform(-np.pi, np.pi)) @ gm.rot_x(
            rng.uniform(-0.4, 0.4))
        X_WE = gm.make(p, R)
        ok = gripper_clears_walls(X_WE, box.kind, box.X_WO)
        agree += (_e(f.energy, X_WE) == 0.0) == ok
        clear += ok
    assert agree == 300
    assert 30 < clear < 270
    # straight down over a side wall (in the box's frame), the fingertips 2, 4 and 6 cm
    # under the box's centre: the hand's lowest face 1.5, 3.5 and 5.5 cm into the wall
    es = [_e(f.energy, box.X_WO @ gm.make((0.0, 0.105, z), gm.rot_x(np.pi)))
          for z in (0.0, -0.02, -0.04, -0.06)]
    assert es[0] == 0.0 < es[1] < es[2] < es[3]
