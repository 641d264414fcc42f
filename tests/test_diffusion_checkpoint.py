"""Checkpoints: round trip, contents, periodic writes, refusal of corrupt ones; `gfc train`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from gfc.cli import main as gfc_main
from gfc.diffusion import (
    TrainConfig,
    build_network,
    checkpoint_paths,
    load_learned_factor,
    parse_signature,
    train_model,
)
from gfc.diffusion.checkpoint import sha256_file
from gfc.diffusion.train import with_overrides
from gfc.errors import CheckpointError
from gfc.version import __version__

FACTOR = {"name": "toy", "nodes": [
    {"name": "s0", "dim": 2, "role": "pre"},
    {"name": "a0", "dim": 1, "role": "action"},
    {"name": "s1", "dim": 2, "role": "effect"},
]}
SIG = parse_signature(FACTOR)
QUICK = with_overrides(TrainConfig(), steps=6, batch_size=16, checkpoint_every=2, warmup_steps=2)


def _data(n: int = 64, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 5)).astype(np.float32) * 0.3


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ckpt") / "toy"
    train_model(_data(), SIG, config=QUICK, out=out)
    return out


def _copy(ckpt: Path, dest: Path) -> Path:
    w, m = checkpoint_paths(ckpt)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / w.name).write_bytes(w.read_bytes())
    (dest / m.name).write_bytes(m.read_bytes())
    return dest / ckpt.name


def test_paths_name_one_checkpoint(tmp_path: Path) -> None:
    w, m = checkpoint_paths(tmp_path / "pick.hammer")
    assert (w.name, m.name) == ("pick.hammer.safetensors", "pick.hammer.json")
    assert checkpoint_paths(w) == (w, m) == checkpoint_paths(m)


def test_round_trip_and_contents(ckpt: Path) -> None:
    w, m = checkpoint_paths(ckpt)
    meta = json.loads(m.read_text())
    assert meta["format"] == "gfc.skill-checkpoint" and meta["gfc_version"] == __version__
    assert meta["signature"] == {"name": "toy", "nodes": [
        {"name": "s0", "dim": 2, "role": "pre", "kind": "pre:2"},
        {"name": "a0", "dim": 1, "role": "action", "kind": "action:1"},
        {"name": "s1", "dim": 2, "role": "effect", "kind": "effect:2"}]}
    assert meta["normalization"] == {"kind": "identity"}
    assert meta["preconditioning"]["sigma_data"] == 0.5
    assert meta["schedule"] == {"sigma_min": 0.01, "sigma_max": 5.0, "kind": "karras", "rho": 7.0}
    assert meta["network"]["kwargs"]["hidden_size"] == 128
    assert meta["training"]["config"]["steps"] == 6 and meta["training"]["complete"] is True
    assert meta["training"]["data"]["samples"] == 64
    assert meta["weights"]["sha256"] == sha256_file(w)
    f1, f2 = load_learned_factor(ckpt), load_learned_factor(m)
    assert f1.node_dims == (2, 1, 2) and f1.roles == ("pre", "action", "effect")
    x = torch.randn(10, 5)
    torch.testing.assert_close(f1.score(x, 0.1), f2.score(x, 0.1))
    assert not [p for p in w.parent.iterdir() if p.name.endswith(".tmp")]


def test_same_seed_same_weights(tmp_path: Path, ckpt: Path) -> None:
    train_model(_data(), SIG, config=QUICK, out=tmp_path / "again")
    assert sha256_file(checkpoint_paths(tmp_path / "again")[0]) == \
        sha256_file(checkpoint_paths(ckpt)[0])
    train_model(_data(), SIG, config=with_overrides(QUICK, seed=1), out=tmp_path / "other")
    assert sha256_file(checkpoint_paths(tmp_path / "other")[0]) != \
        sha256_file(checkpoint_paths(ckpt)[0])


def test_periodic_checkpoints(tmp_path: Path) -> None:
    out = tmp_path / "periodic"
    seen: list[tuple[int, int, bool]] = []

    def look(step: int, loss: float) -> None:
        m = checkpoint_paths(out)[1]
        if m.exists():
            t = json.loads(m.read_text())["training"]
            seen.append((step, t["steps_done"], t["complete"]))
            load_learned_factor(out)   # every intermediate pair is consistent

    train_model(_data(), SIG, config=QUICK, out=out, callback=look)
    assert (2, 2, False) in seen and (4, 4, False) in seen
    assert json.loads(checkpoint_paths(out)[1].read_text())["training"]["complete"] is True


def test_flipped_byte_is_refused(tmp_path: Path, ckpt: Path) -> None:
    c = _copy(ckpt, tmp_path)
    w = checkpoint_paths(c)[0]
    blob = bytearray(w.read_bytes())
    blob[len(blob) // 2] ^= 0x01
    w.write_bytes(bytes(blob))
    with pytest.raises(CheckpointError, match="content hash mismatch") as e:
        load_learned_factor(c)
    assert str(w) in str(e.value)


def test_missing_json_is_refused(tmp_path: Path, ckpt: Path) -> None:
    c = _copy(ckpt, tmp_path)
    m = checkpoint_paths(c)[1]
    m.unlink()
    with pytest.raises(CheckpointError, match="JSON is missing") as e:
        load_learned_factor(c)
    assert str(m) in str(e.value)


def test_missing_weights_and_bad_json_are_refused(tmp_path: Path, ckpt: Path) -> None:
    c = _copy(ckpt, tmp_path / "a")
    checkpoint_paths(c)[0].unlink()
    with pytest.raises(CheckpointError, match="weights file is missing"):
        load_learned_factor(c)
    c = _copy(ckpt, tmp_path / "b")
    m = checkpoint_paths(c)[1]
    m.write_text(m.read_text()[:-20])
    with pytest.raises(CheckpointError, match="does not parse") as e:
        load_learned_factor(c)
    assert str(m) in str(e.value)


def test_edited_signature_is_refused(tmp_path: Path, ckpt: Path) -> None:
    c = _copy(ckpt, tmp_path)
    m = checkpoint_paths(c)[1]
    meta = json.loads(m.read_text())
    meta["signature"]["nodes"][1]["dim"] = 2
    m.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="signature") as e:
        load_learned_factor(c)
    assert str(m) in str(e.value)


def test_wrong_signature_for_the_graph_is_refused(ckpt: Path) -> None:
    with pytest.raises(CheckpointError, match="signature mismatch") as e:
        load_learned_factor(ckpt, expected_node_dims=[2, 2, 2])
    assert "toy" in str(e.value) and "[2, 1, 2]" in str(e.value)


def test_learned_factor_in_a_graph_file(tmp_path: Path, ckpt: Path) -> None:
    graph_mod = pytest.importorskip("gfc.graph")
    c = _copy(ckpt, tmp_path / "models")
    doc = {
        "nodes": {"s0": {"dim": 2, "observed": [0.1, 0.0]}, "a0": {"dim": 1}, "s1": {"dim": 2},
                  "a1": {"dim": 1}, "s2": {"dim": 2}},
        "temporal": [
            {"name": "step0", "nodes": ["s0", "a0", "s1"],
             "model": {"kind": "learned", "checkpoint": f"models/{c.name}"}},
            {"name": "step1", "nodes": ["s1", "a1", "s2"],
             "model": {"kind": "learned", "checkpoint": f"models/{c.name}"}},
        ],
    }
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(doc))
    graph = graph_mod.load_graph(path)
    models = [f.model for f in graph.temporal]
    assert models[0] is models[1]          # one model object: one forward pass per step
    doc["nodes"]["s2"] = {"dim": 3}
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(Exception, match="dim"):
        graph_mod.load_graph(path)


def test_gfc_train_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    x = _data(40)
    np.savez(tmp_path / "data.npz", s0=x[:, :2], a0=x[:, 2], s1=x[:, 3:])
    (tmp_path / "factor.yaml").write_text(yaml.safe_dump(FACTOR))
    rc = gfc_main(["train", str(tmp_path / "data.npz"), "--factor", str(tmp_path / "factor.yaml"),
                   "--out", str(tmp_path / "out" / "toy"), "--steps", "3", "--seed", "2",
                   "--quiet"])
    assert rc == 0
    f = load_learned_factor(tmp_path / "out" / "toy")
    assert f.meta["training"]["config"]["seed"] == 2
    assert f.meta["training"]["data"]["file"].endswith("data.npz")
    # a data file that does not match the factor: a clear error, exit status 2
    np.savez(tmp_path / "bad.npz", s0=x[:, :2], a0=x[:, 2])
    rc = gfc_main(["train", str(tmp_path / "bad.npz"), "--factor", str(tmp_path / "factor.yaml"),
                   "--out", str(tmp_path / "bad"), "--steps", "1", "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "bad.npz" in err and "s1" in err


def test_edm_output_scaling_round_trips(tmp_path: Path) -> None:
    """A network trained with EDM's c_out reloads with it: its c_out is σ_data·c_in, not σ·c_in,
    and the reloaded factor scores as the trained one."""
    cfg = with_overrides(QUICK, preconditioning="edm-v1", checkpoint_every=0)
    res = train_model(_data(), SIG, config=cfg, out=tmp_path / "edm")
    meta = json.loads(checkpoint_paths(tmp_path / "edm")[1].read_text())
    assert meta["preconditioning"]["kind"] == "edm-v1"
    f = load_learned_factor(tmp_path / "edm")
    cond = f.network.condition(torch.tensor([0.1]))
    torch.testing.assert_close(cond.c_out, 0.5 * cond.c_in)
    x = torch.randn(10, 5)
    torch.testing.assert_close(f.score(x, 0.1), res.model.score(x, 0.1))
    with pytest.raises(ValueError, match="preconditioning"):
        with_overrides(QUICK, preconditioning="nope")


POSE_FACTOR = parse_signature({"name": "handover", "nodes": [
    {"name": "obj", "dim": 9, "role": "pre", "kind": "pose"},
    {"name": "other", "dim": 9, "role": "pre", "kind": "pose"},
    {"name": "grasp", "dim": 9, "role": "action"},
]})


def test_relative_token_is_the_pose_in_the_frame_node() -> None:
    """relative_pose9 of two poses is the second in the first's frame (gfc.geometry's layout);
    a relative token needs two pose nodes."""
    from gfc import geometry as gm
    from gfc.diffusion.network import relative_pose9

    rng = np.random.default_rng(3)

    def pose() -> np.ndarray:
        q = rng.normal(size=4)
        x, y, z, w = q / np.linalg.norm(q)
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        return gm.make(rng.normal(size=3) * 0.3, R)

    A, B = [pose() for _ in range(5)], [pose() for _ in range(5)]
    got = relative_pose9(torch.tensor(np.stack([gm.pose_to_vec9(a) for a in A])),
                         torch.tensor(np.stack([gm.pose_to_vec9(b) for b in B])))
    want = np.stack([gm.pose_to_vec9(gm.inverse(a) @ b) for a, b in zip(A, B, strict=True)])
    np.testing.assert_allclose(got.numpy(), want, atol=1e-12)
    with pytest.raises(ValueError, match="pose nodes"):
        build_network(SIG.nodes, "GFC-XS", relative=[(0, 2)])     # 2-D nodes


def test_gfc_train_relative_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    x = np.random.default_rng(2).normal(size=(40, 27)).astype(np.float32) * 0.3
    np.savez(tmp_path / "data.npz", obj=x[:, :9], other=x[:, 9:18], grasp=x[:, 18:])
    (tmp_path / "factor.yaml").write_text(yaml.safe_dump(POSE_FACTOR.to_dict()))
    args = ["train", str(tmp_path / "data.npz"), "--factor", str(tmp_path / "factor.yaml"),
            "--steps", "2", "--quiet"]
    assert gfc_main([*args, "--out", str(tmp_path / "rel"), "--relative", "obj:other"]) == 0
    assert load_learned_factor(tmp_path / "rel").network.relative == ((0, 1),)
    capsys.readouterr()
    for bad in ("obj", "obj:obj", "obj:nope"):
        assert gfc_main([*args, "--out", str(tmp_path / "bad"), "--relative", bad]) == 2
        err = capsys.readouterr().err
        assert "--relative" in err and "FRAME:NODE" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad.json").exists()


def test_relative_tokens_round_trip_and_stack(tmp_path: Path) -> None:
    """A network with a relative token reloads as trained, and the stacked (batched) pass
    computes its tokens as the network does; networks without it stack apart."""
    from gfc.diffusion.factor import StackedFactors, stack_key

    data = np.random.default_rng(1).normal(size=(64, 27)).astype(np.float32) * 0.3
    cfg = with_overrides(QUICK, relative=(("obj", "other"),), checkpoint_every=0)
    res = train_model(data, POSE_FACTOR, config=cfg, out=tmp_path / "rel")
    meta = json.loads(checkpoint_paths(tmp_path / "rel")[1].read_text())
    assert meta["network"]["kwargs"]["relative"] == [[0, 1]]
    f = load_learned_factor(tmp_path / "rel")
    assert f.network.relative == ((0, 1),) and len(f.network.rel_encoders) == 1
    x = torch.randn(10, 27)
    torch.testing.assert_close(f.score(x, 0.1), res.model.score(x, 0.1))
    other = train_model(data, POSE_FACTOR, config=with_overrides(cfg, seed=5)).model
    plain = train_model(data, POSE_FACTOR, config=with_overrides(QUICK, checkpoint_every=0))
    assert "relative" not in plain.model.network.settings
    assert stack_key(f) == stack_key(other) != stack_key(plain.model)
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():       # six steps leave the adaLN gates near zero: make every path count
        for m in (f, other):
            for p in m.network.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=gen))
            m.network.fold_node_io()
            m._cond.clear()
    xs = torch.randn(3, 10, 27) * 0.5
    stacked = StackedFactors([f, other, f])
    got = stacked.eps(xs, 0.2)
    for i, m in enumerate((f, other, f)):
        torch.testing.assert_close(got[i], m.eps(xs[i], 0.2), atol=1e-6, rtol=1e-6)
    stacked.relative, stacked.rel = [], []
    assert (stacked.eps(xs, 0.2) - got).abs().max() > 1e-3   # the tokens are in the pass
    with pytest.raises(ValueError, match="does not have"):
        train_model(data, POSE_FACTOR, config=with_overrides(QUICK, relative=(("obj", "x"),)))
