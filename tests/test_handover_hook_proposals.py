"""Data proposals of the cube hand-over and of Push / Pull: simulator-free geometry."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from gfc import geometry as gm
from gfc.data import episodes as ep
from gfc.sim.objects import KINDS
from gfc.sim.scene import arm_base_pose
from gfc.skills.pick import top_grasp
from gfc.skills.regrasp import grippers_clear


def _radial(c: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    th = np.arctan2(c[1], c[0])
    u, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    return float((c - a[:2]) @ u), float((c - a[:2]) @ n)


def test_hook_proposals_keep_the_bar_clear_of_the_cube_and_on_its_line():
    """Push puts the hook's bar behind the cube, Pull beyond it, the handle beside it: clear of
    a cube at any yaw, the cube's centre within the bar's span; a Pull stops short of the
    base."""
    rng = np.random.default_rng(0)
    bar = next(p for p in KINDS["hook"].parts if p.name == "hook")
    X_OP = KINDS["hook"].part_pose_O(bar)
    bar_u, lo_n, hi_n = X_OP[0, 3], X_OP[1, 3] - bar.size[1] / 2, X_OP[1, 3] + bar.size[1] / 2
    reach = 0.0225 * np.sqrt(2) + bar.size[0] / 2                    # cube yawed 45° + bar
    for direction in (1.0, -1.0):
        for _ in range(200):
            c = np.array([rng.uniform(0.4, 0.7), rng.uniform(-0.35, 0.35), 0.0225])
            x, y, r, theta = ep.propose_hook(c, direction, rng)
            back, side = _radial(c[:2], np.array([x, y]))
            gap = (back - bar_u) * direction                           # bar to cube centre
            assert gap > reach
            assert lo_n + 0.02 < side < hi_n - 0.02                    # the bar spans the cube
            assert abs(theta - np.arctan2(c[1], c[0])) < 0.3
            if direction > 0:
                assert gap - reach < 2 * r / 3                         # a third of r remains
            else:
                assert np.hypot(x, y) - r >= ep.PULL_END_FROM_BASE - 1e-9


def _world_stub() -> SimpleNamespace:
    bases = {a: arm_base_pose(a) for a in ("left", "right")}
    return SimpleNamespace(X_WB=bases, other=lambda a: "right" if a == "left" else "left")


def test_facing_handover_points_the_giver_at_the_receiver():
    w = _world_stub()
    rng = np.random.default_rng(1)
    for giver in ("left", "right"):
        v = w.X_WB[w.other(giver)][:3, 3] - w.X_WB[giver][:3, 3]
        v /= np.linalg.norm(v)
        for _ in range(50):
            R = ep.facing_rotation(w, giver, rng)
            assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
            z = R[:, 2]
            assert z @ v > np.cos(ep.HANDOVER_FACING_YAW + ep.HANDOVER_FACING_TILT) - 1e-9
            assert -np.sin(ep.HANDOVER_FACING_TILT) - 1e-9 <= z[2] <= 1e-9


def test_opposing_grasp_takes_the_free_faces_clear_of_the_giver():
    """The receiving grasp approaches opposite the giver, closes across the faces the giver's
    fingers leave free, and its open gripper keeps clear of the giver's (grippers_clear, the
    check a hand-over's candidates pass)."""
    rng = np.random.default_rng(2)
    half = KINDS["cube"].parts[0].size[0] / 2
    clear = 0
    for _ in range(200):
        yaw = float(rng.integers(4)) * np.pi / 2 + rng.normal(0.0, 0.12)  # as Pick's
        X_OE_g = top_grasp(half - rng.uniform(0.006, 0.025), yaw, x=rng.normal(0.0, 0.003),
                           y=rng.normal(0.0, 0.003))
        X_OE_g = gm.make(R=gm.rot_x(float(rng.choice([0, np.pi / 2, np.pi])))) @ X_OE_g
        X_OG = ep.propose_opposing_grasp("cube", X_OE_g, rng)
        assert X_OG[:3, 2] @ X_OE_g[:3, 2] < -0.9                   # facing the giver
        assert abs(X_OG[:3, 1] @ X_OE_g[:3, 1]) < 0.01              # the other faces
        assert np.all(np.abs(X_OG[:3, 3]) < half)                   # inside the cube
        X_WO = gm.make((0.5, 0.0, 0.3), gm.rot_z(rng.uniform(-np.pi, np.pi)))
        clear += grippers_clear(X_WO @ X_OG, X_WO @ X_OE_g)
    assert clear >= 190
