"""The low-level graph file (DESIGN.md §8): nodes, temporal factors, spatial and goal factors.

```yaml
nodes:
  s0: {dim: 2, observed: [0.5, -0.2]}
  a0: {dim: 1}
  s1: {dim: 2}
temporal:                       # in plan order; nodes = (pre..., action, effect...)
  - name: step0
    nodes: [s0, a0, s1]
    action: a0                  # optional, see below
    model: {kind: gaussian, mean: [...], cov: [[...]]}   # or {kind: learned, checkpoint: PATH}
spatial:
  - {kind: quadratic, nodes: [s1, s2], offset: [0.1, 0.0], weight: 50.0}
goal: []                        # spatial factors that also rank candidates
```

Roles: a learned checkpoint knows its nodes' roles. Otherwise ``action:`` names the action node;
without it, the action is the first node that is neither observed nor produced by an earlier
factor. Nodes before the action are pre-conditions, nodes after it are effects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gfc.compose.analytic import GaussianFactor, QuadraticEnergy
from gfc.errors import CheckpointError, SpecError
from gfc.graph.core import FactorGraph, Node, SpatialFactor, TemporalFactor
from gfc.specio import LocatedYAML, load_yaml


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NodeSpec(_Strict):
    dim: int = Field(gt=0)
    observed: list[float] | None = None


class GaussianSpec(_Strict):
    kind: Literal["gaussian"]
    mean: list[float]
    cov: list[list[float]]


class LearnedSpec(_Strict):
    kind: Literal["learned"]
    checkpoint: str


class TemporalSpec(_Strict):
    name: str | None = None
    nodes: list[str] = Field(min_length=2)
    action: str | None = None
    model: GaussianSpec | LearnedSpec = Field(discriminator="kind")


class QuadraticSpec(_Strict):
    kind: Literal["quadratic"]
    name: str | None = None
    nodes: list[str] = Field(min_length=2, max_length=2)
    offset: list[float]
    weight: float = Field(gt=0)


class GraphSpec(_Strict):
    nodes: dict[str, NodeSpec] = Field(min_length=1)
    temporal: list[TemporalSpec] = Field(min_length=1)
    spatial: list[QuadraticSpec] = Field(default_factory=list)
    goal: list[QuadraticSpec] = Field(default_factory=list)


def _pydantic_to_spec_error(exc: ValidationError, doc: LocatedYAML) -> SpecError:
    err = exc.errors()[0]
    loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p in ("gaussian", "learned")))
    entry = ".".join(str(p) if isinstance(p, str) else f"[{p}]" for p in loc).replace(".[", "[")
    return doc.error(err["msg"], loc, entry=entry or None)


def load_graph(source: str | Path | dict[str, Any], *, base_dir: Path | None = None
               ) -> FactorGraph:
    """Load and validate a graph file (or an already-parsed dict)."""
    if isinstance(source, dict):
        doc = LocatedYAML(source, {}, None)
        base = base_dir or Path.cwd()
    else:
        doc = load_yaml(source)
        base = base_dir or Path(source).resolve().parent
    if not isinstance(doc.data, dict):
        raise doc.error("the graph file must be a mapping with nodes, temporal, spatial", ())
    try:
        spec = GraphSpec.model_validate(doc.data)
    except ValidationError as exc:
        raise _pydantic_to_spec_error(exc, doc) from None
    return build_graph(spec, doc, base)


def build_graph(spec: GraphSpec, doc: LocatedYAML, base: Path) -> FactorGraph:
    src = doc.file
    nodes: dict[str, Node] = {}
    for name, ns in spec.nodes.items():
        obs = None
        if ns.observed is not None:
            if len(ns.observed) != ns.dim:
                raise doc.error(f"observed has {len(ns.observed)} values but dim is {ns.dim}",
                                ("nodes", name, "observed"), entry=f"nodes {name!r}")
            obs = np.asarray(ns.observed, dtype=np.float64)
        nodes[name] = Node(name, ns.dim, obs)
    graph = FactorGraph(nodes=nodes, source=src)

    cache: dict[Path, Any] = {}
    produced: set[str] = set()
    for i, ts in enumerate(spec.temporal):
        name = ts.name or f"temporal{i}"
        entry = f"temporal[{i}] {name!r}"
        path = ("temporal", i)
        for n in ts.nodes:
            if n not in nodes:
                raise doc.error(f"unknown node {n!r} (known nodes: {', '.join(nodes)})",
                                (*path, "nodes"), entry=entry)
        dims = [nodes[n].dim for n in ts.nodes]
        model: Any
        if ts.model.kind == "gaussian":
            try:
                model = GaussianFactor(np.asarray(ts.model.mean), _square(ts.model.cov), dims)
            except ValueError as exc:
                key = "cov" if str(exc).startswith("cov") else "mean"
                raise doc.error(str(exc), (*path, "model", key), entry=entry) from None
        else:
            model = _load_learned(ts.model.checkpoint, base, cache, doc, (*path, "model"), entry)
            if tuple(model.node_dims) != tuple(dims):
                raise doc.error(
                    f"dimension mismatch: checkpoint {ts.model.checkpoint!r} has node dims "
                    f"{list(model.node_dims)} but the factor's nodes {ts.nodes} have dims {dims}",
                    (*path, "model"), entry=entry)
        roles = _roles(ts, model, nodes, produced, doc, path, entry)
        produced.update(n for n, r in zip(ts.nodes, roles, strict=True) if r != "pre")
        graph.temporal.append(TemporalFactor(name, tuple(ts.nodes), model, roles))

    for kind in ("spatial", "goal"):
        for i, ss in enumerate(getattr(spec, kind)):
            name = ss.name or f"{kind}{i}"
            entry = f"{kind}[{i}] {name!r}"
            for n in ss.nodes:
                if n not in nodes:
                    raise doc.error(f"unknown node {n!r} (known nodes: {', '.join(nodes)})",
                                    (kind, i, "nodes"), entry=entry)
            da, db = (nodes[n].dim for n in ss.nodes)
            if da != db:
                raise doc.error(f"dimension mismatch: a quadratic factor needs two nodes of one "
                                f"dim, got {ss.nodes} with dims {[da, db]}",
                                (kind, i, "nodes"), entry=entry)
            try:
                energy = QuadraticEnergy(np.asarray(ss.offset), da)
            except ValueError as exc:
                raise doc.error(f"dimension mismatch: {exc}", (kind, i, "offset"),
                                entry=entry) from None
            getattr(graph, kind).append(SpatialFactor(name, tuple(ss.nodes), energy, ss.weight))

    try:
        graph.validate()
    except SpecError as exc:
        # attach the line of the entry the structural check names
        line = _line_for_entry(doc, exc.entry)
        raise SpecError(exc.problem, file=src, entry=exc.entry, line=line) from None
    return graph


def _square(rows: list[list[float]]) -> np.ndarray:
    if len({len(r) for r in rows}) > 1:
        raise ValueError("cov rows have different lengths")
    return np.asarray(rows, dtype=np.float64)


def _roles(ts: TemporalSpec, model: Any, nodes: dict[str, Node], produced: set[str],
           doc: LocatedYAML, path: tuple[str | int, ...], entry: str) -> tuple[str, ...]:
    model_roles = getattr(model, "roles", None)
    if ts.action is not None:
        if ts.action not in ts.nodes:
            raise doc.error(f"action {ts.action!r} is not one of the factor's nodes {ts.nodes}",
                            (*path, "action"), entry=entry)
        ia = ts.nodes.index(ts.action)
    elif model_roles is not None:
        if "action" not in model_roles:
            raise doc.error("the checkpoint's signature has no action node", (*path, "model"),
                            entry=entry)
        ia = list(model_roles).index("action")
    else:
        new = [k for k, n in enumerate(ts.nodes) if not nodes[n].is_observed and n not in produced]
        if not new:
            raise doc.error("no action node: every node is observed or produced by an earlier "
                            "factor (name it with 'action:')", (*path, "nodes"), entry=entry)
        ia = new[0]
    roles = tuple("pre" if k < ia else "action" if k == ia else "effect"
                  for k in range(len(ts.nodes)))
    if model_roles is not None and tuple(model_roles) != roles:
        raise doc.error(f"roles {list(roles)} disagree with the checkpoint's {list(model_roles)}",
                        (*path, "model"), entry=entry)
    return roles


def _load_learned(ckpt: str, base: Path, cache: dict[Path, Any], doc: LocatedYAML,
                  path: tuple[str | int, ...], entry: str) -> Any:
    from gfc.diffusion.checkpoint import checkpoint_paths

    p = Path(ckpt)
    if not p.is_absolute():
        p = base / p
    p = checkpoint_paths(p.resolve())[1]     # CKPT, CKPT.json, CKPT.safetensors: one model
    if p not in cache:
        try:
            from gfc.diffusion import load_learned_factor
        except ImportError:  # pragma: no cover - the diffusion package is part of gfc
            raise doc.error("learned factors need gfc.diffusion", path, entry=entry) from None
        try:
            cache[p] = load_learned_factor(p)
        except CheckpointError as exc:
            raise doc.error(f"cannot load checkpoint: {exc}", path, entry=entry) from None
    return cache[p]


def _line_for_entry(doc: LocatedYAML, entry: str | None) -> int | None:
    if not entry or not isinstance(doc.data, dict):
        return None
    parts = entry.split(" ", 1)
    if len(parts) != 2:
        return None
    kind, name = parts[0], parts[1].strip("'\"")
    if kind == "nodes":
        return doc.line(("nodes", name))
    items = doc.data.get(kind)
    if isinstance(items, list):
        for i, item in enumerate(items):
            default = f"{kind}{i}"
            if isinstance(item, dict) and item.get("name", default) == name:
                return doc.line((kind, i))
    return None
