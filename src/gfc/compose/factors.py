"""The factor protocol: what the sampler asks of every factor.

A *temporal* factor's model is a distribution over the concatenation of its nodes
(pre..., action, effect...), expressed in the global normalised coordinates (DESIGN.md §3).
A *spatial* factor is an energy over the concatenation of its nodes; its score is -w ∇d.

The sampler knows nothing else about a factor. Learned skill models (gfc.diffusion) and the
analytic Gaussian factor implement :class:`TemporalModel` alike.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch


@runtime_checkable
class TemporalModel(Protocol):
    """A noise-conditioned distribution over a flat vector of ``dim`` coordinates.

    ``node_dims`` gives the dimension of each node, in order (pre..., action, effect...).
    ``roles`` optionally gives each node's role ("pre", "action", "effect"); ``None`` if unknown.

    ``score(x, sigma)`` returns ∇_x log p_σ(x) where p_σ = p_data * N(0, σ² I):
      x: (N, dim) float tensor, sigma: python float  ->  (N, dim) tensor of the same dtype.
    N stacks every candidate and every instance of this model in the plan: the sampler calls
    ``score`` ONCE per step per model object.
    """

    node_dims: tuple[int, ...]
    roles: tuple[str, ...] | None

    @property
    def dim(self) -> int: ...

    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor: ...


@runtime_checkable
class SpatialEnergy(Protocol):
    """A non-noise-conditioned energy d(x) >= 0 over the concatenation of its nodes.

    ``energy(x)``: x (N, dim) -> (N,). The factor's score is -w_eff(σ) ∇d, computed by autograd
    unless the factor offers ``grad(x)`` itself. ``node_dims`` as for temporal models.
    """

    node_dims: tuple[int, ...]

    def energy(self, x: torch.Tensor) -> torch.Tensor: ...
