"""``gfc sample`` (DESIGN.md §8) and the composed-sampling demo."""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gfc.compose.samplers import SAMPLERS
from gfc.compose.sampling import sample_plan
from gfc.errors import GFCError
from gfc.graph import load_graph


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sample", help="sample a low-level graph file",
                       description="Sample every free node of a graph file by composed reverse "
                                   "diffusion; writes one (N, dim) array per node to FILE.npz.")
    p.add_argument("graph", type=Path, metavar="GRAPH.yaml")
    p.add_argument("--out", type=Path, required=True, metavar="FILE.npz")
    p.add_argument("--candidates", type=int, default=10, metavar="N")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--sampler", choices=sorted(SAMPLERS), default="mcmc")
    p.add_argument("--seed", type=int, default=0)
    sampler_option_args(p)
    p.add_argument("--no-compensation", action="store_true",
                   help="sum the temporal scores of shared nodes instead of averaging (for study)")
    p.set_defaults(func=cmd_sample)

    d = sub.add_parser("demo", help="run the main demo job")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--candidates", type=int, default=4000)
    d.set_defaults(func=cmd_demo)


def sampler_option_args(p: argparse.ArgumentParser) -> None:
    """The mcmc sampler's settings (``gfc sample``, ``plan``, ``eval`` and ``eval-skills``)."""
    p.add_argument("--corrector-steps", type=int, default=None,
                   help="mcmc: Langevin corrector steps at each level (default 1)")
    p.add_argument("--final-steps", type=int, default=None,
                   help="mcmc: Langevin steps at the last level (default: sized from the field)")
    p.add_argument("--corrector-below", type=float, default=None, metavar="SIGMA",
                   help="mcmc: corrector steps only at the levels with sigma <= SIGMA")


def sampler_options(args: argparse.Namespace) -> dict[str, Any]:
    """The mcmc settings given on the command line, checked: the other samplers have none."""
    opts = {k: v for k in ("corrector_steps", "final_steps", "corrector_below")
            if (v := getattr(args, k, None)) is not None}
    for k, v in opts.items():
        flag = "--" + k.replace("_", "-")
        if args.sampler != "mcmc":
            raise GFCError(f"{flag} is a setting of the mcmc sampler; the {args.sampler} "
                           "sampler has none")
        if v < 0:
            raise GFCError(f"{flag} must be >= 0, got {v}")
    return opts


def write_npz_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an npz next to ``path`` and move it into place: an old file is never half-replaced."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp.npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def cmd_sample(args: argparse.Namespace) -> int:
    if args.out.suffix != ".npz":
        raise GFCError(f"--out must name a .npz file, got {args.out}")
    graph = load_graph(args.graph)
    opts = sampler_options(args)
    res = sample_plan(graph, args.candidates, steps=args.steps, sampler=args.sampler,
                      seed=args.seed, compensate=not args.no_compensation, progress=True, **opts)
    write_npz_atomic(args.out, res.samples)
    print(f"sampled {args.candidates} candidates of {len(res.samples)} nodes with {args.sampler} "
          f"({args.steps} steps, {res.evaluations} field evaluations) in {res.seconds:.3f} s")
    for name, arr in res.samples.items():
        print(f"  {name:>12s}  mean {np.array2string(arr.mean(0), precision=3)}"
              f"  std {np.array2string(arr.std(0), precision=3)}")
    print(f"wrote {args.out}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from gfc.compose.demo import run_demo

    run_demo(seed=args.seed, candidates=args.candidates)
    return 0
