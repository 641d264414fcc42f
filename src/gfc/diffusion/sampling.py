"""Sampling ONE skill model on its own (a skill's own samples; checks of a trained model).

Composed plans are sampled by :mod:`gfc.compose`; this is the single-factor probability-flow
ODE of the variance-exploding process, dx/dσ = −σ ∇log p_σ(x) = ε̂(x, σ), integrated from
x ~ N(0, σ_max² I) down to σ_min with Heun's method (Euler on the last step), as in EDM.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from gfc.diffusion.schedule import DEFAULT_SCHEDULE, NoiseSchedule

if TYPE_CHECKING:  # no runtime import: gfc.compose imports this package
    from gfc.compose.factors import TemporalModel


def sample_model(
    model: TemporalModel,
    n: int,
    *,
    steps: int = 50,
    seed: int = 0,
    schedule: NoiseSchedule | None = None,
    method: str = "heun",
) -> torch.Tensor:
    """n samples (n, dim) float32 of one model at σ_min."""
    if method not in ("heun", "euler"):
        raise ValueError(f"method must be 'heun' or 'euler', got {method!r}")
    schedule = schedule or getattr(model, "schedule", None) or DEFAULT_SCHEDULE
    sigmas = schedule.sigmas(steps).tolist()
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(n, model.dim, generator=gen) * sigmas[0]            # (n, dim)
    for i in range(steps):
        s, s_next = sigmas[i], sigmas[i + 1]
        d = -s * model.score(x, s)                                       # dx/dσ at σ_i
        x_next = x + (s_next - s) * d
        if method == "heun" and i < steps - 1:
            d_next = -s_next * model.score(x_next, s_next)
            x_next = x + (s_next - s) * 0.5 * (d + d_next)
        x = x_next
    return x
