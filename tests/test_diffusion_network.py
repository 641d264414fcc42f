"""The score network and the learned factor: shapes, initialisation, batching, conditioning."""

from __future__ import annotations

import pytest
import torch

from gfc.compose.factors import TemporalModel
from gfc.diffusion import LearnedFactor, NodeSpec, build_network, parse_signature
from gfc.diffusion.network import NETWORK_CONFIGS
from gfc.diffusion.schedule import DEFAULT_SCHEDULE

SIG = parse_signature({"name": "toy", "nodes": [
    {"name": "s0", "dim": 2, "role": "pre"},
    {"name": "e0", "dim": 3, "role": "pre"},
    {"name": "a0", "dim": 1, "role": "action"},
    {"name": "s1", "dim": 2, "role": "effect"},
]})


def _randomised(net: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """A network with every weight random (initialisation zeroes the adaLN and decoders)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.1)
    return net.eval()


def test_table_s1_config() -> None:
    cfg = NETWORK_CONFIGS["GFC-S"]
    assert cfg == dict(hidden_size=128, depth=2, num_heads=2, mlp_ratio=2.0, dropout=0.1)
    net = build_network(SIG.nodes)
    assert len(net.blocks) == 2 and net.hidden_size == 128
    assert net.blocks[0].attn.num_heads == 2
    assert net.blocks[0].mlp.fc1.out_features == 256
    assert net.blocks[0].mlp.drop.p == 0.1


def test_encoders_keyed_by_kind_and_role() -> None:
    net = build_network(SIG.nodes)
    # s0 (pre:2) and e0 (pre:3) differ in kind; s1 is an effect: 4 distinct keys
    assert sorted(net.encoders) == ["action:1@action", "effect:2@effect", "pre:2@pre", "pre:3@pre"]
    shared = [NodeSpec("a", 2, "pre", "pos"), NodeSpec("b", 2, "pre", "pos"),
              NodeSpec("u", 1, "action", "u"), NodeSpec("c", 2, "effect", "pos")]
    net2 = build_network(shared)
    assert sorted(net2.encoders) == ["pos@effect", "pos@pre", "u@action"]
    assert net2(torch.zeros(4, 7), torch.ones(4)).shape == (4, 7)


def test_adaln_zero_initialisation() -> None:
    torch.manual_seed(0)
    net = build_network(SIG.nodes).eval()
    for block in net.blocks:
        assert torch.count_nonzero(block.adaLN_modulation[-1].weight) == 0
    x = torch.randn(16, SIG.dim)
    sigma = torch.rand(16) + 0.05
    eps = net(x, sigma)
    # F = 0 at initialisation: ε̂ = σ x / (σ² + σ_data²)
    expected = sigma[:, None] * x / (sigma[:, None] ** 2 + 0.25)
    torch.testing.assert_close(eps, expected)


def test_forward_shapes_and_sample_independence() -> None:
    torch.manual_seed(0)
    net = _randomised(build_network(SIG.nodes))
    x = torch.randn(6, SIG.dim)
    sigma = torch.full((6,), 0.3)
    with torch.no_grad():
        full = net(x, sigma)
        shared = net(x, torch.tensor([0.3]))
        parts = torch.cat([net(x[i : i + 1], sigma[i : i + 1]) for i in range(6)])
    assert full.shape == (6, SIG.dim)
    torch.testing.assert_close(full, shared)
    torch.testing.assert_close(full, parts, atol=1e-5, rtol=1e-4)
    # per-sample σ: row i only depends on σ_i
    mixed = torch.linspace(0.01, 5.0, 6)
    with torch.no_grad():
        a = net(x, mixed)
        b = torch.cat([net(x[i : i + 1], mixed[i : i + 1]) for i in range(6)])
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_learned_factor_protocol_and_cache() -> None:
    net = _randomised(build_network(SIG.nodes))
    f = LearnedFactor(net, SIG, DEFAULT_SCHEDULE)
    assert isinstance(f, TemporalModel)
    assert f.node_dims == (2, 3, 1, 2) and f.dim == 8
    assert f.roles == ("pre", "pre", "action", "effect")
    x = torch.randn(50, 8, dtype=torch.float64)
    s = f.score(x, 0.2)
    assert s.dtype == torch.float64 and s.shape == (50, 8)
    with torch.no_grad():
        eps = net(x.float(), torch.tensor([0.2]))
    torch.testing.assert_close(s, (-eps / 0.2).double())
    # a cached σ gives the same answer; many σ values do not grow the cache without bound
    torch.testing.assert_close(f.score(x, 0.2), s)
    for sig in DEFAULT_SCHEDULE.sigmas(10).tolist():
        f.score(x[:2], sig)
    assert 0 < len(f._cond) <= 1024
    # works inside the sampler's inference mode and returns a plain tensor usable afterwards
    with torch.inference_mode():
        s2 = f.score(x, 0.2)
    torch.testing.assert_close(s2, s)
    with pytest.raises(ValueError):
        f.score(torch.zeros(3, 7), 0.2)


def test_eval_mode_is_deterministic_training_mode_uses_dropout() -> None:
    net = _randomised(build_network(SIG.nodes))
    x, sigma = torch.randn(8, SIG.dim), torch.full((8,), 0.5)
    with torch.no_grad():
        assert torch.equal(net(x, sigma), net(x, sigma))
        net.train()
        a, b = net(x, sigma), net(x, sigma)
    assert not torch.equal(a, b)


def test_score_stays_bounded_as_sigma_vanishes() -> None:
    """score = −x/(σ² + σ_data²) + F/√(σ² + σ_data²): no 1/σ factor in front of the network, so
    the smallest σ need not be fitted to the nearly pure noise of their targets (network.py)."""
    f = LearnedFactor(_randomised(build_network(SIG.nodes)), SIG, DEFAULT_SCHEDULE)
    x = torch.randn(16, SIG.dim)
    norms = [float(f.score(x, s).norm()) for s in (1e-2, 1e-4, 1e-6)]
    assert max(norms) < 3 * min(norms)


def test_folded_node_io_is_the_same_function() -> None:
    net = _randomised(build_network(SIG.nodes))
    x, sigma = torch.randn(7, SIG.dim), torch.rand(7) + 0.01
    with torch.no_grad():
        loop = net(x, sigma)
        net.fold_node_io()
        folded = net(x, sigma)
        net.train()                       # training drops the folded copy
        assert net._folded is None
        net.eval()
        again = net(x, sigma)
    torch.testing.assert_close(folded, loop, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(again, loop)


def test_score_uses_one_thread_and_restores_the_setting() -> None:
    f = LearnedFactor(_randomised(build_network(SIG.nodes)), SIG, DEFAULT_SCHEDULE)
    before = torch.get_num_threads()
    seen = []
    handle = f.network.register_forward_hook(lambda *a: seen.append(torch.get_num_threads()))
    try:
        f.score(torch.zeros(4, SIG.dim), 0.1)
    finally:
        handle.remove()
    assert seen == [1] and torch.get_num_threads() == before
