"""The spatial-temporal factor graph (DESIGN.md §2) and its compilation to a flat layout.

Nodes are variables (a pose, a gripper, a skill's action). A temporal factor is a skill instance
over the ordered nodes (pre..., action, effect...); a spatial factor is an energy over nodes at
one moment; goal factors are spatial factors that also rank candidates. Compiling a graph gives a
:class:`Layout`: where each node lives in one flat vector, each factor's index map, the observed
values, and the compensation weights of Eq. S4 / Algorithm 1 line 19.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch

from gfc.errors import SpecError

if TYPE_CHECKING:
    from gfc.compose.factors import SpatialEnergy, TemporalModel

ROLES = ("pre", "action", "effect")


@dataclass(frozen=True)
class Node:
    name: str
    dim: int
    observed: np.ndarray | None = None  # fixed value (dim,) or None if the node is sampled

    @property
    def is_observed(self) -> bool:
        return self.observed is not None


@dataclass(frozen=True)
class FrameMap:
    """An orthogonal-linear change of coordinates from the global vector to a factor's own frame.

    local = Q @ global + t for the factor's concatenated nodes; the score maps back by Qᵀ exactly
    (DESIGN.md §3). Q must be orthogonal.
    """

    Q: np.ndarray  # (D, D)
    t: np.ndarray  # (D,)


@dataclass(frozen=True)
class TemporalFactor:
    name: str
    nodes: tuple[str, ...]
    model: TemporalModel
    roles: tuple[str, ...]  # one of ROLES per node
    frame: FrameMap | None = None

    @property
    def pre(self) -> tuple[str, ...]:
        return tuple(n for n, r in zip(self.nodes, self.roles, strict=True) if r == "pre")

    @property
    def effects(self) -> tuple[str, ...]:
        return tuple(n for n, r in zip(self.nodes, self.roles, strict=True) if r == "effect")

    @property
    def action(self) -> str:
        return next(n for n, r in zip(self.nodes, self.roles, strict=True) if r == "action")


@dataclass(frozen=True)
class SpatialFactor:
    """An energy over ``nodes``. Nodes in ``reads`` condition the factor but are not moved by
    it (its gradient on them is dropped): a carried object follows the grasp the pick chose,
    and the pick's grasp does not bend to the carry."""

    name: str
    nodes: tuple[str, ...]
    energy: SpatialEnergy
    weight: float
    reads: tuple[str, ...] = ()


@dataclass
class FactorGraph:
    nodes: dict[str, Node]
    temporal: list[TemporalFactor] = field(default_factory=list)
    spatial: list[SpatialFactor] = field(default_factory=list)
    goal: list[SpatialFactor] = field(default_factory=list)
    source: str | None = None  # the file it came from, for messages

    # ------------------------------------------------------------------ structure
    def free_nodes(self) -> list[str]:
        return [n for n, node in self.nodes.items() if not node.is_observed]

    def temporal_degree(self) -> dict[str, int]:
        """How many temporal factors read or write each node."""
        deg = {n: 0 for n in self.nodes}
        for f in self.temporal:
            for n in f.nodes:
                deg[n] += 1
        return deg

    def producers(self) -> dict[str, str]:
        """node -> the temporal factor that has it as an action or effect."""
        out: dict[str, str] = {}
        for f in self.temporal:
            for n, r in zip(f.nodes, f.roles, strict=True):
                if r != "pre":
                    out[n] = f.name
        return out

    def compensated_nodes(self) -> list[str]:
        """Free nodes shared by n >= 2 temporal factors: their temporal score is the average of
        the n factors' scores (Eq. S4; Algorithm 1 line 19 for n = 2)."""
        deg = self.temporal_degree()
        return [n for n in self.free_nodes() if deg[n] >= 2]

    def validate(self) -> None:
        """Check the graph's structure; raise SpecError naming the entry and the problem."""
        src = self.source
        names = set()
        for f in [*self.temporal, *self.spatial, *self.goal]:
            if f.name in names:
                raise SpecError(f"two factors are named {f.name!r}", file=src, entry=f.name)
            names.add(f.name)
        for kind, factors in (("temporal", self.temporal), ("spatial", self.spatial),
                              ("goal", self.goal)):
            for f in factors:
                entry = f"{kind} {f.name!r}"
                _check_nodes(self, f.nodes, f.model.node_dims if isinstance(f, TemporalFactor)
                             else f.energy.node_dims, src, entry)
                stray = [n for n in getattr(f, "reads", ()) if n not in f.nodes]
                if stray:
                    raise SpecError(f"reads {stray} are not among the factor's nodes "
                                    f"{list(f.nodes)}", file=src, entry=entry)
        produced: dict[str, str] = {}
        for f in self.temporal:
            entry = f"temporal {f.name!r}"
            if len(f.roles) != len(f.nodes) or any(r not in ROLES for r in f.roles):
                raise SpecError(f"roles {list(f.roles)} must give one of {ROLES} per node",
                                file=src, entry=entry)
            if f.roles.count("action") != 1:
                raise SpecError("a temporal factor needs exactly one action node",
                                file=src, entry=entry)
            ia = f.roles.index("action")
            before, after = f.roles[:ia], f.roles[ia + 1:]
            if any(r != "pre" for r in before) or any(r != "effect" for r in after):
                raise SpecError("nodes must be ordered (pre..., action, effect...)",
                                file=src, entry=entry)
            for n, r in zip(f.nodes, f.roles, strict=True):
                if r == "pre":
                    continue
                if self.nodes[n].is_observed:
                    raise SpecError(f"node {n!r} is observed and cannot be the {r} of a skill",
                                    file=src, entry=entry)
                if n in produced:
                    raise SpecError(
                        f"node {n!r} is produced by two temporal factors "
                        f"({produced[n]!r} and {f.name!r}); give each new state its own node",
                        file=src, entry=entry)
                produced[n] = f.name
        _check_acyclic(self)
        deg = self.temporal_degree()
        for n in self.free_nodes():
            if deg[n] == 0:
                raise SpecError(
                    f"node {n!r} is sampled but no temporal factor covers it (its distribution "
                    "would be improper); observe it or add it to a temporal factor",
                    file=src, entry=f"nodes {n!r}")

    # ------------------------------------------------------------------ compile
    def compile(self, *, compensate: bool = True, dtype: torch.dtype = torch.float32) -> Layout:
        return Layout.build(self, compensate=compensate, dtype=dtype)


def _check_nodes(graph: FactorGraph, nodes: Sequence[str], dims: Sequence[int], src: str | None,
                 entry: str) -> None:
    if len(set(nodes)) != len(nodes):
        raise SpecError(f"lists a node twice: {list(nodes)}", file=src, entry=entry)
    for n in nodes:
        if n not in graph.nodes:
            known = ", ".join(graph.nodes) or "none"
            raise SpecError(f"unknown node {n!r} (known nodes: {known})", file=src, entry=entry)
    got = [graph.nodes[n].dim for n in nodes]
    if len(dims) != len(nodes) or list(dims) != got:
        raise SpecError(
            f"dimension mismatch: the factor expects node dims {list(dims)} but its nodes "
            f"{list(nodes)} have dims {got}", file=src, entry=entry)


def _check_acyclic(graph: FactorGraph) -> None:
    """Temporal factors must form a DAG: f -> g when g reads a node that f produces."""
    prod = graph.producers()
    succ: dict[str, list[str]] = {f.name: [] for f in graph.temporal}
    for g in graph.temporal:
        for n in g.pre:
            if n in prod:
                succ[prod[n]].append(g.name)
    state: dict[str, int] = {}  # 1 visiting, 2 done
    stack: list[str] = []

    def visit(u: str) -> None:
        state[u] = 1
        stack.append(u)
        for v in succ[u]:
            if state.get(v) == 1:
                cyc = stack[stack.index(v):] + [v]
                raise SpecError("temporal factors form a cycle: " + " -> ".join(cyc),
                                file=graph.source, entry=f"temporal {v!r}")
            if v not in state:
                visit(v)
        stack.pop()
        state[u] = 2

    for f in graph.temporal:
        if f.name not in state:
            visit(f.name)


# ---------------------------------------------------------------------- layout


@dataclass
class ModelGroup:
    """All instances of one model object: evaluated in ONE batched call per step."""

    model: TemporalModel
    factor_names: list[str]
    idx: torch.Tensor            # (K, D) positions in the full vector, one row per instance
    Q: torch.Tensor | None       # (K, D, D) frame maps, or None when all are identity
    t: torch.Tensor | None       # (K, D)


@dataclass
class SpatialTerm:
    name: str
    energy: SpatialEnergy
    weight: float
    idx: torch.Tensor            # (D,) positions in the full vector
    goal: bool
    moves: torch.Tensor | None = None   # (D,) 1 where the factor moves the coordinate, 0 where
                                        # it only reads it; None: it moves all of them


@dataclass
class Layout:
    """A compiled graph: one flat vector holding every node, observed ones included."""

    names: list[str]
    slices: dict[str, slice]      # node -> its coordinates in the full vector
    dim: int
    free_idx: torch.Tensor        # (F,) full-vector positions of the sampled coordinates
    obs_idx: torch.Tensor         # (O,)
    obs_values: torch.Tensor      # (O,)
    groups: list[ModelGroup]
    spatial: list[SpatialTerm]
    comp_weight: torch.Tensor     # (dim,) multiplier of the summed temporal score (1/n when shared)
    compensated: list[str]
    dtype: torch.dtype

    @classmethod
    def build(cls, graph: FactorGraph, *, compensate: bool, dtype: torch.dtype) -> Layout:
        graph.validate()
        names = list(graph.nodes)
        slices: dict[str, slice] = {}
        off = 0
        for n in names:
            slices[n] = slice(off, off + graph.nodes[n].dim)
            off += graph.nodes[n].dim
        dim = off

        def positions(nodes: Sequence[str]) -> list[int]:
            return [i for n in nodes for i in range(slices[n].start, slices[n].stop)]

        free = [n for n in names if not graph.nodes[n].is_observed]
        obs = [n for n in names if graph.nodes[n].is_observed]
        obs_vals = [np.asarray(graph.nodes[n].observed, dtype=np.float64).reshape(-1) for n in obs]

        by_model: dict[int, list[TemporalFactor]] = {}
        for f in graph.temporal:
            by_model.setdefault(id(f.model), []).append(f)
        groups = []
        for fs in by_model.values():
            idx = torch.tensor([positions(f.nodes) for f in fs], dtype=torch.long)
            Q = t = None
            if any(f.frame is not None for f in fs):
                D = idx.shape[1]
                Qs = [f.frame.Q if f.frame is not None else np.eye(D) for f in fs]
                ts = [f.frame.t if f.frame is not None else np.zeros(D) for f in fs]
                Q = torch.tensor(np.stack(Qs), dtype=dtype)
                t = torch.tensor(np.stack(ts), dtype=dtype)
            groups.append(ModelGroup(fs[0].model, [f.name for f in fs], idx, Q, t))

        def moves(f: SpatialFactor) -> torch.Tensor | None:
            if not f.reads:
                return None
            return torch.tensor([0.0 if n in f.reads else 1.0 for n in f.nodes
                                 for _ in range(graph.nodes[n].dim)], dtype=dtype)

        spatial = [SpatialTerm(f.name, f.energy, float(f.weight),
                               torch.tensor(positions(f.nodes), dtype=torch.long), goal, moves(f))
                   for fs, goal in ((graph.spatial, False), (graph.goal, True)) for f in fs]

        comp = torch.ones(dim, dtype=dtype)
        compensated = graph.compensated_nodes() if compensate else []
        deg = graph.temporal_degree()
        for n in compensated:
            comp[slices[n]] = 1.0 / deg[n]

        return cls(
            names=names, slices=slices, dim=dim,
            free_idx=torch.tensor(positions(free), dtype=torch.long),
            obs_idx=torch.tensor(positions(obs), dtype=torch.long),
            obs_values=torch.tensor(np.concatenate(obs_vals) if obs_vals else np.zeros(0),
                                    dtype=dtype),
            groups=groups, spatial=spatial, comp_weight=comp, compensated=compensated,
            dtype=dtype,
        )

    @property
    def free_dim(self) -> int:
        return int(self.free_idx.numel())

    def free_slices(self) -> dict[str, slice]:
        """node -> its coordinates in the free (sampled) vector, for free nodes only."""
        pos = {int(p): i for i, p in enumerate(self.free_idx.tolist())}
        out = {}
        for n, s in self.slices.items():
            if s.start in pos:
                out[n] = slice(pos[s.start], pos[s.start] + (s.stop - s.start))
        return out

    def split(self, x_free: torch.Tensor) -> dict[str, np.ndarray]:
        """(N, F) free vector -> {node: (N, dim)} numpy arrays."""
        arr = x_free.detach().cpu().numpy()
        return {n: arr[:, s].copy() for n, s in self.free_slices().items()}
