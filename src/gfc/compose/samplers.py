"""Reverse-diffusion samplers over a composed field (DESIGN.md §5).

Each sampler is a short function of (field, x, sigmas): ``field(x, σ)`` returns the composed
score ∇log p_σ at x (N, F); ``x`` starts as N(0, σ_max² I); ``sigmas`` decreases from σ_max to
σ_min (schedule separate from the network). They return the samples at σ_min.

- ``ode``: Algorithm 1 as written — Euler steps of the probability-flow ODE dx/dσ = −σ ∇log p_σ.
  Deterministic; sums of scores make it collapse the variance of a product (Du et al., 2023).
- ``sde``: Euler–Maruyama steps of the reverse variance-exploding SDE.
- ``mcmc``: the ``sde`` predictor plus unadjusted Langevin corrector steps at every σ, and many
  of them at σ_min. The composed field is not a gradient (compensation halves only some rows),
  so no Metropolis test is possible; the step is set from the field's own stiffness (a power
  iteration on its Jacobian), not from σ, so the last level samples the composed law at σ_min.
  ``corrector_below`` limits the corrector steps to the low levels, where a model's samples
  have to settle onto what they are conditioned on (the observed nodes, the other factors).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Field = Callable[[torch.Tensor, float], torch.Tensor]


def sample_ode(field: Field, x: torch.Tensor, sigmas: torch.Tensor, *,
               generator: torch.Generator | None = None, progress: Callable[[], None] | None = None
               ) -> torch.Tensor:
    s = sigmas.tolist()
    for sig, nxt in zip(s[:-1], s[1:], strict=True):
        x = x + (sig - nxt) * sig * field(x, sig)          # Algorithm 1 line 21
        if progress:
            progress()
    return x


def sample_sde(field: Field, x: torch.Tensor, sigmas: torch.Tensor, *,
               generator: torch.Generator | None = None, progress: Callable[[], None] | None = None
               ) -> torch.Tensor:
    s = sigmas.tolist()
    for sig, nxt in zip(s[:-1], s[1:], strict=True):
        dvar = sig**2 - nxt**2
        x = x + dvar * field(x, sig) + dvar**0.5 * _randn_like(x, generator)
        if progress:
            progress()
    return x


def stiffness(field: Field, x: torch.Tensor, sigma: float, v: torch.Tensor, iters: int,
              rel_h: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-candidate largest |eigenvalue| of the field's Jacobian at x, by power iteration with
    finite-difference Jacobian-vector products. Returns (λ (N,), the iterate v (N, F))."""
    h = rel_h * max(sigma, 1e-3)
    f0 = field(x, sigma)
    lam = torch.ones(x.shape[0], dtype=x.dtype)
    for _ in range(iters):
        v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        jv = (field(x + h * v, sigma) - f0) / h
        lam = jv.norm(dim=-1)
        v = jv
    return lam.clamp_min(1e-12), v


def slowest_rate(field: Field, x: torch.Tensor, sigma: float, lam_max: torch.Tensor,
                 iters: int, generator: torch.Generator | None, rel_h: float = 1e-3
                 ) -> torch.Tensor:
    """Per-candidate smallest relaxation rate of the field at x: λ_max minus the largest
    eigenvalue of (λ_max I + J), found by power iteration (J = the field's Jacobian)."""
    h = rel_h * max(sigma, 1e-3)
    f0 = field(x, sigma)
    v = _randn_like(x, generator)
    shift = lam_max.unsqueeze(-1)
    mu = lam_max
    for _ in range(iters):
        v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-30)
        bv = shift * v + (field(x + h * v, sigma) - f0) / h      # (λ_max I + J) v
        mu = (bv * v).sum(-1)
        v = bv
    return (lam_max - mu).clamp_min(1e-12)


def sample_mcmc(field: Field, x: torch.Tensor, sigmas: torch.Tensor, *,
                generator: torch.Generator | None = None,
                progress: Callable[[], None] | None = None, corrector_steps: int = 1,
                final_steps: int | None = None, step_scale: float = 0.1,
                relax_times: float = 4.0, min_final_steps: int = 100,
                max_final_steps: int = 3000, power_iters: int = 2, final_power_iters: int = 30,
                corrector_below: float | None = None) -> torch.Tensor:
    """Annealed predictor-corrector sampling; Langevin step η = step_scale / λ_max per candidate.

    ``final_steps=None`` sizes the last level from the field itself: ``relax_times`` times the
    slowest relaxation time 1/(η λ_min), clipped to [min_final_steps, max_final_steps].
    ``corrector_below``: the levels above this σ take no corrector steps (the predictor only).
    """
    s = sigmas.tolist()
    v = _randn_like(x, generator)
    for i, sig in enumerate(s):
        if i > 0:                                        # predictor: reverse-SDE step to σ_i
            dvar = s[i - 1] ** 2 - sig**2
            x = x + dvar * field(x, s[i - 1]) + dvar**0.5 * _randn_like(x, generator)
        last = i == len(s) - 1
        if not last and corrector_below is not None and sig > corrector_below:
            if progress:
                progress()
            continue
        lam, v = stiffness(field, x, sig, v, final_power_iters if last else power_iters)
        eta = (step_scale / lam).unsqueeze(-1)           # (N, 1)
        steps = corrector_steps
        if last:
            steps = final_steps if final_steps is not None else _auto_steps(
                field, x, sig, lam, step_scale, relax_times, min_final_steps, max_final_steps,
                final_power_iters, generator)
        for _ in range(steps):                           # corrector: unadjusted Langevin
            x = x + eta * field(x, sig) + (2 * eta).sqrt() * _randn_like(x, generator)
        if progress:
            progress()
    return x


def _auto_steps(field: Field, x: torch.Tensor, sigma: float, lam: torch.Tensor,
                step_scale: float, relax_times: float, lo: int, hi: int, iters: int,
                generator: torch.Generator | None) -> int:
    rate = slowest_rate(field, x, sigma, lam, iters, generator)
    need = relax_times * float((lam / rate).max()) / step_scale
    return int(min(max(need, lo), hi))


def _randn_like(x: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(x.shape, generator=generator, dtype=x.dtype)


SAMPLERS: dict[str, Callable[..., torch.Tensor]] = {
    "ode": sample_ode,
    "sde": sample_sde,
    "mcmc": sample_mcmc,
}
