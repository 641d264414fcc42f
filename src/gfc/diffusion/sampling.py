"""Sampling ONE skill model on its own (a skill's own samples; checks of a trained model).

Composed plans are sampled by :mod:`gfc.compose`; this is the single-factor sampler of EDM
(Karras et al. 2022, Algorithm 2): Heun steps of the probability-flow ODE of the
variance-exploding process, dx/dσ = −σ ∇log p_σ(x) = ε̂(x, σ), from x ~ N(0, σ_max² I) down to
σ_min, with "churn" — before each step at σ ≥ ``churn_sigma_min`` the noise level is raised by a
factor (1 + γ) with fresh noise.

Why churn: the start N(0, σ_max² I) is not the true marginal N(μ, C + σ_max² I) of data with
mean μ ≠ 0, and the deterministic ODE carries that offset to the end: a bias of about μ/σ_max
in units of the data's std (0.1 std for μ = 0.5 and σ_max = 5, measured). The fresh noise of the
churn steps forgets it (measured 0.02 std), at a small cost in covariance accuracy.
``method="heun"`` is the plain ODE.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

from gfc.diffusion.schedule import DEFAULT_SCHEDULE, NoiseSchedule

if TYPE_CHECKING:  # no runtime import: gfc.compose imports this package
    from gfc.compose.factors import TemporalModel

METHODS = ("churn", "heun", "euler")


def sample_model(
    model: TemporalModel,
    n: int,
    *,
    steps: int = 50,
    seed: int = 0,
    schedule: NoiseSchedule | None = None,
    method: str = "churn",
    churn: float = math.sqrt(2.0) - 1.0,
    churn_sigma_min: float = 0.05,
) -> torch.Tensor:
    """n samples (n, dim) float32 of one model at σ_min. Same seed, same samples."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    schedule = schedule or getattr(model, "schedule", None) or DEFAULT_SCHEDULE
    sigmas = schedule.sigmas(steps).tolist()
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(n, model.dim, generator=gen) * sigmas[0]            # (n, dim)
    for i in range(steps):
        s, s_next = sigmas[i], sigmas[i + 1]
        if method == "churn" and churn > 0 and s >= churn_sigma_min:
            s_hat = s * (1.0 + churn)                                    # raise σ, fresh noise
            x = x + math.sqrt(s_hat**2 - s**2) * torch.randn(x.shape, generator=gen)
            s = s_hat
        d = -s * model.score(x, s)                                       # dx/dσ at σ
        x_next = x + (s_next - s) * d
        if method != "euler" and i < steps - 1:                          # Heun correction
            d_next = -s_next * model.score(x_next, s_next)
            x_next = x + (s_next - s) * 0.5 * (d + d_next)
        x = x_next
    return x
