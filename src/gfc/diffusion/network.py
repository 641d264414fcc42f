"""The skill score network: a DiT-style transformer over node tokens (S6, Table S1).

One token per node of the factor (pre..., action, effect...). Each node is embedded by an encoder
chosen by its (kind, role), gets a role and a position embedding, passes through transformer
blocks conditioned on the noise level by adaLN-Zero, and is decoded back to its own dimension by
a decoder chosen by the same key.

Optionally (``relative``), extra input tokens: for a pair (f, n) of pose nodes, node n's pose in
node f's frame (:func:`relative_pose9`), computed from the noisy input. A ReGrasp model's action
is a grasp in the object's frame, and what it must keep clear of is the giving gripper, a pose
in the arm's base frame: the relation it has to learn is a product of two of its inputs, which a
token hands it directly. The tokens are attended to and not decoded; the score stays a function
of the same coordinates (the nodes'), so nothing about composition changes.

The network predicts the noise ε of x_σ = x_0 + σ ε, and the score is −ε̂/σ. Its input and output
are scaled with one *fixed* constant σ_data (never a per-dataset statistic, so that σ means the
same thing in every factor; DESIGN.md §3):

    c_in  = 1 / sqrt(σ² + σ_data²)                        input scale
    ε̂     = c_skip x − c_out F(c_in x, log σ / 4),  c_skip = σ / (σ² + σ_data²),
                                                    c_out  = σ / sqrt(σ² + σ_data²)
    score = −ε̂/σ = −x / (σ² + σ_data²) + F / sqrt(σ² + σ_data²)

The first term is the exact score of N(0, σ_data² I) smoothed to σ; F is a unit-scale correction
of the score. Unlike EDM's c_out (σ_data/√(σ² + σ_data²), which makes F an O(1) noise estimate),
this F converges to a finite function as σ → 0 (σ_data·∇log p_data + x/σ_data), so the scores at
the smallest σ — where the Langevin levels of the sampler spend most of their steps — are
carried over from the well-determined larger σ instead of being fitted to the nearly pure noise
that denoising targets are there. With the plain ε loss (λ = 1) this removed most of the score
error at σ_min (60% → under 20% relative on a 5-D Gaussian).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

ROLES: tuple[str, ...] = ("pre", "action", "effect")
POSE_DIM = 9            # a pose node: gfc.geometry.pose_to_vec9's [p / scale, R[:, 0], R[:, 1]]
PRECONDITIONING = "eps-score-scaled-v1"   # the c_in/c_skip/c_out/c_noise below, in checkpoints
#: the output scalings a network can be built with (the kind is stored in its checkpoint):
#: "eps-score-scaled-v1" c_out = σ / sqrt(σ² + σ_data²) (above); "edm-v1" EDM's
#: c_out = σ_data / sqrt(σ² + σ_data²), i.e. the denoiser D = x − σ ε̂ = c_skip_D x + c_out_D F
#: with EDM's c_skip_D, c_out_D, so F is an O(1) target at every σ, the smallest included.
PRECONDITIONINGS: tuple[str, ...] = (PRECONDITIONING, "edm-v1")


@dataclass(frozen=True)
class NodeSpec:
    """One node of a factor's signature: its name, dimension, role and encoder kind."""

    name: str
    dim: int
    role: str
    kind: str

    @property
    def key(self) -> str:
        """The encoder/decoder key: nodes with the same (kind, role) share them."""
        return f"{self.kind}@{self.role}"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "dim": self.dim, "role": self.role, "kind": self.kind}


@dataclass(frozen=True)
class Conditioning:
    """The σ-dependent part of a forward pass (B = N, or 1 when σ is shared by the batch)."""

    c_in: torch.Tensor                          # (B, 1) input scale
    c_skip: torch.Tensor                        # (B, 1) ε̂ = c_skip x − c_out F
    c_out: torch.Tensor                         # (B, 1)
    blocks: tuple[tuple[torch.Tensor, ...], ...]  # per block: 6 x (B, H) adaLN modulation
    final: tuple[torch.Tensor, ...]             # 2 x (B, H)


def _columns(v: torch.Tensor) -> torch.Tensor:
    # v: (N, 6) two rotation columns -> (N, 3, 3) their Gram-Schmidt rotation
    e1 = F.normalize(v[:, :3], dim=1, eps=1e-6)
    b = v[:, 3:] - (e1 * v[:, 3:]).sum(dim=1, keepdim=True) * e1
    e2 = F.normalize(b, dim=1, eps=1e-6)
    return torch.stack([e1, e2, torch.linalg.cross(e1, e2)], dim=2)


def relative_pose9(x_f: torch.Tensor, x_n: torch.Tensor) -> torch.Tensor:
    """(N, 9) poses X_AF, X_AN (``gfc.geometry.pose_to_vec9`` layout) -> (N, 9) X_FN, the
    second in the first's frame, in the same layout (the same position scale)."""
    R_AF, R_AN = _columns(x_f[:, 3:]), _columns(x_n[:, 3:])
    p = torch.einsum("nji,nj->ni", R_AF, x_n[:, :3] - x_f[:, :3])          # R_AFᵀ (p_N − p_F)
    R_FN = R_AF.transpose(1, 2) @ R_AN
    return torch.cat([p, R_FN[:, :, 0], R_FN[:, :, 1]], dim=1)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    # x: (N, T, H), shift/scale: (N or 1, H)
    return x * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


#################################################################################
#               Embedding layers for the noise level and the nodes              #
#################################################################################


class NoiseEmbedder(nn.Module):
    """Embeds c_noise = log(σ)/4 with sinusoidal features followed by an MLP."""

    def __init__(self, hidden_size: int, frequency_embedding_size: int = 256,
                 max_frequency: float = 10.0) -> None:
        super().__init__()
        half = frequency_embedding_size // 2
        freqs = torch.exp(torch.linspace(0.0, math.log(max_frequency), half))
        self.register_buffer("freqs", freqs, persistent=False)
        self.mlp = nn.Sequential(
            nn.Linear(frequency_embedding_size, hidden_size),
            nn.SiLU(),
            nn.Linear(hidden_size, hidden_size),
        )

    def forward(self, c_noise: torch.Tensor) -> torch.Tensor:
        # c_noise: (B,) -> (B, hidden)
        args = c_noise[:, None] * self.freqs[None, :]                  # (B, F/2)
        emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)      # (B, F)
        return self.mlp(emb)


#################################################################################
#                                 Core DiT model                                #
#################################################################################


class Attention(nn.Module):
    def __init__(self, hidden_size: int, num_heads: int, dropout: float) -> None:
        super().__init__()
        if hidden_size % num_heads:
            raise ValueError(f"hidden_size {hidden_size} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.qkv = nn.Linear(hidden_size, 3 * hidden_size)
        self.proj = nn.Linear(hidden_size, hidden_size)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        N, T, H = x.shape
        qkv = self.qkv(x).reshape(N, T, 3, self.num_heads, H // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)                  # 3 x (N, heads, T, H/heads)
        y = F.scaled_dot_product_attention(q, k, v)                      # (N, heads, T, H/heads)
        y = y.transpose(1, 2).reshape(N, T, H)                           # (N, T, H)
        return self.proj_drop(self.proj(y))


class Mlp(nn.Module):
    def __init__(self, hidden_size: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        inner = int(hidden_size * mlp_ratio)
        self.fc1 = nn.Linear(hidden_size, inner)
        self.act = nn.GELU(approximate="tanh")
        self.fc2 = nn.Linear(inner, hidden_size)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.drop(self.fc2(self.act(self.fc1(x))))


class DiTBlock(nn.Module):
    """A transformer block with adaptive layer norm zero (adaLN-Zero) conditioning."""

    def __init__(self, hidden_size: int, num_heads: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.attn = Attention(hidden_size, num_heads, dropout)
        self.norm2 = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.mlp = Mlp(hidden_size, mlp_ratio, dropout)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_size, 6 * hidden_size))

    def modulation(self, c: torch.Tensor) -> tuple[torch.Tensor, ...]:
        # c: (N or 1, H) -> 6 x (N or 1, H)
        return tuple(self.adaLN_modulation(c).chunk(6, dim=1))

    def forward(self, x: torch.Tensor, mod: Sequence[torch.Tensor]) -> torch.Tensor:
        # x: (N, T, H), mod: the 6 tensors of :meth:`modulation`
        shift_msa, scale_msa, gate_msa, shift_mlp, scale_mlp, gate_mlp = mod
        x = x + gate_msa.unsqueeze(1) * self.attn(modulate(self.norm1(x), shift_msa, scale_msa))
        x = x + gate_mlp.unsqueeze(1) * self.mlp(modulate(self.norm2(x), shift_mlp, scale_mlp))
        return x


class FinalLayer(nn.Module):
    """adaLN-modulated final norm; the per-node decoders live in :class:`ScoreNet`."""

    def __init__(self, hidden_size: int) -> None:
        super().__init__()
        self.norm_final = nn.LayerNorm(hidden_size, elementwise_affine=False, eps=1e-6)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(hidden_size, 2 * hidden_size))

    def modulation(self, c: torch.Tensor) -> tuple[torch.Tensor, ...]:
        # c: (N or 1, H) -> 2 x (N or 1, H)
        return tuple(self.adaLN_modulation(c).chunk(2, dim=1))

    def forward(self, x: torch.Tensor, mod: Sequence[torch.Tensor]) -> torch.Tensor:
        shift, scale = mod
        return modulate(self.norm_final(x), shift, scale)                 # (N, T, H)


class ScoreNet(nn.Module):
    """ε-prediction network over the nodes of one temporal factor.

    ``forward(x, sigma)``: x (N, dim) noisy sample in the global normalised coordinates, sigma
    (N,) or (1,) noise levels  ->  ε̂ (N, dim).
    """

    def __init__(
        self,
        nodes: Sequence[NodeSpec],
        hidden_size: int = 128,
        depth: int = 2,
        num_heads: int = 2,
        mlp_ratio: float = 2.0,
        dropout: float = 0.1,
        sigma_data: float = 0.5,
        preconditioning: str = PRECONDITIONING,
        frequency_embedding_size: int = 256,
        max_frequency: float = 10.0,
        relative: Sequence[Sequence[int]] = (),
    ) -> None:
        super().__init__()
        self.relative = tuple((int(f), int(n)) for f, n in relative)
        self.settings: dict[str, Any] = dict(
            hidden_size=hidden_size, depth=depth, num_heads=num_heads, mlp_ratio=mlp_ratio,
            dropout=dropout, frequency_embedding_size=frequency_embedding_size,
            max_frequency=max_frequency)
        if self.relative:      # only when used, so older checkpoints keep their settings
            self.settings["relative"] = [list(p) for p in self.relative]
        if not nodes:
            raise ValueError("a score network needs at least one node")
        for node in nodes:
            if node.role not in ROLES:
                raise ValueError(f"node {node.name!r}: role {node.role!r} is not one of {ROLES}")
        self.nodes = tuple(nodes)
        self.node_dims = tuple(n.dim for n in self.nodes)
        self.dim = sum(self.node_dims)
        self.hidden_size = hidden_size
        self.sigma_data = float(sigma_data)
        if preconditioning not in PRECONDITIONINGS:
            raise ValueError(f"unknown preconditioning {preconditioning!r}; known: "
                             f"{', '.join(PRECONDITIONINGS)}")
        self.preconditioning = preconditioning
        self._c_out_sigma = preconditioning == PRECONDITIONING   # c_out ∝ σ, else ∝ σ_data
        offsets = [0]
        for d in self.node_dims:
            offsets.append(offsets[-1] + d)
        self.slices = tuple(slice(a, b) for a, b in zip(offsets[:-1], offsets[1:], strict=True))

        keys = list(dict.fromkeys(n.key for n in self.nodes))
        dims_of_key: dict[str, int] = {}
        for n in self.nodes:
            if dims_of_key.setdefault(n.key, n.dim) != n.dim:
                raise ValueError(
                    f"nodes of kind {n.kind!r} and role {n.role!r} have different dims")
        for f, n in self.relative:
            if not (0 <= f < len(nodes) and 0 <= n < len(nodes)) or f == n or \
                    nodes[f].dim != POSE_DIM or nodes[n].dim != POSE_DIM:
                raise ValueError(f"relative token ({f}, {n}): needs two distinct {POSE_DIM}-D "
                                 "pose nodes of the signature")
        self.encoders = nn.ModuleDict({k: nn.Linear(dims_of_key[k], hidden_size) for k in keys})
        self.rel_encoders = nn.ModuleList(
            [nn.Linear(POSE_DIM, hidden_size) for _ in self.relative])
        self.rel_embed: nn.Parameter | None = None    # absent without tokens: older weights
        if self.relative:
            self.rel_embed = nn.Parameter(torch.zeros(1, len(self.relative), hidden_size))
        self.decoders = nn.ModuleDict({k: nn.Linear(hidden_size, dims_of_key[k]) for k in keys})
        self.role_embed = nn.Embedding(len(ROLES), hidden_size)
        self.pos_embed = nn.Parameter(torch.zeros(1, len(self.nodes), hidden_size))
        self.register_buffer(
            "role_ids", torch.tensor([ROLES.index(n.role) for n in self.nodes]), persistent=False)
        self.noise_embedder = NoiseEmbedder(hidden_size, frequency_embedding_size, max_frequency)
        self.blocks = nn.ModuleList(
            [DiTBlock(hidden_size, num_heads, mlp_ratio, dropout) for _ in range(depth)])
        self.final_layer = FinalLayer(hidden_size)
        self._folded: tuple[torch.Tensor, ...] | None = None   # see fold_node_io
        self.initialize_weights()

    def initialize_weights(self) -> None:
        # Transformer and encoder linear layers: Xavier uniform, zero bias.
        def _basic_init(module: nn.Module) -> None:
            if isinstance(module, nn.Linear):
                torch.nn.init.xavier_uniform_(module.weight)
                if module.bias is not None:
                    nn.init.constant_(module.bias, 0)

        self.apply(_basic_init)

        # Role and position embeddings: small random values.
        nn.init.normal_(self.role_embed.weight, std=0.02)
        nn.init.normal_(self.pos_embed, std=0.02)
        if self.rel_embed is not None:
            nn.init.normal_(self.rel_embed, std=0.02)

        # Noise-level embedding MLP.
        nn.init.normal_(self.noise_embedder.mlp[0].weight, std=0.02)
        nn.init.normal_(self.noise_embedder.mlp[2].weight, std=0.02)

        # Zero-out adaLN modulation in the blocks (adaLN-Zero: each block starts as identity).
        for block in self.blocks:
            nn.init.constant_(block.adaLN_modulation[-1].weight, 0)
            nn.init.constant_(block.adaLN_modulation[-1].bias, 0)

        # Zero-out the final modulation and the decoders: F = 0 at initialisation, so the score
        # starts as that of N(0, σ_data² I), −x / (σ² + σ_data²).
        nn.init.constant_(self.final_layer.adaLN_modulation[-1].weight, 0)
        nn.init.constant_(self.final_layer.adaLN_modulation[-1].bias, 0)
        for decoder in self.decoders.values():
            nn.init.constant_(decoder.weight, 0)
            nn.init.constant_(decoder.bias, 0)

    def condition(self, sigma: torch.Tensor) -> Conditioning:
        """Everything that depends on σ alone. sigma: (B,) with B = N or 1 (shared by the batch).

        The sampler evaluates one σ per step for the whole batch, so a caller may compute this
        once per σ and reuse it (:class:`gfc.diffusion.factor.LearnedFactor` does).
        """
        s = sigma.reshape(-1, 1)                                             # (B, 1)
        s2 = s * s + self.sigma_data**2
        c_in = torch.rsqrt(s2)                                               # (B, 1)
        c = self.noise_embedder(torch.log(s[:, 0]) / 4)                      # (B, H)
        return Conditioning(
            c_in=c_in,
            c_skip=s / s2,                                                   # (B, 1)
            c_out=(s if self._c_out_sigma else self.sigma_data) * c_in,      # (B, 1)
            blocks=tuple(block.modulation(c) for block in self.blocks),
            final=self.final_layer.modulation(c),
        )

    def embed_nodes(self, h: torch.Tensor) -> torch.Tensor:
        # h: (N, D) scaled input -> (N, T, H) tokens with role and position embeddings
        if self._folded is not None:
            w_enc, b_enc, _, _ = self._folded
            return torch.addmm(b_enc, h, w_enc).view(h.shape[0], len(self.nodes), -1)
        tokens = torch.stack(
            [self.encoders[n.key](h[:, sl]) for n, sl in zip(self.nodes, self.slices, strict=True)],
            dim=1)                                                           # (N, T, H)
        return tokens + self.pos_embed + self.role_embed(self.role_ids)      # (N, T, H)

    def embed_relative(self, x: torch.Tensor, c_in: torch.Tensor) -> torch.Tensor:
        # x: (N, D) unscaled input -> (N, R, H): per pair (f, n) of ``relative``, node n's pose
        # in node f's frame (relative_pose9; its translation scaled by c_in like the nodes)
        feats = []
        for (f, n), enc in zip(self.relative, self.rel_encoders, strict=True):
            r = relative_pose9(x[:, self.slices[f]], x[:, self.slices[n]])   # (N, 9)
            feats.append(enc(torch.cat([r[:, :3] * c_in, r[:, 3:]], dim=1)))
        return torch.stack(feats, dim=1) + self.rel_embed                    # (N, R, H)

    def unembed_nodes(self, tokens: torch.Tensor) -> torch.Tensor:
        # tokens: (N, T, H) -> (N, D), each token decoded to its node's dims
        if self._folded is not None:
            _, _, w_dec, b_dec = self._folded
            return torch.addmm(b_dec, tokens.reshape(tokens.shape[0], -1), w_dec)
        return torch.cat(
            [self.decoders[n.key](tokens[:, i]) for i, n in enumerate(self.nodes)], dim=1)

    @torch.no_grad()
    def fold_node_io(self) -> None:
        """For inference: fold the per-node encoders (with the role and position embeddings)
        and decoders into one block-diagonal matrix each, so that a forward pass does one matmul
        instead of one per node. Same function; undone by ``train()``; call again after changing
        the weights."""
        T, H, D = len(self.nodes), self.hidden_size, self.dim
        w_enc, b_enc = torch.zeros(D, T * H), torch.zeros(T, H)
        w_dec, b_dec = torch.zeros(T * H, D), torch.zeros(D)
        emb = self.pos_embed[0] + self.role_embed(self.role_ids)             # (T, H)
        for i, (n, sl) in enumerate(zip(self.nodes, self.slices, strict=True)):
            enc, dec = self.encoders[n.key], self.decoders[n.key]
            w_enc[sl, i * H : (i + 1) * H] = enc.weight.T
            b_enc[i] = enc.bias + emb[i]
            w_dec[i * H : (i + 1) * H, sl] = dec.weight.T
            b_dec[sl] = dec.bias
        self._folded = (w_enc, b_enc.reshape(-1), w_dec, b_dec)

    def train(self, mode: bool = True) -> ScoreNet:
        if mode:
            self._folded = None
        return super().train(mode)

    def forward(self, x: torch.Tensor, sigma: torch.Tensor | Conditioning) -> torch.Tensor:
        # x: (N, D) noisy sample, sigma: (N,) or (1,) or its Conditioning -> eps: (N, D)
        cond = sigma if isinstance(sigma, Conditioning) else self.condition(sigma.to(x.dtype))
        tokens = self.embed_nodes(x * cond.c_in)                             # (N, T, H)
        if self.relative:
            tokens = torch.cat([tokens, self.embed_relative(x, cond.c_in)], dim=1)  # (N, T+R, H)
        for block, mod in zip(self.blocks, cond.blocks, strict=True):
            tokens = block(tokens, mod)                                      # (N, T+R, H)
        tokens = self.final_layer(tokens, cond.final)                        # (N, T+R, H)
        out = self.unembed_nodes(tokens[:, :len(self.nodes)])                # (N, D)
        return cond.c_skip * x - cond.c_out * out                            # (N, D)


#################################################################################
#                                  Named configs                                #
#################################################################################

NETWORK_CONFIGS: dict[str, dict[str, Any]] = {
    # Table S1: hidden 128, 2 blocks, 2 heads, MLP ratio 2, dropout 0.1.
    "GFC-S": dict(hidden_size=128, depth=2, num_heads=2, mlp_ratio=2.0, dropout=0.1),
    # A smaller network for quick experiments.
    "GFC-XS": dict(hidden_size=64, depth=1, num_heads=2, mlp_ratio=2.0, dropout=0.0),
}


def build_network(nodes: Sequence[NodeSpec], config: str | dict[str, Any] = "GFC-S",
                  sigma_data: float = 0.5,
                  preconditioning: str = PRECONDITIONING,
                  relative: Sequence[Sequence[int]] = ()) -> ScoreNet:
    """Build a :class:`ScoreNet` from a named config (or a dict of its keyword arguments;
    ``relative`` there, as a checkpoint stores it, or as the argument)."""
    if isinstance(config, str):
        if config not in NETWORK_CONFIGS:
            raise ValueError(f"unknown network config {config!r}; known: {sorted(NETWORK_CONFIGS)}")
        kwargs = NETWORK_CONFIGS[config]
    else:
        kwargs = config
    if relative:
        kwargs = {**kwargs, "relative": relative}
    return ScoreNet(nodes, sigma_data=sigma_data, preconditioning=preconditioning, **kwargs)
