"""Denoising score matching for one skill model (Algorithm 2).

    x_0 ~ D,  σ ~ schedule (log-uniform on [σ_min, σ_max]),  ε ~ N(0, I),  x_σ = x_0 + σ ε
    loss = E[ λ(σ) ‖ε − ε̂(x_σ, σ)‖² ] / dim

λ(σ) = 1 by default ("uniform": the plain ε loss, i.e. σ²-weighted score matching); "edm" is
(σ² + σ_data²)/σ_data², which weights the small σ up — measured worse for the scores at σ_min
with this network's output scaling (see network.py). AdamW
with a linear warm-up and a cosine decay, gradient-norm clipping, an EMA of the weights (the EMA
is what checkpoints hold and what samples), all randomness from one seed.

:class:`TrainConfig` holds the defaults of ``gfc train``; tests use the same object.
"""

from __future__ import annotations

import copy
import hashlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from gfc.diffusion.checkpoint import checkpoint_paths, write_checkpoint
from gfc.diffusion.factor import LearnedFactor
from gfc.diffusion.network import (
    NETWORK_CONFIGS,
    POSE_DIM,
    PRECONDITIONING,
    PRECONDITIONINGS,
    ScoreNet,
    build_network,
)
from gfc.diffusion.schedule import DEFAULT_SCHEDULE, NoiseSchedule
from gfc.diffusion.signature import FactorSignature
from gfc.version import __version__


@dataclass(frozen=True)
class TrainConfig:
    """Training settings; the defaults are those of ``gfc train``."""

    steps: int = 3000
    batch_size: int = 128
    lr: float = 1e-3
    lr_final_ratio: float = 0.05       # cosine decay from lr to lr * lr_final_ratio
    warmup_steps: int = 100
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.99)
    grad_clip: float = 1.0
    ema_decay: float = 0.999           # with warm-up: min(ema_decay, (1 + k) / (10 + k))
    network: str = "GFC-S"
    sigma_data: float = 0.5            # fixed preconditioning constant, not a data statistic
    preconditioning: str = PRECONDITIONING  # or "edm-v1" (see gfc.diffusion.network)
    checkpoint_every: int = 1000       # also writes the final checkpoint; 0 = final only
    loss_weight: str = "uniform"       # λ(σ): "uniform" (1) or "edm"
    seed: int = 0
    threads: int | None = 1            # intra-op threads while training (None: torch's setting);
    # on 2 cores one thread is nearly as fast as two and immune to oversubscription
    relative: tuple[tuple[str, str], ...] = ()   # (frame node, node) pairs by name: extra
    # input tokens, the node's pose in the frame node's (gfc.diffusion.network.relative_pose9)

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError("steps and batch_size must be >= 1")
        if self.network not in NETWORK_CONFIGS:
            raise ValueError(f"unknown network {self.network!r}; known: {sorted(NETWORK_CONFIGS)}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError("ema_decay must be in [0, 1)")
        if self.preconditioning not in PRECONDITIONINGS:
            raise ValueError(f"unknown preconditioning {self.preconditioning!r}; known: "
                             f"{', '.join(PRECONDITIONINGS)}")
        if self.loss_weight not in LOSS_WEIGHTS:
            raise ValueError(f"unknown loss_weight {self.loss_weight!r}; known: "
                             f"{sorted(LOSS_WEIGHTS)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["betas"] = list(self.betas)
        d["relative"] = [list(p) for p in self.relative]
        return d


@dataclass
class TrainResult:
    model: LearnedFactor               # EMA weights, eval mode
    seconds: float                     # wall time of the optimisation loop
    final_loss: float                  # mean loss over the last 10% of steps
    losses: list[float] = field(repr=False, default_factory=list)
    checkpoint: Path | None = None     # the meta JSON path, when written

    @property
    def samples_per_second(self) -> float:
        return len(self.losses) * self._batch / self.seconds if self.seconds > 0 else 0.0

    _batch: int = field(default=0, repr=False)


LOSS_WEIGHTS: dict[str, Callable[[torch.Tensor, float], torch.Tensor]] = {
    "uniform": lambda sigma, sigma_data: torch.ones_like(sigma),
    "edm": lambda sigma, sigma_data: (sigma * sigma + sigma_data**2) / sigma_data**2,
}


def dsm_loss(net: ScoreNet, x0: torch.Tensor, sigma: torch.Tensor, eps: torch.Tensor,
             sigma_data: float, weight: str = "uniform") -> torch.Tensor:
    """Weighted denoising score-matching loss of a batch: x0, eps (B, D), sigma (B,)."""
    x_t = x0 + sigma[:, None] * eps                                      # (B, D)
    eps_hat = net(x_t, sigma)                                            # (B, D)
    per_sample = (eps_hat - eps).square().mean(dim=1)                    # (B,)
    return (LOSS_WEIGHTS[weight](sigma, sigma_data) * per_sample).mean()


def _lr_at(step: int, config: TrainConfig) -> float:
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    span = max(1, config.steps - config.warmup_steps)
    t = min(1.0, (step - config.warmup_steps) / span)
    ratio = config.lr_final_ratio + (1 - config.lr_final_ratio) * 0.5 * (1 + math.cos(math.pi * t))
    return config.lr * ratio


def _checkpoint_meta(signature: FactorSignature, config: TrainConfig, schedule: NoiseSchedule,
                     net: ScoreNet, training: dict[str, Any]) -> dict[str, Any]:
    return {
        "gfc_version": __version__,
        "signature": signature.to_dict(),
        "network": {"config": config.network, "kwargs": dict(net.settings)},
        "preconditioning": {"kind": config.preconditioning, "sigma_data": config.sigma_data,
                            "c_in": "1/sqrt(sigma^2+sigma_data^2)",
                            "c_skip": "sigma/(sigma^2+sigma_data^2)",
                            "c_out": ("sigma/sqrt(sigma^2+sigma_data^2)"
                                      if config.preconditioning == PRECONDITIONING
                                      else "sigma_data/sqrt(sigma^2+sigma_data^2)"),
                            "c_noise": "log(sigma)/4", "prediction": "eps = c_skip*x - c_out*F",
                            "score": "-eps/sigma"},
        "normalization": {"kind": "identity"},
        "schedule": schedule.to_dict(),
        "training": {"config": config.to_dict(), **training},
    }


def data_hash(x: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(x, dtype=np.float32).tobytes()).hexdigest()


def train_model(
    data: np.ndarray,
    signature: FactorSignature,
    *,
    config: TrainConfig | None = None,
    schedule: NoiseSchedule = DEFAULT_SCHEDULE,
    out: str | Path | None = None,
    progress: bool = False,
    data_info: dict[str, Any] | None = None,
    callback: Callable[[int, float], None] | None = None,
) -> TrainResult:
    """Train a skill model on ``data`` ((M, dim), in the global normalised coordinates).

    Writes checkpoints to ``out`` (a checkpoint stem, see checkpoint.py) every
    ``config.checkpoint_every`` steps and at the end, atomically; an interrupted run leaves its
    last periodic checkpoint (``training.complete = false``). The caller's global RNG state is
    left untouched.
    """
    config = config or TrainConfig()
    x_all = torch.as_tensor(np.asarray(data, dtype=np.float32))
    if x_all.ndim != 2 or x_all.shape[1] != signature.dim:
        raise ValueError(f"data must be (M, {signature.dim}), got {tuple(x_all.shape)}")
    info = {"samples": x_all.shape[0], "sha256": data_hash(x_all.numpy()), **(data_info or {})}

    threads_before = torch.get_num_threads()
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    try:
        with torch.random.fork_rng(devices=[]):
            return _train(x_all, signature, config, schedule, out, progress, info, callback)
    finally:
        torch.set_num_threads(threads_before)


def relative_indices(signature: FactorSignature,
                     pairs: Sequence[tuple[str, str]]) -> list[tuple[int, int]]:
    """(frame node, node) pairs by name -> their positions in the signature; ValueError
    naming the pair unless both are different pose nodes of it."""
    names = [n.name for n in signature.nodes]
    out = []
    for f, n in pairs:
        if f not in names or n not in names:
            raise ValueError(f"relative token {f}:{n}: {signature.name!r} does not have "
                             f"both (its nodes: {', '.join(names)})")
        i, j = names.index(f), names.index(n)
        if i == j or signature.nodes[i].dim != POSE_DIM or signature.nodes[j].dim != POSE_DIM:
            raise ValueError(f"relative token {f}:{n}: needs two different {POSE_DIM}-D pose "
                             f"nodes of {signature.name!r}")
        out.append((i, j))
    return out


def _train(x_all: torch.Tensor, signature: FactorSignature, config: TrainConfig,
           schedule: NoiseSchedule, out: str | Path | None, progress: bool, info: dict[str, Any],
           callback: Callable[[int, float], None] | None) -> TrainResult:
    m = x_all.shape[0]
    torch.manual_seed(config.seed)          # initialisation and dropout
    gen = torch.Generator().manual_seed(config.seed + 1)   # batches, σ and ε
    net = build_network(signature.nodes, config.network, sigma_data=config.sigma_data,
                        preconditioning=config.preconditioning,
                        relative=relative_indices(signature, config.relative))
    ema = copy.deepcopy(net).eval().requires_grad_(False)
    net.train()
    params = [p for p in net.parameters()]
    ema_params = [p for p in ema.parameters()]
    decay_params = [p for p in params if p.ndim >= 2]
    other_params = [p for p in params if p.ndim < 2]
    opt = torch.optim.AdamW(
        [{"params": decay_params, "weight_decay": config.weight_decay},
         {"params": other_params, "weight_decay": 0.0}],
        lr=config.lr, betas=config.betas)

    losses: list[float] = []
    started = time.perf_counter()

    def save(step: int, complete: bool) -> Path | None:
        if out is None:
            return None
        training = {"steps_done": step, "complete": complete,
                    "seconds": round(time.perf_counter() - started, 3),
                    "final_loss": _tail_mean(losses), "data": info}
        meta = _checkpoint_meta(signature, config, schedule, ema, training)
        return write_checkpoint(out, ema.state_dict(), meta)[1]

    bar = tqdm(range(config.steps), desc=f"train {signature.name}", disable=not progress,
               dynamic_ncols=True, leave=True)
    smoothed = float("nan")
    step = 0
    try:
        for step in bar:
            for g in opt.param_groups:
                g["lr"] = _lr_at(step, config)
            idx = torch.randint(m, (config.batch_size,), generator=gen)
            x0 = x_all[idx]                                              # (B, D)
            sigma = schedule.sample_training_sigmas(config.batch_size, gen)  # (B,)
            eps = torch.randn(x0.shape, generator=gen)                   # (B, D)
            loss = dsm_loss(net, x0, sigma, eps, config.sigma_data, config.loss_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
            opt.step()
            decay = min(config.ema_decay, (1 + step) / (10 + step))
            with torch.no_grad():
                torch._foreach_lerp_(ema_params, params, 1.0 - decay)
            value = loss.item()
            if not math.isfinite(value):
                raise FloatingPointError(f"training loss became {value} at step {step}")
            losses.append(value)
            smoothed = value if step == 0 else 0.98 * smoothed + 0.02 * value
            if progress and step % 50 == 0:
                bar.set_postfix(loss=f"{smoothed:.4f}")
            if callback is not None:
                callback(step, value)
            done = step + 1
            if config.checkpoint_every and done % config.checkpoint_every == 0 \
                    and done < config.steps:
                save(done, complete=False)
    finally:
        bar.close()
    seconds = time.perf_counter() - started
    path = save(config.steps, complete=True)

    model = LearnedFactor(ema, signature, schedule,
                          meta=_checkpoint_meta(signature, config, schedule, ema, {}),
                          path=checkpoint_paths(out)[1].with_suffix("") if out else None)
    return TrainResult(model=model, seconds=seconds, final_loss=_tail_mean(losses),
                       losses=losses, checkpoint=path, _batch=config.batch_size)


def _tail_mean(losses: list[float]) -> float:
    if not losses:
        return float("nan")
    tail = losses[-max(1, len(losses) // 10):]
    return float(sum(tail) / len(tail))


def with_overrides(config: TrainConfig, **overrides: Any) -> TrainConfig:
    """``config`` with the given fields replaced (None values ignored)."""
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})
