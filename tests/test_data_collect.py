"""Skill data collection: round trip through the shards, resume after a kill, ReGrasp rows."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gfc import geometry as gm
from gfc.data.collect import CRASH_ENV, collect, training_matrix
from gfc.data.episodes import chunk_seed, run_chunk
from gfc.data.models import ModelKey, all_models, find_models, model_by_name
from gfc.data.store import ModelStore
from gfc.errors import GFCError

KEY = model_by_name("pick_cube")
ATTEMPTS = 3
TARGET = 5


def _collect(root: Path, **kw: object) -> dict:
    return collect([KEY], root, seed=3, workers=2, target=TARGET, attempts=ATTEMPTS,
                   progress=False, **kw)  # type: ignore[arg-type]


def _dataset(root: Path) -> dict[str, np.ndarray]:
    return ModelStore.open(root, KEY.name).load()


@pytest.fixture(scope="module")
def reference_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ref")
    _collect(root)
    return root


@pytest.fixture(scope="module")
def reference(reference_root: Path) -> dict[str, np.ndarray]:
    return _dataset(reference_root)


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-9, err_msg=k)


def test_catalogue_signatures():
    names = [k.name for k in all_models()]
    assert len(names) == len(set(names))
    assert model_by_name("pick_hammer").node_names == (
        "pre_obj", "pre_ee", "action", "effect_obj", "effect_ee")
    assert model_by_name("place_hammer_hammer_box").node_names == (
        "pre_obj", "pre_ee", "pre_target", "action", "effect_obj", "effect_ee")
    assert model_by_name("regrasp_hammer").node_names == (
        "pre_obj", "pre_other_ee", "action", "effect_ee")
    push = model_by_name("push_cube")
    assert push.node_dims == (9, 9, 9, 4, 9, 9, 9)
    with pytest.raises(GFCError, match="unknown skill"):
        find_models("juggle")
    with pytest.raises(GFCError, match="no pick model for object"):
        find_models("pick", "anvil")


def test_collect_round_trip(tmp_path: Path, reference_root: Path,
                            reference: dict[str, np.ndarray]):
    st = ModelStore.open(tmp_path / "none", KEY.name)
    assert st.successes() == 0
    m = len(reference["arm"])
    assert m >= TARGET
    for n in KEY.node_names:
        assert reference[f"node/{n}"].shape == (m, 9)
    assert reference["grasp"].shape == (m, 9)
    # poses are proper 9-vectors: rotation columns orthonormal
    R = gm.vec9_to_pose(reference["node/pre_obj"])[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-6)
    x, prov = training_matrix(KEY, reference_root)
    assert x.shape == (m, 45)
    c = prov["sources"][0]["counts"]
    assert c["attempts"] == c["success"] + c["type1"] + c["type2"] + c["type3"]
    assert c["success"] == m


def test_chunk_is_a_function_of_its_seed():
    s = chunk_seed(3, KEY.name, 0)
    assert s == chunk_seed(3, KEY.name, 0) != chunk_seed(3, KEY.name, 1)


def test_worker_killed_resumes_without_loss_or_duplicates(tmp_path: Path,
                                                          reference: dict[str, np.ndarray]):
    marker = tmp_path / "crashed"
    os.environ[CRASH_ENV] = f"{KEY.name}:1:{marker}"
    try:
        _collect(tmp_path / "data")
    finally:
        del os.environ[CRASH_ENV]
    assert marker.exists()  # the worker of chunk 1 did die once
    got = _dataset(tmp_path / "data")
    _same(got, reference)
    assert len(np.unique(got["chunk"])) == len(set(got["chunk"].tolist()))


def test_process_killed_resumes_without_loss_or_duplicates(tmp_path: Path,
                                                           reference: dict[str, np.ndarray]):
    root = tmp_path / "data"
    code = ("from gfc.data.collect import collect\n"
            "from gfc.data.models import model_by_name\n"
            "if __name__ == '__main__':\n"
            f"    collect([model_by_name('{KEY.name}')], {str(root)!r}, seed=3, workers=1,\n"
            f"            target=10**6, attempts={ATTEMPTS}, progress=False)\n")
    script = tmp_path / "run.py"
    script.write_text(code)
    proc = subprocess.Popen([sys.executable, str(script)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not list((root / KEY.name).glob("shard_*.npz")):
            time.sleep(0.2)
        assert list((root / KEY.name).glob("shard_*.npz")), "no shard written in 120 s"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the whole collection, workers included
        proc.wait()
    partial = ModelStore.open(root, KEY.name)
    assert len(partial.chunks) >= 1
    _collect(root)  # resume
    _same(_dataset(root), reference)


#: a chunk whose two attempts record a transition (chunk 0 by default), so that the shapes
#: of what is recorded are checked: the hammer's chunk 0 records none since its hand-over
#: proposals come mostly from the handle's top
RECORDING_CHUNK = {"regrasp_hammer": 2}


@pytest.mark.parametrize("name", ["move_cube", "place_cube_box", "pull_cube", "regrasp_hammer"])
def test_every_collector_kind_runs(name: str):
    key: ModelKey = model_by_name(name)
    chunk = RECORDING_CHUNK.get(name, 0)
    res = run_chunk(key, chunk, chunk_seed(0, name, chunk), 2)
    c = res.counts
    assert c["attempts"] == c["success"] + c["type1"] + c["type2"] + c["type3"]
    assert c["success"] >= 1
    arrays = res.arrays()
    for n, d in zip(key.node_names, key.node_dims, strict=True):
        assert arrays[f"node/{n}"].shape == (c["success"], d)


def test_a_chunk_without_successes_loads_with_the_others(tmp_path: Path):
    from gfc.data.episodes import ChunkResult

    names = KEY.node_names
    empty = ChunkResult(KEY.name, 0, 1, {n: [] for n in names})
    full = ChunkResult(KEY.name, 1, 2, {n: [np.arange(9.0)] * 2 for n in names}, arm=[0, 1],
                       grasp=[np.arange(9.0)] * 2)
    st = ModelStore.open(tmp_path, KEY.name)
    st.add(empty, 4)
    st.add(full, 4)
    d = ModelStore.open(tmp_path, KEY.name).load()
    assert d["arm"].tolist() == [0, 1] and d["chunk"].tolist() == [1, 1]
    for n in names:
        assert d[f"node/{n}"].shape == (2, 9)


def test_mug_handle_grasps_come_from_outside_with_the_handle_between_the_fingers():
    """A mug's handle is a vertical bar: proposals approach it from outside (level to 45° from
    above), the handle lies between the open fingers, and no finger overlaps the mug's wall;
    the Pick proposals grasp it more often than not."""
    from gfc.data.episodes import is_bar, propose_bar_grasp, propose_grasp
    from gfc.sim.objects import KINDS
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    k = KINDS["mug_green"]
    handle = next(p for p in k.parts if p.name == "handle")
    assert is_bar(handle) and not any(is_bar(p) for p in k.parts if p is not handle)
    X_OH = k.part_pose_O(handle)
    walls = [p for p in k.parts if p.name.startswith("wall")]
    rng = np.random.default_rng(0)
    for _ in range(20):
        G = propose_bar_grasp("mug_green", handle, rng)
        a = G[:3, 2]                                       # approach, in O
        out = X_OH[:2, 3] / np.linalg.norm(X_OH[:2, 3])
        assert a[:2] @ out < -0.7 and -0.75 < a[2] <= 0.05
        h_E = gm.inverse(G) @ X_OH                         # the handle in the gripper frame
        assert abs(h_E[1, 3]) < 0.02 and abs(h_E[2, 3]) < 0.012
        for c, hh in GRIPPER_BOXES_E[1:3]:                 # the two fingers
            for w in walls:
                assert not gm.boxes_overlap(G @ gm.make(c), hh, k.part_pose_O(w),
                                            np.asarray(w.size) / 2)
    on_handle = 0
    for _ in range(300):
        G = propose_grasp("mug_green", rng)
        on_handle += np.linalg.norm(G[:2, 3] - X_OH[:2, 3]) < 0.02 and abs(G[2, 2]) < 0.75
    assert 0.5 < on_handle / 300 < 0.8


def test_nail_shaft_grasps_from_every_side_below_the_head():
    """A nail's shaft is a bar on the nail's own axis: proposals approach it from any side
    (not from a degenerate direction), across the shaft, most of them 3 cm or more below the
    top, so that a hammer can strike the nail while it is held; over half of the Pick
    proposals are such side grasps."""
    from gfc.data.episodes import is_bar, propose_bar_grasp, propose_grasp
    from gfc.sim.objects import KINDS

    k = KINDS["nail"]
    shaft = next(p for p in k.parts if p.name == "shaft")
    assert is_bar(shaft)
    top = k.point_O("top")[2]
    rng = np.random.default_rng(0)
    sides = []
    for _ in range(50):
        G = propose_bar_grasp("nail", shaft, rng)
        R = G[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0.99
        a = R[:, 2]
        assert -0.75 < a[2] <= 0.05                        # level to 45° from above
        assert np.linalg.norm(G[:2, 3]) < 0.01             # at the shaft
        assert abs((gm.inverse(G) @ np.array([0, 0, G[2, 3], 1.0]))[1]) < 0.01  # between
        sides.append(np.arctan2(a[1], a[0]))
    assert np.ptp(np.unwrap(np.sort(sides))) > 4.0         # from all round
    G = np.stack([propose_grasp("nail", rng) for _ in range(300)])
    side = np.abs(G[:, 2, 2]) < 0.75
    assert side.mean() > 0.5 and (G[side, 2, 3] < top - 0.03).mean() > 0.8


def test_held_grasp_domains_pot_by_its_rim_nail_handed_over_by_its_tip_end():
    """The grasp a scene's object is held by before a skill acts on it (HELD_GRASP_DOMAIN):
    Move and Place hold the pot by its rim, never a handle (Pick's proposals do take the
    handles); a nail to be handed over is held at the tip end of its shaft, never its head or
    the rest of the shaft; other skills' and kinds' samplers are the Pick proposal's."""
    import copy

    from gfc.data.episodes import _Chunk, propose_grasp
    from gfc.data.models import ModelKey
    from gfc.sim.objects import KINDS

    handle_r = KINDS["pot"].point_O("handle+y")[1]          # the handles, 13 cm out
    k = KINDS["nail"]
    shaft = next(p for p in k.parts if p.name == "shaft")
    lo = k.part_pose_O(shaft)[2, 3] - (shaft.size[2] / 2 - 0.012)   # the usable shaft's low end
    span = 2 * (shaft.size[2] / 2 - 0.012)
    rng = np.random.default_rng(0)
    pick_pot = np.stack([propose_grasp("pot", rng) for _ in range(200)])
    assert (np.linalg.norm(pick_pot[:, :2, 3], axis=1) > handle_r - 0.04).mean() > 0.2
    for key, n in ((ModelKey("place", "pot", "table"), 200), (ModelKey("move", "pot"), 50),
                   (ModelKey("regrasp", "nail"), 200)):
        c = _Chunk(key, 0, 0)
        try:
            draw = c._grasp_sampler(key.obj)
            G = np.stack([draw() for _ in range(n)])
        finally:
            c.world.close()
        if key.obj == "pot":
            r = np.linalg.norm(G[:, :2, 3], axis=1)
            assert r.max() < handle_r - 0.03 and r.min() > 0.06, (key, r.min(), r.max())
        elif key.obj == "nail":
            z = G[:, 2, 3]
            assert z.min() >= lo - 1e-9 and z.max() <= lo + 0.3 * span + 1e-9
            assert np.linalg.norm(G[:, :2, 3], axis=1).max() < 0.01   # at the shaft
    # the default is Pick's proposal, draw for draw
    c = _Chunk(ModelKey("place", "nail", "table"), 0, 0)
    try:
        twin = copy.deepcopy(c.rng)
        a = c._grasp_sampler("nail")()
    finally:
        c.world.close()
    assert np.allclose(a, propose_grasp("nail", twin))
