"""The composed score of a whole plan (Algorithm 1 lines 15–19, Eq. S4).

``ComposedField(layout)(x, σ)`` maps the sampled coordinates x (N, F) to the composed score (N, F):
every temporal factor scores its slice (all instances of a model and all candidates in one call),
the scores are scatter-added into one vector, nodes shared by n ≥ 2 temporal factors get the
average of their n scores, and the annealed spatial and goal scores are added. Observed nodes are
held at their values, noised to the current σ (a fixed noise draw per candidate).
"""

from __future__ import annotations

import torch

from gfc.graph.core import Layout, ModelGroup, SpatialTerm


def annealed_weight(weight: float, sigma: float, n_nodes: int) -> float:
    """The weight of a spatial factor at noise level σ: w / (1 + n w σ²).

    A spatial energy is not noise-conditioned. For a quadratic factor over n nodes this is
    exactly the precision of its residual once each node carries noise σ², so it is full weight
    as σ → 0 and bounded by 1/(nσ²) at large σ — an explicit Euler step never explodes.
    """
    return weight / (1.0 + n_nodes * weight * sigma**2)


def _energy_key(term: SpatialTerm) -> tuple[object, ...]:
    """Terms whose energies are equal (same class and parameters, same slice length) share one
    batched evaluation: the energies are row-wise, so their slices stack along the batch."""
    e = term.energy
    params = []
    for k, v in sorted(vars(e).items()):
        if isinstance(v, torch.Tensor):
            v = (tuple(v.shape), tuple(v.detach().reshape(-1).tolist()))
        params.append((k, repr(v)))
    moves = None if term.moves is None else tuple(term.moves.tolist())
    return (type(e), tuple(params), int(term.idx.numel()), moves)


def batched_terms(terms: list[SpatialTerm]) -> list[tuple[SpatialTerm, list[int]]]:
    """Group terms by :func:`_energy_key`: (representative term, member positions in
    ``terms``) per group, in first-seen order."""
    groups: dict[tuple[object, ...], list[int]] = {}
    for i, t in enumerate(terms):
        groups.setdefault(_energy_key(t), []).append(i)
    return [(terms[m[0]], m) for m in groups.values()]


class ComposedField:
    def __init__(self, layout: Layout, *, obs_noise: torch.Tensor | None = None) -> None:
        self.layout = layout
        self.obs_noise = obs_noise   # (N, O) fixed standard-normal draw, or None for clean values
        self.evaluations = 0
        # per set of autograd terms: (representative, member positions, stacked index (T, D))
        self._groups: dict[tuple[int, ...],
                           list[tuple[SpatialTerm, list[int], torch.Tensor]]] = {}

    def _batched(self, terms: list[SpatialTerm]
                 ) -> list[tuple[SpatialTerm, list[int], torch.Tensor]]:
        key = tuple(id(t) for t in terms)
        if key not in self._groups:   # depends on the terms only, not on σ or x
            self._groups[key] = [(rep, m, torch.stack([terms[i].idx for i in m]))
                                 for rep, m in batched_terms(terms)]
        return self._groups[key]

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

    @staticmethod
    def group_inputs(g: ModelGroup, xf: torch.Tensor) -> torch.Tensor:
        """The slices of one model's K instances, each in its factor's frame: (N, K, D)."""
        K, D = g.idx.shape
        xs = xf[:, g.idx.reshape(-1)].reshape(xf.shape[0], K, D)
        if g.Q is not None:
            xs = torch.einsum("kij,nkj->nki", g.Q, xs) + g.t            # into each factor's frame
        return xs

    def temporal_score(self, xf: torch.Tensor, sigma: float) -> torch.Tensor:
        """Sum of all temporal factor scores, scattered into the full vector (N, dim)."""
        N = xf.shape[0]
        out = torch.zeros_like(xf)
        for g in self.layout.groups:
            K, D = g.idx.shape
            xs = self.group_inputs(g, xf)                               # (N, K, D)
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
                g = grad(xf[:, term.idx])
                if term.moves is not None:
                    g = g * term.moves.to(g.dtype)
                out.index_add_(1, term.idx, -w * g)
            else:
                auto.append((term, w))
        if auto:
            N = xf.shape[0]
            ws = [w for _, w in auto]
            with torch.enable_grad():
                xg = xf.detach().requires_grad_(True)
                total = xg.new_zeros(())
                for rep, members, idx in self._batched([t for t, _ in auto]):
                    T, D = idx.shape
                    xs = xg[:, idx.reshape(-1)].reshape(N, T, D).transpose(0, 1)  # (T, N, D)
                    if rep.moves is not None:   # read-only coordinates: no gradient
                        m = rep.moves.to(xs.dtype)
                        xs = m * xs + (1 - m) * xs.detach()
                    e = rep.energy.energy(xs.reshape(T * N, D)).reshape(T, N)
                    w = torch.tensor([ws[i] for i in members], dtype=xg.dtype)
                    total = total + (w[:, None] * e).sum()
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
