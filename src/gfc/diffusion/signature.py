"""A temporal factor's node signature (FACTOR.yaml) and its training data (DATA.npz).

FACTOR.yaml (DESIGN.md §8)::

    name: toy
    nodes:                       # in order: pre..., action, effect...
      - {name: s0, dim: 2, role: pre}
      - {name: a0, dim: 1, role: action}
      - {name: s1, dim: 2, role: effect, kind: pose2}

``kind`` is optional; nodes with the same (kind, role) share an encoder and a decoder in the
network. Its default is ``"<role>:<dim>"``. DATA.npz holds one (M, dim) array per node, named as
in FACTOR.yaml, all with the same M.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from gfc.diffusion.network import ROLES, NodeSpec
from gfc.errors import SpecError

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_KIND = re.compile(r"^[A-Za-z0-9_:\-]+$")


@dataclass(frozen=True)
class FactorSignature:
    """The ordered nodes (pre..., action, effect...) of one skill model."""

    name: str
    nodes: tuple[NodeSpec, ...]

    @property
    def node_dims(self) -> tuple[int, ...]:
        return tuple(n.dim for n in self.nodes)

    @property
    def roles(self) -> tuple[str, ...]:
        return tuple(n.role for n in self.nodes)

    @property
    def dim(self) -> int:
        return sum(self.node_dims)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "nodes": [n.to_dict() for n in self.nodes]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, file: str | None = None) -> FactorSignature:
        return parse_signature(d, file=file)


def parse_signature(d: Any, *, file: str | None = None) -> FactorSignature:
    """Validate a factor signature dict; a problem raises :class:`SpecError` naming the entry."""
    if not isinstance(d, Mapping):
        raise SpecError("a factor file must be a mapping with 'name' and 'nodes'", file=file)
    unknown = set(d) - {"name", "nodes"}
    if unknown:
        raise SpecError(f"unknown keys {sorted(unknown)} (expected 'name', 'nodes')", file=file)
    name = d.get("name", "factor")
    if not isinstance(name, str) or not name:
        raise SpecError("'name' must be a non-empty string", file=file, entry="name")
    raw_nodes = d.get("nodes")
    if not isinstance(raw_nodes, Sequence) or isinstance(raw_nodes, str) or not raw_nodes:
        raise SpecError("'nodes' must be a non-empty list", file=file, entry="nodes")
    nodes: list[NodeSpec] = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_nodes):
        entry = f"nodes[{i}]"
        if not isinstance(raw, Mapping):
            raise SpecError("a node must be a mapping {name, dim, role[, kind]}", file=file,
                            entry=entry)
        extra = set(raw) - {"name", "dim", "role", "kind"}
        if extra:
            raise SpecError(f"unknown keys {sorted(extra)}", file=file, entry=entry)
        node_name, dim, role = raw.get("name"), raw.get("dim"), raw.get("role")
        if not isinstance(node_name, str) or not _NAME.match(node_name):
            raise SpecError(f"node name {node_name!r} must be an identifier", file=file,
                            entry=entry)
        entry = f"nodes[{i}] ({node_name})"
        if node_name in seen:
            raise SpecError("duplicate node name", file=file, entry=entry)
        seen.add(node_name)
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise SpecError(f"dim must be a positive integer, got {dim!r}", file=file, entry=entry)
        if role not in ROLES:
            raise SpecError(f"role must be one of {list(ROLES)}, got {role!r}", file=file,
                            entry=entry)
        kind = raw.get("kind", f"{role}:{dim}")
        if not isinstance(kind, str) or not _KIND.match(kind):
            raise SpecError(f"kind {kind!r} must be letters, digits, '_', ':' or '-'", file=file,
                            entry=entry)
        nodes.append(NodeSpec(node_name, dim, role, kind))
    order = [ROLES.index(n.role) for n in nodes]
    if order != sorted(order):
        raise SpecError("nodes must be ordered pre..., action, effect...", file=file,
                        entry="nodes")
    dims_of_key: dict[str, int] = {}
    for n in nodes:
        if dims_of_key.setdefault(n.key, n.dim) != n.dim:
            raise SpecError(f"nodes of kind {n.kind!r} and role {n.role!r} differ in dim",
                            file=file, entry=n.name)
    return FactorSignature(name, tuple(nodes))


def load_signature(path: str | Path) -> FactorSignature:
    """Read and validate FACTOR.yaml."""
    path = Path(path)
    try:
        d = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise SpecError("factor file not found", file=str(path)) from None
    except yaml.YAMLError as exc:
        raise SpecError(f"not valid YAML: {exc}", file=str(path)) from None
    return parse_signature(d, file=str(path))


def dataset_matrix(data: Mapping[str, Any], signature: FactorSignature, *,
                   file: str | None = None) -> np.ndarray:
    """Stack a dict of per-node arrays into the (M, dim) float32 training matrix."""
    missing = [n.name for n in signature.nodes if n.name not in data]
    if missing:
        raise SpecError(f"no array for nodes {missing} (has {sorted(data)})", file=file)
    cols, m = [], None
    for n in signature.nodes:
        a = np.asarray(data[n.name], dtype=np.float64)
        if a.ndim == 1 and n.dim == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != n.dim:
            raise SpecError(f"array has shape {a.shape}, expected (M, {n.dim})", file=file,
                            entry=n.name)
        if m is None:
            m = a.shape[0]
        elif a.shape[0] != m:
            raise SpecError(f"has {a.shape[0]} rows, the other nodes {m}", file=file,
                            entry=n.name)
        if not np.all(np.isfinite(a)):
            raise SpecError("contains NaN or inf", file=file, entry=n.name)
        cols.append(a)
    x = np.concatenate(cols, axis=1).astype(np.float32)
    if x.shape[0] < 2:
        raise SpecError(f"needs at least 2 samples, got {x.shape[0]}", file=file)
    return x


def load_dataset(path: str | Path, signature: FactorSignature) -> np.ndarray:
    """Read DATA.npz into the (M, dim) float32 matrix ordered as ``signature``."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise SpecError("data file not found", file=str(path)) from None
    except (OSError, ValueError) as exc:
        raise SpecError(f"not a readable .npz file: {exc}", file=str(path)) from None
    return dataset_matrix(data, signature, file=str(path))
