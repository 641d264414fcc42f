"""The closed-form law of Algorithm 1's composed field for Gaussian/quadratic graphs (DESIGN.md §5).

With Gaussian temporal factors N(μ_k, C_k) and quadratic spatial factors, the composed field at σ
is linear over the free coordinates y: F(y) = −A y + b. Compensation scales the temporal rows of
shared nodes by 1/n, so A is not symmetric and F is not the gradient of a density; Langevin
dynamics dy = F(y) dt + √2 dW still has a Gaussian stationary law N(A⁻¹b, Σ) with
A Σ + Σ Aᵀ = 2 I. Without compensation A is the symmetric product precision and Σ = A⁻¹.

This is computed here from the factors' parameters with plain linear algebra, independently of
the sampler's code path, so that tests can hold the sampler against it.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from gfc.compose.analytic import GaussianFactor, QuadraticEnergy
from gfc.compose.field import annealed_weight
from gfc.diffusion.schedule import DEFAULT_SCHEDULE
from gfc.graph.core import FactorGraph


def linear_field(graph: FactorGraph, sigma: float, *, compensate: bool = True
                 ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(free node names, A, b) with F(y) = −A y + b over the free coordinates at noise level σ."""
    graph.validate()
    names = list(graph.nodes)
    off, pos = 0, {}
    for n in names:
        pos[n] = np.arange(off, off + graph.nodes[n].dim)
        off += graph.nodes[n].dim
    D = off
    x_obs = np.zeros(D)
    free = np.ones(D, dtype=bool)
    for n, node in graph.nodes.items():
        if node.is_observed:
            x_obs[pos[n]] = np.asarray(node.observed, dtype=np.float64).reshape(-1)
            free[pos[n]] = False

    # Field over the full vector: F(x) = −M x + c, then restrict to the free block with
    # observed coordinates fixed.
    Mt, ct = np.zeros((D, D)), np.zeros(D)
    for f in graph.temporal:
        if not isinstance(f.model, GaussianFactor):
            raise TypeError(f"temporal factor {f.name!r} is not Gaussian; no closed form")
        if f.frame is not None:
            raise TypeError(f"temporal factor {f.name!r} has a frame map; not supported here")
        idx = np.concatenate([pos[n] for n in f.nodes])
        P = f.model.precision(sigma)
        Mt[np.ix_(idx, idx)] += P
        ct[idx] += P @ f.model.mean_np
    if compensate:
        deg = graph.temporal_degree()
        scale = np.ones(D)
        for n in graph.compensated_nodes():
            scale[pos[n]] = 1.0 / deg[n]
        Mt, ct = scale[:, None] * Mt, scale * ct
    Ms, cs = np.zeros((D, D)), np.zeros(D)
    for f in [*graph.spatial, *graph.goal]:
        if not isinstance(f.energy, QuadraticEnergy):
            raise TypeError(f"spatial factor {f.name!r} is not quadratic; no closed form")
        a, b = (pos[n] for n in f.nodes)
        w = annealed_weight(f.weight, sigma, 2)
        for i, j, sgn in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            Ms[np.ix_(i, j)] += sgn * w * np.eye(len(i))
        cs[a] += -w * f.energy.offset_np
        cs[b] += w * f.energy.offset_np
    M, c = Mt + Ms, ct + cs
    A = M[np.ix_(free, free)]
    bvec = c[free] - M[np.ix_(free, ~free)] @ x_obs[~free]
    return [n for n in names if not graph.nodes[n].is_observed], A, bvec


def stationary_law(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean A⁻¹b and covariance Σ solving A Σ + Σ Aᵀ = 2 I."""
    mean = np.linalg.solve(A, b)
    cov = scipy.linalg.solve_continuous_lyapunov(A, 2.0 * np.eye(A.shape[0]))
    return mean, 0.5 * (cov + cov.T)


def gaussian_target(graph: FactorGraph, *, compensate: bool = True, sigma: float | None = None
                    ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(free node names, mean, covariance) of the composed field's stationary law at σ_min."""
    sig = DEFAULT_SCHEDULE.sigma_min if sigma is None else sigma
    names, A, b = linear_field(graph, sig, compensate=compensate)
    mean, cov = stationary_law(A, b)
    return names, mean, cov
