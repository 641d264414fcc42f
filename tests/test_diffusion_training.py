"""Trained skill models reproduce their data: a correlated Gaussian, an unequal two-mode mixture,
and a learned factor composed with an analytic one and a spatial factor (DESIGN.md §4, §5).

Every model is trained once per module with the defaults of ``gfc train`` (``TrainConfig()``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from gfc.diffusion import (
    LearnedFactor,
    TrainConfig,
    load_learned_factor,
    parse_signature,
    sample_model,
    train_model,
)

pytestmark = pytest.mark.slow

SIG = parse_signature({"name": "toy", "nodes": [
    {"name": "s0", "dim": 2, "role": "pre"},
    {"name": "a0", "dim": 1, "role": "action"},
    {"name": "s1", "dim": 2, "role": "effect"},
]})
N_DATA = 4000
N_SAMPLES = 4000


def gaussian_params() -> tuple[np.ndarray, np.ndarray]:
    """A correlated Gaussian over (s0, a0, s1): the effect depends on the pre-state and action."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(5, 5)) * 0.25
    cov = A @ A.T + 0.01 * np.eye(5)
    mean = np.array([0.3, -0.2, 0.5, 0.1, -0.4])
    return mean, cov


def mixture_data(n: int, seed: int) -> tuple[np.ndarray, float]:
    """Two action modes at ±1 (std 0.15) with weights 0.7 / 0.3; the effect follows the action.

    Returns the data and the realised weight of the + mode.
    """
    rng = np.random.default_rng(seed)
    mode = np.where(rng.random(n) < 0.7, 1.0, -1.0)
    s0 = rng.normal(size=(n, 2)) * 0.3
    a0 = mode + 0.15 * rng.normal(size=n)
    s1 = s0 + np.stack([0.5 * a0, -0.3 * a0], axis=1) + 0.1 * rng.normal(size=(n, 2))
    return np.concatenate([s0, a0[:, None], s1], axis=1), float((mode > 0).mean())


def _train(data: np.ndarray, out: Path) -> tuple[LearnedFactor, float]:
    t0 = time.perf_counter()
    train_model(data, SIG, config=TrainConfig(), out=out)
    seconds = time.perf_counter() - t0
    return load_learned_factor(out), seconds        # through the checkpoint, as `gfc` would


@pytest.fixture(scope="module")
def gaussian_model(tmp_path_factory: pytest.TempPathFactory) -> tuple[LearnedFactor, float]:
    mean, cov = gaussian_params()
    x = np.random.default_rng(0).multivariate_normal(mean, cov, size=N_DATA)
    return _train(x, tmp_path_factory.mktemp("gauss") / "gauss")


@pytest.fixture(scope="module")
def mixture_model(tmp_path_factory: pytest.TempPathFactory) -> tuple[LearnedFactor, float, float]:
    x, w = mixture_data(N_DATA, seed=1)
    model, seconds = _train(x, tmp_path_factory.mktemp("mix") / "mix")
    return model, seconds, w


def _errors(samples: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """(max |mean error| / std, ‖cov error‖_F / ‖cov‖_F)."""
    m, c = samples.mean(axis=0), np.cov(samples.T)
    return (float(np.max(np.abs(m - mean) / np.sqrt(np.diag(cov)))),
            float(np.linalg.norm(c - cov) / np.linalg.norm(cov)))


def test_gaussian_mean_and_covariance(gaussian_model: tuple[LearnedFactor, float]) -> None:
    model, seconds = gaussian_model
    mean, cov = gaussian_params()
    x = sample_model(model, N_SAMPLES, steps=50, seed=3).double().numpy()
    mean_err, cov_err = _errors(x, mean, cov)
    print(f"\n[gaussian] train {seconds:.1f} s; mean error {mean_err:.3f} std; "
          f"covariance error {cov_err:.3f}")
    assert mean_err < 0.15
    assert cov_err < 0.15


def test_mixture_modes_and_weights(mixture_model: tuple[LearnedFactor, float, float]) -> None:
    model, seconds, w_true = mixture_model
    x = sample_model(model, N_SAMPLES, steps=50, seed=4).double().numpy()
    a = x[:, 2]
    w_plus, w_minus = float((a > 0.5).mean()), float((a < -0.5).mean())
    between = float((np.abs(a) <= 0.5).mean())
    plus, minus = a[a > 0.5], a[a < -0.5]
    print(f"\n[mixture] train {seconds:.1f} s; weights +{w_plus:.3f} / -{w_minus:.3f} "
          f"(data {w_true:.3f} / {1 - w_true:.3f}); between {between:.4f}; "
          f"modes {plus.mean():+.3f}±{plus.std():.3f}, {minus.mean():+.3f}±{minus.std():.3f}")
    assert abs(w_plus - w_true) < 0.08
    assert abs(w_minus - (1 - w_true)) < 0.08
    assert between < 0.05
    assert abs(plus.mean() - 1.0) < 0.1 and abs(minus.mean() + 1.0) < 0.1
    assert 0.1 < plus.std() < 0.2 and 0.1 < minus.std() < 0.2
    # the effect still follows the action within each mode (the joint, not just marginals)
    resid = x[:, 3:] - x[:, :2] - np.stack([0.5 * a, -0.3 * a], axis=1)
    assert float(np.abs(resid.mean(axis=0)).max()) < 0.05
    assert float(resid.std(axis=0).max()) < 0.15


def test_batched_score_is_one_forward_pass(gaussian_model: tuple[LearnedFactor, float]) -> None:
    """Stacking candidates and instances along N changes nothing about any one row."""
    model, _ = gaussian_model
    x = torch.randn(30, 5, generator=torch.Generator().manual_seed(0))
    calls = []
    handle = model.network.register_forward_hook(lambda *a: calls.append(1))
    try:
        full = model.score(x, 0.05)
    finally:
        handle.remove()
    assert len(calls) == 1
    parts = torch.cat([model.score(x[i : i + 10], 0.05) for i in range(0, 30, 10)])
    torch.testing.assert_close(full, parts, atol=1e-4, rtol=1e-4)


def test_composed_with_analytic_and_spatial(gaussian_model: tuple[LearnedFactor, float],
                                            tmp_path: Path) -> None:
    """learned(s0, a0, s1) · gaussian(s1, a1, s2) · quadratic(s1, s2), s0 observed: the samples
    land on the closed-form law of the same graph with the true Gaussian in place of the model."""
    pytest.importorskip("gfc.graph")
    closed_form = pytest.importorskip("gfc.compose.closed_form")
    from gfc.compose import sample_graph
    from gfc.graph import load_graph

    model, _ = gaussian_model
    assert model.path is not None
    mean, cov = gaussian_params()
    mean2 = [0.4, -0.1, -0.3, 0.6, 0.2]
    cov2 = (np.diag([0.2, 0.15, 0.3, 0.2, 0.25]) ** 2 + 0.3 * 0.04).tolist()

    def graph(first: dict) -> dict:
        return {
            "nodes": {"s0": {"dim": 2, "observed": [0.35, -0.3]}, "a0": {"dim": 1},
                      "s1": {"dim": 2}, "a1": {"dim": 1}, "s2": {"dim": 2}},
            "temporal": [
                {"name": "learned", "nodes": ["s0", "a0", "s1"], "model": first},
                {"name": "analytic", "nodes": ["s1", "a1", "s2"],
                 "model": {"kind": "gaussian", "mean": mean2, "cov": cov2}},
            ],
            "spatial": [{"kind": "quadratic", "nodes": ["s1", "s2"], "offset": [0.2, 0.0],
                         "weight": 20.0}],
        }

    learned_file = tmp_path / "learned.yaml"
    learned_file.write_text(yaml.safe_dump(graph({"kind": "learned",
                                                  "checkpoint": str(model.path)})))
    exact = load_graph(graph({"kind": "gaussian", "mean": mean.tolist(), "cov": cov.tolist()}))
    names, target_mean, target_cov = closed_form.gaussian_target(exact)

    t0 = time.perf_counter()
    samples = sample_graph(load_graph(learned_file), 1000, steps=50, sampler="mcmc", seed=5)
    seconds = time.perf_counter() - t0
    x = np.concatenate([samples[n] for n in names], axis=1).astype(np.float64)
    mean_err, cov_err = _errors(x, target_mean, target_cov)
    # the same sampler on the exact graph: how much of the error is the sampler's own
    xe = sample_graph(exact, 1000, steps=50, sampler="mcmc", seed=5)
    exact_err = _errors(np.concatenate([xe[n] for n in names], axis=1).astype(np.float64),
                        target_mean, target_cov)
    print(f"\n[composed] sample {seconds:.1f} s; learned graph: mean error {mean_err:.3f} std, "
          f"covariance error {cov_err:.3f}; exact graph: {exact_err[0]:.3f}, {exact_err[1]:.3f}")
    assert mean_err < 0.25
    assert cov_err < 0.3
