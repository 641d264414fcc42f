"""``gfc train DATA.npz --factor FACTOR.yaml --out CKPT [--steps N] [--seed S]`` (DESIGN.md §8),
and ``--relative FRAME:NODE`` for a relative input token (gfc.diffusion.network)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gfc.diffusion.checkpoint import checkpoint_paths
from gfc.diffusion.signature import load_dataset, load_signature
from gfc.diffusion.train import TrainConfig, relative_indices, train_model, with_overrides
from gfc.errors import GFCError


def register(subparsers: Any) -> None:
    defaults = TrainConfig()
    p = subparsers.add_parser(
        "train",
        help="train one skill diffusion model (denoising score matching)",
        description=(
            "Train a skill score model on DATA.npz (one (M, dim) array per node of FACTOR.yaml, "
            "in the global normalised coordinates) and write the checkpoint CKPT.safetensors + "
            "CKPT.json (CKPT may also be given as either file name)."),
    )
    p.add_argument("data", type=Path, metavar="DATA.npz")
    p.add_argument("--factor", type=Path, required=True, metavar="FACTOR.yaml",
                   help="the factor's node signature: name and nodes (name, dim, role[, kind])")
    p.add_argument("--out", type=Path, required=True, metavar="CKPT",
                   help="checkpoint path stem; writes CKPT.safetensors and CKPT.json")
    p.add_argument("--steps", type=int, default=None,
                   help=f"optimisation steps (default {defaults.steps})")
    p.add_argument("--seed", type=int, default=None, help=f"seed (default {defaults.seed})")
    p.add_argument("--batch-size", type=int, default=None,
                   help=f"batch size (default {defaults.batch_size})")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help=f"steps between periodic checkpoints, 0 = final only "
                        f"(default {defaults.checkpoint_every})")
    p.add_argument("--relative", action="append", default=[], metavar="FRAME:NODE",
                   help="an extra input token: pose node NODE in pose node FRAME's frame "
                        "(repeatable; both 9-D pose nodes of FACTOR.yaml)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    signature = load_signature(args.factor)
    data = load_dataset(args.data, signature)
    relative = []
    for text in args.relative:
        pair = tuple(text.split(":"))
        try:
            if len(pair) != 2:
                raise ValueError("not a pair of node names")
            relative_indices(signature, [pair])        # what training would refuse
        except ValueError as exc:
            raise GFCError(f"--relative {text!r}: {exc} (expected FRAME:NODE)") from None
        relative.append(pair)
    try:
        config = with_overrides(TrainConfig(), steps=args.steps, seed=args.seed,
                                batch_size=args.batch_size,
                                checkpoint_every=args.checkpoint_every,
                                relative=tuple(relative) or None)
    except ValueError as exc:
        raise GFCError(str(exc)) from None
    result = train_model(
        data, signature, config=config, out=args.out, progress=not args.quiet,
        data_info={"file": str(args.data), "factor_file": str(args.factor)})
    weights, meta = checkpoint_paths(args.out)
    print(f"trained {signature.name}: {config.steps} steps on {data.shape[0]} samples in "
          f"{result.seconds:.1f} s (final loss {result.final_loss:.4f})", file=sys.stderr)
    print(f"wrote {weights} and {meta}")
    return 0
