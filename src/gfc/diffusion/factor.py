"""Learned temporal factors: a trained :class:`ScoreNet` behind the sampler's TemporalModel API."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from gfc.diffusion.checkpoint import read_checkpoint
from gfc.diffusion.network import (
    PRECONDITIONINGS,
    Conditioning,
    ScoreNet,
    build_network,
    relative_pose9,
)
from gfc.diffusion.schedule import NoiseSchedule
from gfc.diffusion.signature import FactorSignature
from gfc.errors import CheckpointError, SpecError

_COND_CACHE_SIZE = 1024

INFERENCE_THREADS: int | None = 1
"""Intra-op threads for a score evaluation (None: leave torch's setting). At the sampler's batch
sizes one thread is as fast as two on this network, and it cannot be slowed down by another busy
process, which oversubscribed OpenMP threads are, by orders of magnitude."""


@contextmanager
def inference_threads() -> Iterator[None]:
    """Run a score evaluation on INFERENCE_THREADS intra-op threads, restoring torch's
    setting afterwards."""
    threads = torch.get_num_threads()
    if INFERENCE_THREADS is not None and INFERENCE_THREADS != threads:
        torch.set_num_threads(INFERENCE_THREADS)
    try:
        yield
    finally:
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)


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
        with inference_threads(), torch.no_grad():
            out = self.network(x.to(torch.float32), self._conditioning(sigma))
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


def stack_key(model: object) -> tuple[object, ...] | None:
    """Learned factors with equal keys have networks of one shape (settings, tokens, dims,
    output scaling, relative tokens): :class:`StackedFactors` evaluates them together. None:
    not stackable."""
    if not isinstance(model, LearnedFactor) or model.network._folded is None:
        return None
    net = model.network
    shape = tuple(sorted((k, net.relative if k == "relative" else v)   # hashable pairs
                         for k, v in net.settings.items() if k != "dropout"))  # eval
    return (shape, len(net.nodes), net.dim, net.sigma_data, net.preconditioning)


class StackedFactors:
    """Several learned factors whose networks have one shape, evaluated in ONE batched forward
    pass: their weights are stacked along a leading member axis and every matmul becomes a
    batched matmul, so M models cost about one model's Python and dispatch overhead. A factor
    may appear more than once (one member per instance of it in a plan).

    ``eps(x, sigma)``: x (M, B, dim), row m for ``factors[m]`` -> ε̂ (M, B, dim), the same
    function as each factor's own :meth:`LearnedFactor.eps` (up to float rounding).
    """

    def __init__(self, factors: Sequence[LearnedFactor]) -> None:
        keys = {stack_key(f) for f in factors}
        if not factors or None in keys or len(keys) != 1:
            raise ValueError("StackedFactors needs learned factors whose networks have one shape")
        self.factors = list(factors)
        nets = [f.network for f in factors]
        net = nets[0]
        self.tokens, self.dim, self.hidden = len(net.nodes), net.dim, net.hidden_size
        self.relative = [(net.slices[f], net.slices[n]) for f, n in net.relative]
        self.heads = int(net.settings["num_heads"])

        def stack(get: Any) -> torch.Tensor:
            return torch.stack([get(n).detach() for n in nets]).to(torch.float32)

        folded = [n._folded for n in nets]
        self.w_enc = torch.stack([f[0] for f in folded])                  # (M, D, T·H)
        self.b_enc = torch.stack([f[1] for f in folded])[:, None]         # (M, 1, T·H)
        self.w_dec = torch.stack([f[2] for f in folded])                  # (M, T·H, D)
        self.b_dec = torch.stack([f[3] for f in folded])[:, None]         # (M, 1, D)
        # per relative token r: its encoder (M, 9, H), and bias with its embedding (M, 1, H)
        self.rel = [(stack(lambda n, r=r: n.rel_encoders[r].weight.T),
                     stack(lambda n, r=r: n.rel_encoders[r].bias + n.rel_embed[0, r])[:, None])
                    for r in range(len(self.relative))]
        self.blocks = []
        for b in range(len(net.blocks)):
            def lin(name: str, b: int = b) -> tuple[torch.Tensor, torch.Tensor]:
                def module(n: ScoreNet) -> nn.Linear:
                    mod: Any = n.blocks[b]
                    for part in name.split("."):
                        mod = getattr(mod, part)
                    return mod
                return (stack(lambda n: module(n).weight.T),               # (M, in, out)
                        stack(lambda n: module(n).bias)[:, None])          # (M, 1, out)
            self.blocks.append((lin("attn.qkv"), lin("attn.proj"), lin("mlp.fc1"),
                                lin("mlp.fc2")))
        self._cond: dict[float, tuple[torch.Tensor, ...]] = {}

    def _conditioning(self, sigma: float) -> tuple[torch.Tensor, ...]:
        """c_in, c_skip, c_out (shared: one σ_data) and the members' adaLN modulations, each
        (M, 1, 1, H): per block 6, then the final layer's 2."""
        cond = self._cond.get(sigma)
        if cond is None:
            if len(self._cond) >= _COND_CACHE_SIZE:
                self._cond.clear()
            cs = [f._conditioning(sigma) for f in self.factors]
            flat = [[*(m for block in c.blocks for m in block), *c.final] for c in cs]
            mods = [torch.stack([f[j] for f in flat])[:, None] for j in range(len(flat[0]))]
            cond = self._cond[sigma] = (cs[0].c_in, cs[0].c_skip, cs[0].c_out, *mods)
        return cond

    def eps(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        M, B, D = x.shape
        if M != len(self.factors) or D != self.dim:
            raise ValueError(f"expected x of shape ({len(self.factors)}, B, {self.dim}), got "
                             f"{tuple(x.shape)}")
        T, H = self.tokens, self.hidden
        with inference_threads(), torch.no_grad():
            c_in, c_skip, c_out, *mods = self._conditioning(float(sigma))
            x32 = x.to(torch.float32)
            tok = torch.baddbmm(self.b_enc, x32 * c_in, self.w_enc).view(M, B, T, H)
            if self.relative:                     # as ScoreNet.embed_relative, per member
                rel = []
                for (sf, sn), (w, b) in zip(self.relative, self.rel, strict=True):
                    r = relative_pose9(x32[..., sf].reshape(M * B, -1),
                                       x32[..., sn].reshape(M * B, -1)).view(M, B, -1)
                    r = torch.cat([r[..., :3] * c_in, r[..., 3:]], dim=-1)   # (M, B, 9)
                    rel.append(torch.baddbmm(b, r, w))                        # (M, B, H)
                tok = torch.cat([tok, torch.stack(rel, dim=2)], dim=2)        # (M, B, T+R, H)
            T_all = tok.shape[2]
            for i, ((qkv_w, qkv_b), (proj_w, proj_b), (fc1_w, fc1_b), (fc2_w, fc2_b)) in \
                    enumerate(self.blocks):
                shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mods[6 * i: 6 * i + 6]
                y = F.layer_norm(tok, (H,), eps=1e-6) * (1 + scale_a) + shift_a
                qkv = torch.baddbmm(qkv_b, y.view(M, B * T_all, H), qkv_w)
                qkv = qkv.view(M * B, T_all, 3, self.heads, H // self.heads)
                q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)   # (M·B, heads, T, H/heads)
                a = F.scaled_dot_product_attention(q, k, v).transpose(1, 2)
                a = torch.baddbmm(proj_b, a.reshape(M, B * T_all, H), proj_w)
                tok = tok + gate_a * a.view(M, B, T_all, H)
                y = F.layer_norm(tok, (H,), eps=1e-6) * (1 + scale_m) + shift_m
                y = F.gelu(torch.baddbmm(fc1_b, y.view(M, B * T_all, H), fc1_w),
                           approximate="tanh")
                tok = tok + gate_m * torch.baddbmm(fc2_b, y, fc2_w).view(M, B, T_all, H)
            shift, scale = mods[-2:]
            y = F.layer_norm(tok[:, :, :T], (H,), eps=1e-6) * (1 + scale) + shift
            out = torch.baddbmm(self.b_dec, y.reshape(M, B, T * H), self.w_dec)
            eps = c_skip * x32 - c_out * out
        return eps.to(x.dtype)

    def score(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        """−ε̂/σ for every member: x (M, B, dim) -> (M, B, dim)."""
        return self.eps(x, sigma) / (-float(sigma))
