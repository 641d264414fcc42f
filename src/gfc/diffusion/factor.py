"""Learned temporal factors: a trained :class:`ScoreNet` behind the sampler's TemporalModel API."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from gfc.diffusion.checkpoint import read_checkpoint
from gfc.diffusion.network import PRECONDITIONINGS, Conditioning, ScoreNet, build_network
from gfc.diffusion.schedule import NoiseSchedule
from gfc.diffusion.signature import FactorSignature
from gfc.errors import CheckpointError, SpecError

_COND_CACHE_SIZE = 1024

INFERENCE_THREADS: int | None = 1
"""Intra-op threads for a score evaluation (None: leave torch's setting). At the sampler's batch
sizes one thread is as fast as two on this network, and it cannot be slowed down by another busy
process, which oversubscribed OpenMP threads are, by orders of magnitude."""


class LearnedFactor:
    """A skill model in the global normalised coordinates (DESIGN.md §3).

    Satisfies :class:`gfc.compose.factors.TemporalModel`: ``score(x, sigma)`` takes every
    candidate and every instance of this model stacked along N and runs ONE forward pass of the
    network (EMA weights, eval mode, no autograd). The σ-dependent half of the forward pass
    (noise embedding and adaLN modulation) is computed once per distinct σ and cached, since the
    sampler asks for the same σ grid in every run.
    """

    def __init__(self, network: ScoreNet, signature: FactorSignature, schedule: NoiseSchedule,
                 meta: dict[str, Any] | None = None, path: Path | None = None) -> None:
        if tuple(n.dim for n in network.nodes) != signature.node_dims:
            raise ValueError("network and signature disagree on node dims")
        self.network = network.eval().requires_grad_(False)
        self.network.fold_node_io()
        self.signature = signature
        self.schedule = schedule
        self.meta = meta or {}
        self.path = path
        self.name = signature.name
        self.node_dims: tuple[int, ...] = signature.node_dims
        self.roles: tuple[str, ...] | None = signature.roles
        self.node_names: tuple[str, ...] = tuple(n.name for n in signature.nodes)
        self._cond: dict[float, Conditioning] = {}

    @property
    def dim(self) -> int:
        return self.network.dim

    def __repr__(self) -> str:
        where = f", path={str(self.path)!r}" if self.path else ""
        return f"LearnedFactor({self.name!r}, node_dims={self.node_dims}{where})"

    def _conditioning(self, sigma: float) -> Conditioning:
        cond = self._cond.get(sigma)
        if cond is None:
            if len(self._cond) >= _COND_CACHE_SIZE:
                self._cond.clear()
            with torch.no_grad():
                cond = self.network.condition(torch.tensor([sigma], dtype=torch.float32))
            self._cond[sigma] = cond
        return cond

    def eps(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        """Predicted noise ε̂(x, σ): x (N, dim) -> (N, dim), same dtype as x."""
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"{self.name}: expected x of shape (N, {self.dim}), got "
                             f"{tuple(x.shape)}")
        sigma = float(sigma)
        if not sigma > 0.0:
            raise ValueError(f"{self.name}: sigma must be > 0, got {sigma}")
        threads = torch.get_num_threads()
        if INFERENCE_THREADS is not None and INFERENCE_THREADS != threads:
            torch.set_num_threads(INFERENCE_THREADS)
        try:
            with torch.no_grad():
                out = self.network(x.to(torch.float32), self._conditioning(sigma))
        finally:
            if torch.get_num_threads() != threads:
                torch.set_num_threads(threads)
        return out.to(x.dtype)

    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        """∇_x log p_σ(x) = −ε̂(x, σ)/σ: x (N, dim) -> (N, dim), same dtype as x."""
        return self.eps(x, sigma) / (-float(sigma))

    def check_node_dims(self, expected: Sequence[int], *, where: str = "") -> None:
        """Refuse use with nodes of other dims (CheckpointError naming the checkpoint)."""
        expected = tuple(int(d) for d in expected)
        if expected != self.node_dims:
            names = ", ".join(f"{n}:{d}" for n, d in zip(self.node_names, self.node_dims,
                                                          strict=True))
            at = f" for {where}" if where else ""
            raise CheckpointError(
                f"{self.path or self.name}: signature mismatch{at}: the checkpoint's nodes are "
                f"({names}), dims {list(self.node_dims)}; the graph factor's nodes have dims "
                f"{list(expected)}")


def factor_from_checkpoint(tensors: dict[str, torch.Tensor], meta: dict[str, Any],
                           meta_path: Path) -> LearnedFactor:
    """Build the :class:`LearnedFactor` of a verified checkpoint (see :func:`read_checkpoint`)."""
    try:
        signature = FactorSignature.from_dict(meta["signature"], file=str(meta_path))
    except SpecError as exc:
        raise CheckpointError(f"{meta_path}: bad signature: {exc.problem}") from None
    norm = meta["normalization"]
    if not isinstance(norm, dict) or norm.get("kind") != "identity":
        raise CheckpointError(f"{meta_path}: unsupported normalization {norm!r} "
                              "(this gfc reads {'kind': 'identity'})")
    pre = meta["preconditioning"]
    if not isinstance(pre, dict) or pre.get("kind") not in PRECONDITIONINGS:
        raise CheckpointError(f"{meta_path}: unsupported preconditioning {pre!r}")
    net_meta = meta["network"]
    try:
        schedule = NoiseSchedule.from_dict(meta["schedule"])
        network = build_network(signature.nodes, dict(net_meta["kwargs"]),
                                sigma_data=float(pre["sigma_data"]),
                                preconditioning=str(pre["kind"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{meta_path}: bad network or schedule entry: {exc}") from None
    expected = network.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{meta_path}: weights do not fit the network of its signature "
            f"(missing {missing[:4]}, unexpected {unexpected[:4]})")
    for k, v in expected.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise CheckpointError(
                f"{meta_path}: signature does not match the weights: {k} has shape "
                f"{tuple(tensors[k].shape)}, the signature needs {tuple(v.shape)}")
    network.load_state_dict(tensors, strict=True)
    return LearnedFactor(network, signature, schedule, meta, meta_path.with_suffix(""))


def load_learned_factor(path: str | Path, *,
                        expected_node_dims: Sequence[int] | None = None) -> LearnedFactor:
    """Load a verified skill checkpoint as a TemporalModel.

    ``path`` names the checkpoint by its stem or by either of its two files. A missing file, a
    hash mismatch, a corrupt file or a signature that disagrees with the weights raises
    :class:`CheckpointError` naming the file and the problem; so does ``expected_node_dims``
    (the graph factor's node dims) differing from the checkpoint's signature.
    """
    tensors, meta, meta_path = read_checkpoint(path)
    factor = factor_from_checkpoint(tensors, meta, meta_path)
    if expected_node_dims is not None:
        factor.check_node_dims(expected_node_dims)
    return factor
