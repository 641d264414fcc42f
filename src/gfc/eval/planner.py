"""Planners: plug-ins of the one evaluation harness (DESIGN.md §7).

A planner turns a task and an observed initial scene into ranked candidate plans. GFC samples
the whole plan from its factors alone — no simulator call while sampling or ranking — and ranks
the candidates by their goal energies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from gfc.compose.field import ComposedField
from gfc.compose.sampling import SampleResult, polish, sample_plan
from gfc.errors import GFCError
from gfc.graph.core import Layout
from gfc.sim.scene import SceneSpec
from gfc.tasks.compile import RIGID_WEIGHT, CompiledTask, ModelLibrary, compile_task
from gfc.tasks.spec import TaskSpec


@dataclass
class Candidate:
    rank: int
    index: int                         # position in the sampler's batch
    goal_energy: float
    sample: dict[str, np.ndarray]      # node -> (dim,) values (free nodes)


@dataclass
class Plan:
    planner: str
    compiled: CompiledTask
    candidates: list[Candidate]        # best first
    sample_seconds: float              # the sampler's own wall time, models loaded
    plan_seconds: float                # compile + sample + rank
    info: dict[str, Any] = field(default_factory=dict)


class Planner(Protocol):
    name: str

    def plan(self, task: TaskSpec, scene: SceneSpec, seed: int) -> Plan: ...


def goal_energies(layout: Layout, result: SampleResult) -> np.ndarray:
    """Σ w·d over the goal factors for every candidate (N,); lower is better."""
    free = layout.free_slices()
    x = torch.zeros(next(iter(result.samples.values())).shape[0], layout.free_dim,
                    dtype=layout.dtype)
    for n, s in free.items():
        x[:, s] = torch.as_tensor(result.samples[n], dtype=layout.dtype)
    xf = ComposedField(layout).full(x, 0.0)
    total = torch.zeros(x.shape[0], dtype=layout.dtype)
    for term in layout.spatial:
        if term.goal:
            total = total + term.weight * term.energy.energy(xf[:, term.idx]).detach()
    return total.numpy().astype(np.float64)


def handovers_clear(compiled: CompiledTask, samples: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: at every hand-over of the plan, the receiving grasp's gripper keeps clear of
    the giving gripper (:func:`gfc.skills.regrasp.grippers_clear`; geometry of the sampled
    nodes only, no simulator)."""
    from gfc.skills.regrasp import grippers_clear

    n = next(iter(samples.values())).shape[0]
    ok = np.ones(n, dtype=bool)
    for k, bs in enumerate(compiled.bindings):
        for b in bs:
            if b.call.skill != "regrasp" or "effect_ee" not in b.nodes:
                continue
            giver = "right" if b.call.arm == "left" else "left"
            X_recv = np.broadcast_to(compiled.node_pose(b.nodes["effect_ee"], samples), (n, 4, 4))
            X_give = np.broadcast_to(
                compiled.node_pose(compiled.versions[k][f"ee({giver})"], samples), (n, 4, 4))
            ok &= [grippers_clear(X_recv[i], X_give[i]) for i in range(n)]
    return ok


class GFCPlanner:
    """Generative Factor Chaining: compose the skill factors, sample N plans, rank by goal."""

    def __init__(self, library: ModelLibrary, *, candidates: int = 10, steps: int = 50,
                 sampler: str = "sde", polish_steps: int = 300, **sampler_options: Any) -> None:
        if candidates < 1:
            raise GFCError(f"candidates must be >= 1, got {candidates}")
        self.library, self.candidates, self.steps = library, candidates, steps
        self.sampler, self.options = sampler, sampler_options
        self.polish_steps = polish_steps
        self.name = "gfc" if sampler == "sde" and not sampler_options else f"gfc-{sampler}"

    def plan(self, task: TaskSpec, scene: SceneSpec, seed: int) -> Plan:
        t0 = time.perf_counter()
        compiled = compile_task(task, scene, self.library)
        layout = compiled.graph.compile()
        res = sample_plan(layout, self.candidates, steps=self.steps, sampler=self.sampler,
                          seed=seed, denoise=True, **self.options)
        res.samples = polish(layout, res.samples, steps=self.polish_steps,
                             min_weight=RIGID_WEIGHT)
        energy = goal_energies(layout, res)
        clear = handovers_clear(compiled, res.samples)
        # goal satisfaction first among candidates whose hand-overs keep the grippers apart
        order = np.lexsort((energy, ~clear))
        cands = [Candidate(r, int(i), float(energy[i]),
                           {n: a[i] for n, a in res.samples.items()})
                 for r, i in enumerate(order)]
        return Plan(self.name, compiled, cands, res.seconds, time.perf_counter() - t0,
                    {"sampler": self.sampler, "steps": self.steps, "polish_steps":
                     self.polish_steps, "handovers_clear": int(clear.sum()), **self.options})
