"""The Panda's reachability map (gfc.sim.reach): its kinematics, the shipped file, its use."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

from gfc import geometry as gm
from gfc.cli import main
from gfc.errors import GFCError
from gfc.sim import reach
from gfc.sim.arm import HOME_Q, Q_HIGH, Q_LOW, KinematicArm
from gfc.sim.planning import load_panda


@pytest.fixture(scope="module")
def kin():
    c = pb.connect(pb.DIRECT)
    body = load_panda(c, np.eye(4), self_collision=False)
    yield KinematicArm(c, body, np.eye(4))
    pb.disconnect(c)


def test_fk_matches_pybullet_grasp_frame(kin):
    q = np.random.default_rng(0).uniform(Q_LOW, Q_HIGH, (50, 7))
    ours = reach.fk_BE(q)
    theirs = np.stack([kin.fk(qi) for qi in q])
    assert np.abs(ours - theirs).max() < 1e-5


def test_shipped_map_is_a_superset_of_a_small_rebuild():
    shipped = reach.reach_map()
    small = reach.build_reach_map(samples=400_000)   # the first batches of the same stream
    assert np.all(shipped.counts[small.counts > 0] > 0)
    assert 0.1 < (shipped.counts > 0).mean() < 0.5


def test_reachable_poses_and_far_ones():
    q = np.random.default_rng(5).uniform(Q_LOW, Q_HIGH, (500, 7))
    X = reach.fk_BE(q)                    # poses the arm does reach, from another stream
    assert reach.reachable_BE(X).mean() > 0.97
    assert reach.reachable_BE(reach.fk_BE(HOME_Q))
    far = X.copy()
    far[:, :3, 3] *= 0.0
    far[:, :3, 3] += (1.3, 0.0, 0.3)      # 1.3 m out: beyond the arm, inside the map's box
    assert not reach.reachable_BE(far).any()
    outside = gm.make((5.0, 0.0, 0.0))     # outside the map's box altogether
    assert not reach.reachable_BE(outside)


def test_bad_map_files_are_refused(tmp_path: Path, monkeypatch):
    bad = tmp_path / "reach.npz"
    bad.write_bytes(b"not a map")
    with pytest.raises(GFCError, match="reach.npz"):
        reach.load_reach_map(bad)
    monkeypatch.setattr(reach, "SAMPLES", 200_000)
    path = reach.save_reach_map(reach.build_reach_map(samples=200_000), tmp_path / "r.npz")
    assert reach.load_reach_map(path).counts.shape == (*reach.SHAPE, reach.DIRECTIONS)
    monkeypatch.setattr(reach, "SAMPLES", 300_000)
    with pytest.raises(GFCError, match="other settings"):
        reach.load_reach_map(path)


def test_build_reach_cli_writes_a_loadable_map(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.setattr(reach, "SAMPLES", 200_000)
    out = tmp_path / "m.npz"
    assert main(["build-reach", "--out", str(out)]) == 0
    assert "cells reached" in capsys.readouterr().out
    m = reach.load_reach_map(out)
    assert np.array_equal(m.counts > 0, reach.build_reach_map(samples=200_000).counts > 0)


def test_numerical_ik_agrees_with_pybullets_ik(kin):
    """solvable_BE against the executors' IK (pybullet, 100 restarts) on random gripper poses
    in front of the arm: the same answer for every pose; poses the arm was put in are
    solvable, and poses in reached cells of the map are not all solvable (why it exists)."""
    rng = np.random.default_rng(3)
    n = 40
    P = rng.uniform((0.1, -0.8, -0.1), (0.9, 0.8, 0.8), (n, 3))
    quats = rng.normal(size=(n, 4))
    X = np.stack([gm.make(P[i], gm.quat_to_matrix(quats[i] / np.linalg.norm(quats[i])))
                  for i in range(n)])
    ours = reach.solvable_BE(X)
    theirs = np.array([kin.ik(x, rng=np.random.default_rng(i)) is not None
                       for i, x in enumerate(X)])
    assert 0.2 < theirs.mean() < 0.8           # a mix of both answers
    assert np.array_equal(ours, theirs)
    assert (reach.reachable_BE(X) & ~ours).any()
    q = rng.uniform(Q_LOW + 0.05, Q_HIGH - 0.05, (20, 7))
    assert reach.solvable_BE(reach.fk_BE(q)).all()
    assert reach.solvable_BE(reach.fk_BE(q)[:3].reshape(3, 4, 4)).shape == (3,)
    assert not reach.solvable_BE(gm.make((1.3, 0.0, 0.3)))
    assert reach.solvable_BE(np.zeros((0, 4, 4))).shape == (0,)
