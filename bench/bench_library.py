"""How close each skill model's samples come to its own successful training data.

For every model of a library and a few transitions of its data: fix the model's pre-condition
nodes to that transition's, sample the action, and measure the distance from each sampled
action to the nearest training action (position in mm, rotation in rad). A model whose samples
lie far from every successful transition it was trained on executes badly; the column ``data
NN`` is the same distance between the training actions themselves (leave one out), the scale of
the data's own spacing. Needs the collected data (``gfc build-library`` or ``gfc collect``).

Run: .venv/bin/python bench/bench_library.py [--library DIR] [--data out/data] [--sampler sde]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from gfc import geometry as gm
from gfc.data.collect import training_matrix
from gfc.data.evaluate import condition_and_sample
from gfc.data.library import load_library


def _nn(a: np.ndarray, b: np.ndarray, exclude_self: bool = False) -> tuple[np.ndarray, ...]:
    """Per row of a: position (m) and rotation (rad) distance to the nearest pose of b."""
    Xa, Xb = gm.vec9_to_pose(a), gm.vec9_to_pose(b)
    dp = np.linalg.norm(Xa[:, None, :3, 3] - Xb[None, :, :3, 3], axis=-1)
    tr = np.einsum("aij,bij->ab", Xa[:, :3, :3], Xb[:, :3, :3])
    dr = np.arccos(np.clip((tr - 1) / 2, -1, 1))
    cost = dp + 0.05 * dr           # 1 rad counts as 5 cm when choosing the nearest
    if exclude_self:
        cost = cost + np.eye(len(a)) * 1e9
    j = cost.argmin(1)
    return dp[np.arange(len(a)), j], dr[np.arange(len(a)), j]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--library")
    ap.add_argument("--data", default="out/data")
    ap.add_argument("--models", nargs="*")
    ap.add_argument("--sampler", default="sde", choices=("ode", "sde", "mcmc"))
    ap.add_argument("--final-steps", type=int)
    ap.add_argument("--conditions", type=int, default=10)
    ap.add_argument("--samples", type=int, default=8)
    args = ap.parse_args()
    torch.set_num_threads(1)
    if not Path(args.data).is_dir():
        print(f"skipped: no collected data at {args.data} (run `gfc build-library` first)")
        return
    lib = load_library(args.library)
    opts = {"final_steps": args.final_steps} if args.final_steps else {}
    print(f"{'model':26s} {'data':>5s} {'data NN mm':>10s} {'sample NN mm':>12s} "
          f"{'p90 mm':>7s} {'rot rad':>8s} {'s/sample':>8s}")
    rng = np.random.default_rng(0)
    for e in lib.entries:
        if args.models and e.name not in args.models:
            continue
        if e.skill in ("push", "pull"):
            continue                      # (x, y, r, θ) actions: not poses
        x, _ = training_matrix(e.key, args.data)
        off = np.cumsum([0, *e.node_dims])
        cols = {n: slice(off[i], off[i + 1]) for i, n in enumerate(e.node_names)}
        A = x[:, cols["action"]]
        data_dp, _ = _nn(A, A, exclude_self=True)
        model = lib.model(e.skill, e.object, e.target)
        dps, drs = [], []
        t0 = time.perf_counter()
        for i in rng.choice(len(x), min(args.conditions, len(x)), replace=False):
            obs = {n: x[i, cols[n]] for n in e.node_names if n.startswith("pre_")}
            s = condition_and_sample(model, e, obs, args.samples, sampler=args.sampler,
                                     steps=50, seed=int(i), options=opts)
            dp, dr = _nn(s["action"], A)
            dps.append(dp), drs.append(dr)
        per = (time.perf_counter() - t0) / (args.conditions * args.samples)
        dp, dr = np.concatenate(dps), np.concatenate(drs)
        print(f"{e.name:26s} {len(x):5d} {np.median(data_dp) * 1e3:10.1f} "
              f"{np.median(dp) * 1e3:12.1f} {np.percentile(dp, 90) * 1e3:7.1f} "
              f"{np.median(dr):8.3f} {per:8.3f}", flush=True)


if __name__ == "__main__":
    main()
