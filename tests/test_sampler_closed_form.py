"""The GFC sampler against the closed-form law of Algorithm 1's composed field (DESIGN.md §5)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from gfc.compose import sample_plan
from gfc.compose.closed_form import gaussian_target, linear_field
from gfc.compose.demo import law_errors
from gfc.compose.examples import gaussian_chain, parallel_chains
from gfc.compose.field import ComposedField
from gfc.diffusion.schedule import DEFAULT_SCHEDULE
from gfc.errors import SamplingError
from gfc.graph import load_graph

STRUCTURES: dict[str, Any] = {
    "chain2": lambda: gaussian_chain(11, length=2),                 # one shared node + spatial
    "chain5": lambda: gaussian_chain(12, length=5, state_dim=3),    # a longer chain
    "parallel": lambda: parallel_chains(13, length=2),             # two arms joined spatially
}


def stacked(samples: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
    return np.concatenate([samples[n] for n in names], axis=1)


@pytest.mark.parametrize("structure", sorted(STRUCTURES))
def test_field_is_the_closed_form_linear_field(structure: str) -> None:
    """The sampler's composed field equals −A y + b computed independently from the factors."""
    graph = load_graph(STRUCTURES[structure]())
    names, A, b = linear_field(graph, DEFAULT_SCHEDULE.sigma_min)
    layout = graph.compile(dtype=torch.float64)
    field = ComposedField(layout)
    y = torch.randn(7, layout.free_dim, generator=torch.Generator().manual_seed(0),
                    dtype=torch.float64)
    got = field(y, DEFAULT_SCHEDULE.sigma_min).numpy()
    np.testing.assert_allclose(got, -y.numpy() @ A.T + b, rtol=1e-9, atol=1e-9)
    # compensation makes the field non-conservative: A is not symmetric
    assert np.abs(A - A.T).max() > 1e-3
    _, Au, _ = linear_field(graph, DEFAULT_SCHEDULE.sigma_min, compensate=False)
    np.testing.assert_allclose(Au, Au.T, atol=1e-9)


@pytest.mark.parametrize("structure", sorted(STRUCTURES))
def test_mcmc_samples_the_compensated_law(structure: str) -> None:
    graph = load_graph(STRUCTURES[structure]())
    assert graph.compensated_nodes(), "the problem must have a shared node"
    assert graph.spatial and any(n.is_observed for n in graph.nodes.values())
    names, mean, cov = gaussian_target(graph)
    _, mean_u, cov_u = gaussian_target(graph, compensate=False)
    res = sample_plan(graph, 4000, sampler="mcmc", seed=0)
    S = stacked(res.samples, names)
    mean_err, cov_err = law_errors(S, mean, cov)
    _, cov_err_u = law_errors(S, mean_u, cov_u)
    print(f"{structure}: mean err {mean_err:.3f} std, cov err {cov_err:.3f}, "
          f"vs uncompensated {cov_err_u:.3f}")
    assert mean_err < 0.1
    assert cov_err < 0.12
    assert cov_err_u > 2 * cov_err


def test_mcmc_correctors_below_a_level_keep_the_law_and_skip_the_levels_above() -> None:
    """Corrector steps at the low levels only: the same law at σ_min, fewer evaluations."""
    graph = load_graph(STRUCTURES["chain2"]())
    names, mean, cov = gaussian_target(graph)
    opts = {"corrector_steps": 5, "final_steps": 400}
    full = sample_plan(graph, 4000, sampler="mcmc", seed=0, **opts)
    low = sample_plan(graph, 4000, sampler="mcmc", seed=0, corrector_below=0.1, **opts)
    mean_err, cov_err = law_errors(stacked(low.samples, names), mean, cov)
    assert mean_err < 0.1 and cov_err < 0.12
    sig = DEFAULT_SCHEDULE.sigmas(50)
    skipped = int((sig[:-1] > 0.1).sum())           # levels that take no corrector steps
    # each skipped level saves its corrector steps and its power iteration (2 + 1 calls)
    assert full.evaluations - low.evaluations == skipped * (5 + 3)


@pytest.mark.parametrize("structure", sorted(STRUCTURES))
def test_ode_is_finite_and_near_the_mean(structure: str) -> None:
    graph = load_graph(STRUCTURES[structure]())
    names, mean, cov = gaussian_target(graph)
    S = stacked(sample_plan(graph, 4000, sampler="ode", seed=0).samples, names)
    assert np.isfinite(S).all()
    mean_err, _ = law_errors(S, mean, cov)
    assert mean_err < 1.0


def test_sde_is_finite() -> None:
    graph = load_graph(STRUCTURES["parallel"]())
    S = stacked(sample_plan(graph, 500, sampler="sde", seed=0).samples, graph.free_nodes())
    assert np.isfinite(S).all() and S.std(0).min() > 0


@pytest.mark.parametrize("sampler", ["ode", "sde", "mcmc"])
def test_same_seed_same_samples(sampler: str) -> None:
    graph = load_graph(STRUCTURES["chain2"]())
    opts = {"final_steps": 50} if sampler == "mcmc" else {}
    a, b, c = (sample_plan(graph, 64, sampler=sampler, seed=seed, **opts).samples
               for seed in (3, 3, 4))
    for n in a:
        np.testing.assert_array_equal(a[n], b[n])
    assert any(not np.array_equal(a[n], c[n]) for n in a)


def test_observed_nodes_are_not_sampled_and_shared_by_three_are_averaged() -> None:
    g = gaussian_chain(5, length=2)
    # a third factor reading s1 (as a pre-condition) next to step0 (effect) and step1 (pre)
    g["nodes"]["b0"] = {"dim": 1}
    g["nodes"]["t1"] = {"dim": 2}
    g["temporal"].append({"name": "side", "nodes": ["s1", "b0", "t1"],
                          "model": {"kind": "gaussian", "mean": [0.0] * 5,
                                    "cov": np.eye(5).tolist()}})
    graph = load_graph(g)
    layout = graph.compile()
    assert "s0" not in layout.split(torch.zeros(1, layout.free_dim))
    assert graph.temporal_degree()["s1"] == 3
    assert torch.allclose(layout.comp_weight[layout.slices["s1"]], torch.tensor(1 / 3))
    assert torch.allclose(layout.comp_weight[layout.slices["s2"]], torch.tensor(1.0))


class CountingGaussian:
    """Wraps a model and records the batch size of every call."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.calls = inner, []
        self.node_dims, self.roles = inner.node_dims, inner.roles

    @property
    def dim(self) -> int:
        return self.inner.dim

    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        self.calls.append(x.shape[0])
        return self.inner.score(x, sigma)


def test_one_batched_call_per_model_per_step() -> None:
    g = gaussian_chain(7, length=3)
    shared = g["temporal"][0]["model"]
    for t in g["temporal"]:
        t["model"] = shared          # one model, three instances
    graph = load_graph(g)
    model = CountingGaussian(graph.temporal[0].model)
    for i, f in enumerate(graph.temporal):
        graph.temporal[i] = type(f)(f.name, f.nodes, model, f.roles)
    # in this process: a child process's calls would be counted in the child's copy
    res = sample_plan(graph, 10, sampler="ode", steps=20, seed=0, overlap="off")
    assert res.evaluations == 20
    assert model.calls == [3 * 10] * 20   # all instances and candidates in one call per step


class NaNModel(CountingGaussian):
    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        out = self.inner.score(x, sigma)
        return out * float("nan") if sigma < 1.0 else out


def test_nan_in_sampling_is_a_clear_error() -> None:
    graph = load_graph(gaussian_chain(8, length=2))
    f = graph.temporal[1]
    graph.temporal[1] = type(f)(f.name, f.nodes, NaNModel(f.model), f.roles)
    with pytest.raises(SamplingError, match=r"NaN/inf values in node\(s\) .*s1 \(10 of 10"):
        sample_plan(graph, 10, sampler="sde", seed=0)


def test_denoise_moves_samples_to_the_tweedie_estimate() -> None:
    """With denoise, a single Gaussian factor's samples end at x + σ_min² ∇log p_σmin(x)."""
    graph = load_graph(STRUCTURES["chain2"]())
    a = sample_plan(graph, 200, sampler="sde", seed=1)
    b = sample_plan(graph, 200, sampler="sde", seed=1, denoise=True)
    layout = a.layout
    x = torch.zeros(200, layout.free_dim, dtype=layout.dtype)
    for n, s in layout.free_slices().items():
        x[:, s] = torch.as_tensor(a.samples[n])
    s_min = DEFAULT_SCHEDULE.sigma_min
    field = ComposedField(layout, obs_noise=torch.zeros(200, int(layout.obs_idx.numel())))
    expect = (x + s_min**2 * field(x, s_min)).numpy()
    got = np.concatenate([b.samples[n] for n in layout.free_slices()], axis=1)
    # the observed noise draw differs from zero by σ_min·ε, a second-order effect here
    np.testing.assert_allclose(got, expect, atol=2e-4)
    assert not np.allclose(got, x.numpy(), atol=1e-6)


def test_read_only_nodes_condition_a_spatial_factor_without_moving() -> None:
    """A spatial factor's ``reads`` nodes get no score from it, in the closed-form gradient
    and in the batched autograd path alike; the other nodes get the full score."""
    from gfc.compose.analytic import QuadraticEnergy
    from gfc.compose.spatial import MinDistance
    from gfc.errors import SpecError
    from gfc.graph import FactorGraph, SpatialFactor

    def graph(spatial: list[SpatialFactor]) -> FactorGraph:
        g = load_graph({"nodes": {n: {"dim": 9} for n in "abcd"}, "temporal": [
            {"name": "t", "nodes": list("abcd"), "model": {
                "kind": "gaussian", "mean": [0.0] * 36, "cov": np.eye(36).tolist()}}]})
        g.spatial.extend(spatial)
        return g

    def field_for(reads: tuple[str, ...]) -> tuple[torch.Tensor, Any]:
        g = graph([
            SpatialFactor("q", ("a", "b"), QuadraticEnergy(np.zeros(9), 9), 10.0, reads=reads),
            SpatialFactor("m1", ("c", "d"), MinDistance(0.5, planar=False), 10.0,
                          reads=("c",) if reads else ()),
            SpatialFactor("m2", ("d", "c"), MinDistance(0.5, planar=False), 10.0)])
        layout = g.compile()
        x = torch.linspace(-0.3, 0.4, layout.free_dim, dtype=layout.dtype)[None]
        f = ComposedField(layout)
        return f.spatial_score(f.full(x, 0.0), 0.0), layout

    full, layout = field_for(())
    ro, _ = field_for(("a",))
    s = layout.slices
    assert full[0, s["a"]].abs().sum() > 0 and full[0, s["c"]].abs().sum() > 0
    assert torch.all(ro[0, s["a"]] == 0)
    assert torch.allclose(ro[0, s["b"]], full[0, s["b"]])
    assert torch.allclose(ro[0, s["d"]], full[0, s["d"]])
    # c is read-only in m1 but moved by m2 (the same energy, batched together with m1)
    m2_only = full[0, s["c"]] / 2   # m1 and m2 give c the same score (the energy is symmetric)
    assert torch.allclose(ro[0, s["c"]], m2_only, atol=1e-6)
    with pytest.raises(SpecError, match="reads"):
        graph([SpatialFactor("q", ("a", "b"), QuadraticEnergy(np.zeros(9), 9), 1.0,
                             reads=("z",))]).compile()
