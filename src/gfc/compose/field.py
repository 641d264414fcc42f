"""The composed score of a whole plan (Algorithm 1 lines 15–19, Eq. S4).

``ComposedField(layout)(x, σ)`` maps the sampled coordinates x (N, F) to the composed score (N, F):
every temporal factor scores its slice (all instances of a model and all candidates in one call),
the scores are scatter-added into one vector, nodes shared by n ≥ 2 temporal factors get the
average of their n scores, and the annealed spatial and goal scores are added. Observed nodes are
held at their values, noised to the current σ (a fixed noise draw per candidate).
"""

from __future__ import annotations

import torch

from gfc.graph.core import Layout, SpatialTerm


def annealed_weight(weight: float, sigma: float, n_nodes: int) -> float:
    """The weight of a spatial factor at noise level σ: w / (1 + n w σ²).

    A spatial energy is not noise-conditioned. For a quadratic factor over n nodes this is
    exactly the precision of its residual once each node carries noise σ², so it is full weight
    as σ → 0 and bounded by 1/(nσ²) at large σ — an explicit Euler step never explodes.
    """
    return weight / (1.0 + n_nodes * weight * sigma**2)


class ComposedField:
    def __init__(self, layout: Layout, *, obs_noise: torch.Tensor | None = None) -> None:
        self.layout = layout
        self.obs_noise = obs_noise   # (N, O) fixed standard-normal draw, or None for clean values
        self.evaluations = 0

    def full(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        """Free coordinates (N, F) -> the full vector (N, dim), observed nodes filled in."""
        L = self.layout
        xf = x.new_empty(x.shape[0], L.dim)
        xf[:, L.free_idx] = x
        if L.obs_idx.numel():
            obs = L.obs_values.to(x.dtype).expand(x.shape[0], -1)
            if self.obs_noise is not None:
                obs = obs + sigma * self.obs_noise
            xf[:, L.obs_idx] = obs
        return xf

    def temporal_score(self, xf: torch.Tensor, sigma: float) -> torch.Tensor:
        """Sum of all temporal factor scores, scattered into the full vector (N, dim)."""
        N = xf.shape[0]
        out = torch.zeros_like(xf)
        for g in self.layout.groups:
            K, D = g.idx.shape
            xs = xf[:, g.idx.reshape(-1)].reshape(N, K, D)             # (N, K, D)
            if g.Q is not None:
                xs = torch.einsum("kij,nkj->nki", g.Q, xs) + g.t        # into each factor's frame
            s = g.model.score(xs.reshape(N * K, D), sigma).reshape(N, K, D)
            if g.Q is not None:
                s = torch.einsum("kij,nki->nkj", g.Q, s)                # back by Qᵀ
            out.index_add_(1, g.idx.reshape(-1), s.reshape(N, K * D))
        return out

    def spatial_score(self, xf: torch.Tensor, sigma: float, *, goals: bool = True,
                      terms: list[SpatialTerm] | None = None) -> torch.Tensor:
        """Σ −w_eff ∇d over spatial (and goal) terms — all of the layout's, or ``terms`` —:
        closed-form gradients where an energy has them, ONE autograd pass for the others."""
        out = torch.zeros_like(xf)
        auto = []
        for term in self.layout.spatial if terms is None else terms:
            if term.goal and not goals:
                continue
            w = annealed_weight(term.weight, sigma, len(term.energy.node_dims))
            grad = getattr(term.energy, "grad", None)
            if grad is not None:
                out.index_add_(1, term.idx, -w * grad(xf[:, term.idx]))
            else:
                auto.append((term, w))
        if auto:
            with torch.enable_grad():
                xg = xf.detach().requires_grad_(True)
                total = sum(w * t.energy.energy(xg[:, t.idx]).sum() for t, w in auto)
                (g,) = torch.autograd.grad(total, xg)
            out = out - g
        return out

    def __call__(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        self.evaluations += 1
        L = self.layout
        xf = self.full(x, sigma)
        score = self.temporal_score(xf, sigma) * L.comp_weight.to(x.dtype)   # Eq. S4 compensation
        if L.spatial:
            score = score + self.spatial_score(xf, sigma)
        return score[:, L.free_idx]
