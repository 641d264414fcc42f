"""Random Gaussian factor graphs whose composed law is known in closed form.

Used by ``gfc demo`` and by the tests that hold the sampler against the closed form
(DESIGN.md §5). Each builder returns a graph *dict* in the low-level file format (§8).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def random_gaussian(rng: np.random.Generator, dim: int, *, scale: float = 0.4,
                    corr: float = 0.6) -> tuple[list[float], list[list[float]]]:
    """A random mean in [-1, 1]^dim and a correlated covariance with stds around ``scale``."""
    mean = rng.uniform(-1.0, 1.0, dim)
    L = np.eye(dim) + corr * np.tril(rng.normal(size=(dim, dim)), -1)
    stds = scale * rng.uniform(0.6, 1.4, dim)
    cov = (L * stds) @ (L * stds).T + 1e-3 * np.eye(dim)
    return mean.tolist(), cov.tolist()


def _chain(rng: np.random.Generator, prefix: str, length: int, state_dim: int, action_dim: int,
           nodes: dict[str, Any], temporal: list[dict[str, Any]], *, scale: float = 0.4,
           disagreement: float = 0.5) -> list[str]:
    """A chain of Gaussian skills whose distributions overlap on the states they share, as
    consecutive skills' data do in GFC: each factor's mean of a shared state is the state's
    nominal value plus a disagreement of ``disagreement`` × ``scale`` standard deviations."""
    states = [f"{prefix}{k}" for k in range(length + 1)]
    nominal = [rng.uniform(-0.5, 0.5, state_dim)]
    for _ in range(length):
        nominal.append(nominal[-1] + rng.uniform(-0.6, 0.6, state_dim))
    nodes[states[0]] = {"dim": state_dim, "observed": nominal[0].tolist()}
    for k in range(length):
        a = f"{prefix}a{k}"
        nodes[a] = {"dim": action_dim}
        nodes[states[k + 1]] = {"dim": state_dim}
        _, cov = random_gaussian(rng, 2 * state_dim + action_dim, scale=scale)
        jitter = disagreement * scale * rng.normal(size=(2, state_dim))
        mean = np.concatenate([nominal[k] + jitter[0], rng.uniform(-1.0, 1.0, action_dim),
                               nominal[k + 1] + jitter[1]])
        temporal.append({"name": f"{prefix}step{k}", "nodes": [states[k], a, states[k + 1]],
                         "model": {"kind": "gaussian", "mean": mean.tolist(), "cov": cov}})
    return states


def gaussian_chain(seed: int, *, length: int = 2, state_dim: int = 2, action_dim: int = 1,
                   spatial_weight: float = 4.0) -> dict[str, Any]:
    """An observed start s0 and ``length`` Gaussian skills, with a quadratic spatial factor
    between the first and the last sampled state."""
    rng = np.random.default_rng(seed)
    nodes: dict[str, Any] = {}
    temporal: list[dict[str, Any]] = []
    s = _chain(rng, "s", length, state_dim, action_dim, nodes, temporal)
    spatial = [{"kind": "quadratic", "name": "keep", "nodes": [s[1], s[-1]],
                "offset": rng.uniform(-0.5, 0.5, state_dim).tolist(), "weight": spatial_weight}]
    return {"nodes": nodes, "temporal": temporal, "spatial": spatial}


def parallel_chains(seed: int, *, length: int = 2, state_dim: int = 2, action_dim: int = 1,
                    spatial_weight: float = 4.0) -> dict[str, Any]:
    """Two chains (two arms) joined by a quadratic spatial factor between their last states."""
    rng = np.random.default_rng(seed)
    nodes: dict[str, Any] = {}
    temporal: list[dict[str, Any]] = []
    left = _chain(rng, "l", length, state_dim, action_dim, nodes, temporal)
    right = _chain(rng, "r", length, state_dim, action_dim, nodes, temporal)
    spatial = [{"kind": "quadratic", "name": "join", "nodes": [left[-1], right[-1]],
                "offset": rng.uniform(-0.3, 0.3, state_dim).tolist(), "weight": spatial_weight}]
    return {"nodes": nodes, "temporal": temporal, "spatial": spatial}
