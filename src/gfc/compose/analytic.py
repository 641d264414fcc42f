"""Analytic factors with closed-form scores: Gaussian temporal and quadratic spatial factors."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch


class GaussianFactor:
    """A temporal factor N(mean, cov); at noise level σ its score is that of N(mean, cov + σ² I)."""

    def __init__(self, mean: np.ndarray, cov: np.ndarray, node_dims: Sequence[int],
                 roles: Sequence[str] | None = None) -> None:
        mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        cov = np.asarray(cov, dtype=np.float64)
        D = mean.shape[0]
        if cov.shape != (D, D):
            raise ValueError(f"cov must be {D}x{D} to match mean, got shape {cov.shape}")
        if not np.allclose(cov, cov.T, atol=1e-9 * max(1.0, np.abs(cov).max())):
            raise ValueError("cov is not symmetric")
        evals, evecs = np.linalg.eigh(cov)
        if evals.min() <= 0:
            raise ValueError(
                f"cov is not positive definite (smallest eigenvalue {evals.min():.3g})")
        if sum(node_dims) != D:
            raise ValueError(f"mean has {D} entries but the nodes have {sum(node_dims)} dims")
        self.mean_np, self.cov_np = mean, cov
        self.node_dims = tuple(int(d) for d in node_dims)
        self.roles = tuple(roles) if roles is not None else None
        self._evals = torch.tensor(evals)
        self._evecs = torch.tensor(evecs)
        self._mean = torch.tensor(mean)

    @property
    def dim(self) -> int:
        return int(self.mean_np.shape[0])

    def precision(self, sigma: float) -> np.ndarray:
        """(cov + σ² I)⁻¹ as numpy float64."""
        return np.linalg.inv(self.cov_np + sigma**2 * np.eye(self.dim))

    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        # x: (N, D) -> -(x - μ) (C + σ² I)⁻¹, using the eigen-decomposition of C
        U = self._evecs.to(x.dtype)
        inv = (1.0 / (self._evals + sigma**2)).to(x.dtype)
        z = (x - self._mean.to(x.dtype)) @ U          # (N, D) in the eigenbasis
        return -(z * inv) @ U.T


class QuadraticEnergy:
    """d(x_a, x_b) = ½ |x_b − x_a − offset|²; the factor's weight w multiplies it (DESIGN.md §8)."""

    def __init__(self, offset: np.ndarray, dim: int) -> None:
        offset = np.asarray(offset, dtype=np.float64).reshape(-1)
        if offset.shape[0] != dim:
            raise ValueError(f"offset has {offset.shape[0]} entries but the nodes have dim {dim}")
        self.offset_np = offset
        self._offset = torch.tensor(offset)
        self.node_dims = (dim, dim)

    def _residual(self, x: torch.Tensor) -> torch.Tensor:
        d = self.node_dims[0]
        return x[:, d:] - x[:, :d] - self._offset.to(x.dtype)

    def energy(self, x: torch.Tensor) -> torch.Tensor:
        # x: (N, 2d) -> (N,)
        return 0.5 * (self._residual(x) ** 2).sum(-1)

    def grad(self, x: torch.Tensor) -> torch.Tensor:
        r = self._residual(x)                         # (N, d)
        return torch.cat([-r, r], dim=-1)             # ∂d/∂x_a, ∂d/∂x_b
