"""Sampling a whole plan from a factor graph."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from gfc.compose.field import ComposedField, Overlap
from gfc.compose.samplers import SAMPLERS
from gfc.diffusion.schedule import DEFAULT_SCHEDULE, NoiseSchedule
from gfc.errors import GFCError, SamplingError
from gfc.graph.core import FactorGraph, Layout


@dataclass
class SampleResult:
    samples: dict[str, np.ndarray]   # free node -> (N, dim)
    seconds: float                   # the sampler's own wall time (graph already compiled)
    evaluations: int                 # composed-field evaluations
    layout: Layout


def sample_plan(graph: FactorGraph | Layout, n: int, *, steps: int = 50, sampler: str = "mcmc",
                seed: int = 0, schedule: NoiseSchedule = DEFAULT_SCHEDULE, compensate: bool = True,
                progress: bool = False, dtype: torch.dtype = torch.float32,
                denoise: bool = False, overlap: bool | Overlap = True, **sampler_options: Any
                ) -> SampleResult:
    """Draw ``n`` candidate plans. Same seed, same samples.

    The samplers stop at σ_min, so samples carry noise of that level (σ_min = 0.01 is 5 mm in
    positions). ``denoise`` adds one last step to σ = 0 with the composed score
    (x + σ_min² ∇log p, Tweedie's estimate): what a plan to be executed wants. Off by default,
    so that samples follow the composed law at σ_min. ``overlap``: where the temporal score
    runs beside the spatial one (:data:`gfc.compose.field.Overlap`; True is ``auto``: a forked
    child process where possible, else a second thread). Every mode gives the same samples.
    """
    if sampler not in SAMPLERS:
        raise GFCError(f"unknown sampler {sampler!r} (choose from {', '.join(SAMPLERS)})")
    if n < 1:
        raise GFCError(f"the number of candidates must be >= 1, got {n}")
    if steps < 1:
        raise GFCError(f"steps must be >= 1, got {steps}")
    layout = graph if isinstance(graph, Layout) else graph.compile(compensate=compensate,
                                                                     dtype=dtype)
    gen = torch.Generator().manual_seed(int(seed))
    sigmas = schedule.sigmas(steps)
    x = torch.randn(n, layout.free_dim, generator=gen, dtype=layout.dtype) * float(sigmas[0])
    obs_noise = torch.randn(n, int(layout.obs_idx.numel()), generator=gen, dtype=layout.dtype)
    field = ComposedField(layout, obs_noise=obs_noise, overlap=overlap)
    bar = tqdm(total=steps + (1 if sampler == "mcmc" else 0), desc=f"sample ({sampler})",
               disable=not progress, leave=False)
    t0 = time.perf_counter()
    try:
        with torch.no_grad():  # not inference_mode: spatial factors take autograd gradients
            x = SAMPLERS[sampler](field, x, sigmas, generator=gen, progress=bar.update,
                                  **sampler_options)
            if denoise:
                s_min = float(sigmas[-1])
                x = x + s_min**2 * field(x, s_min)
    finally:
        field.close()                  # its child process, if one ran: part of the sampler
        seconds = time.perf_counter() - t0
        bar.close()
    samples = layout.split(x)
    bad = [name for name, a in samples.items() if not np.isfinite(a).all()]
    if bad:
        counts = {name: int((~np.isfinite(samples[name])).any(-1).sum()) for name in bad}
        raise SamplingError(
            "sampling produced NaN/inf values in node(s) "
            + ", ".join(f"{k} ({v} of {n} candidates)" for k, v in counts.items())
            + f" with sampler {sampler!r}; a factor's score diverged (check spatial weights, "
            "covariances or the checkpoint)")
    return SampleResult(samples, seconds, field.evaluations, layout)


def polish(layout: Layout, samples: dict[str, np.ndarray], *, steps: int = 300,
           max_step: float = 0.05, min_weight: float = 0.0,
           equal: bool = False, momentum: float = 0.9,
           tol: float = 1e-6, goals: bool = False, reads: bool = True) -> dict[str, np.ndarray]:
    """Gradient steps on the spatial (non-goal) energies alone, at full weight (σ = 0).

    The sampler's annealing caps a spatial factor's weight at about 1/(n σ_min²), so rigid-body
    facts (a grasp kept while carrying, two grippers on one object) end up only as exact as the
    skill models let them be. A plan to be executed needs them exact, so the planner projects
    its samples onto them: no simulator involved, and nothing moves where no constraint acts.
    Each step moves a candidate by at most ``max_step`` (normalised units; 2.5 cm); it stops
    early once no candidate moves by ``tol`` in a step. Only factors of weight >=
    ``min_weight`` take part. ``equal``: every one of them at the
    heaviest one's weight (all are facts the plan must meet exactly, whatever weight the
    sampler gave them against the skill models). ``goals``: the goal factors take part too,
    whatever their weight (a plan the projection can bring to its goal is a better plan; the
    ranking still judges every candidate by its goal energy afterwards). ``reads`` False:
    the nodes a factor only reads (see SpatialFactor.reads) move under it too.
    """
    terms = [t for t in layout.spatial
             if (goals and t.goal) or (not t.goal and t.weight >= min_weight)]
    if not terms or steps <= 0:
        return samples
    if equal:
        top = max(t.weight for t in terms)
        terms = [dataclasses.replace(t, weight=top) for t in terms]
    if not reads:
        terms = [dataclasses.replace(t, moves=None) for t in terms]
    free = layout.free_slices()
    n = next(iter(samples.values())).shape[0]
    x = torch.zeros(n, layout.free_dim, dtype=layout.dtype)
    for name, sl in free.items():
        x[:, sl] = torch.as_tensor(samples[name], dtype=layout.dtype)
    field = ComposedField(layout)
    eta = 0.05 / max(t.weight for t in terms)
    v = torch.zeros_like(x)
    with torch.no_grad():
        for _ in range(steps):   # heavy-ball steps: the chained constraints are ill-conditioned
            xf = field.full(x, 0.0)
            v = momentum * v + eta * field.spatial_score(xf, 0.0, terms=terms)[:, layout.free_idx]
            norm = v.norm(dim=-1, keepdim=True)
            v = v * (max_step / norm.clamp_min(max_step)).clamp(max=1.0)
            x = x + v
            if float(norm.max()) < tol:   # every candidate has settled
                break
    return layout.split(x)


def sample_graph(graph: FactorGraph, n: int, *, steps: int = 50, sampler: str = "mcmc",
                 seed: int = 0, **sampler_options: Any) -> dict[str, np.ndarray]:
    """``n`` samples of every sampled node: {node: (n, dim)}."""
    return sample_plan(graph, n, steps=steps, sampler=sampler, seed=seed,
                       **sampler_options).samples
