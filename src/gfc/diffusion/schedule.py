"""The variance-exploding noise schedule shared by training and sampling.

x_σ = x_0 + σ ε,  ε ~ N(0, I).  One schedule object is stored in every checkpoint and used by the
sampler, so that σ means the same thing for every factor (DESIGN.md §3, §5).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch


@dataclass(frozen=True)
class NoiseSchedule:
    sigma_min: float = 0.01
    sigma_max: float = 5.0
    kind: Literal["karras", "geometric"] = "karras"
    rho: float = 7.0

    def __post_init__(self) -> None:
        if not (0.0 < self.sigma_min < self.sigma_max):
            raise ValueError(
                "noise schedule needs 0 < sigma_min < sigma_max, "
                f"got {self.sigma_min}, {self.sigma_max}"
            )
        if self.kind not in ("karras", "geometric"):
            raise ValueError(f"unknown schedule kind {self.kind!r} (karras or geometric)")

    def sigmas(self, steps: int) -> torch.Tensor:
        """Decreasing noise levels σ_0 = σ_max > … > σ_{steps} = σ_min (steps + 1, float64)."""
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        u = torch.linspace(0.0, 1.0, steps + 1, dtype=torch.float64)
        if self.kind == "geometric":
            lo, hi = math.log(self.sigma_min), math.log(self.sigma_max)
            return torch.exp(hi + u * (lo - hi))
        inv = 1.0 / self.rho
        a, b = self.sigma_max**inv, self.sigma_min**inv
        return (a + u * (b - a)) ** self.rho

    def sample_training_sigmas(self, n: int,
                               generator: torch.Generator | None = None) -> torch.Tensor:
        """σ for denoising score matching: log-uniform over [σ_min, σ_max] (float32, shape (n,))."""
        u = torch.rand(n, generator=generator)
        lo, hi = math.log(self.sigma_min), math.log(self.sigma_max)
        return torch.exp(lo + u * (hi - lo))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NoiseSchedule:
        return cls(**d)


DEFAULT_SCHEDULE = NoiseSchedule()
