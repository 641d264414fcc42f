"""Skill score network: forward time at the sampler's batch sizes, and training throughput.

    .venv/bin/python bench/bench_network.py [--threads 1 2] [--train-steps 200]

Forward times are of ``LearnedFactor.score`` (one forward pass, σ conditioning cached as in a
sampling run, node encoders folded) and of the raw network with σ computed each call. By default
``score`` and training use one thread (``INFERENCE_THREADS``, ``TrainConfig.threads``); the
``--threads`` list overrides both, to compare. Two threads are only faster on an otherwise idle
machine; with one other busy process they are slower by orders of magnitude (oversubscribed
OpenMP), which is why one is the default. The signature is a 5-token
pick-like factor: object and gripper poses before and after (9-D each: position + 6-D rotation)
and a 9-D grasp, 45 coordinates; and a 3-token toy factor (5 coordinates).
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
import torch

from gfc.diffusion import LearnedFactor, TrainConfig, build_network, parse_signature, train_model
from gfc.diffusion import factor as factor_module
from gfc.diffusion.schedule import DEFAULT_SCHEDULE
from gfc.diffusion.train import with_overrides

PICK = parse_signature({"name": "pick", "nodes": [
    {"name": "obj0", "dim": 9, "role": "pre", "kind": "pose"},
    {"name": "ee0", "dim": 9, "role": "pre", "kind": "pose"},
    {"name": "grasp", "dim": 9, "role": "action", "kind": "pose"},
    {"name": "obj1", "dim": 9, "role": "effect", "kind": "pose"},
    {"name": "ee1", "dim": 9, "role": "effect", "kind": "pose"},
]})
TOY = parse_signature({"name": "toy", "nodes": [
    {"name": "s0", "dim": 2, "role": "pre"},
    {"name": "a0", "dim": 1, "role": "action"},
    {"name": "s1", "dim": 2, "role": "effect"},
]})
BATCHES = (10, 50, 200, 1000)


def _time(fn, min_seconds: float = 0.3) -> float:
    """Median seconds per call over repeated timed windows."""
    for _ in range(5):
        fn()
    reps, times = 1, []
    while True:
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        dt = time.perf_counter() - t0
        if dt > 0.05:
            break
        reps *= 2
    deadline = time.perf_counter() + min_seconds
    while time.perf_counter() < deadline or len(times) < 3:
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        times.append((time.perf_counter() - t0) / reps)
    return float(np.median(times))


def _raw(net: torch.nn.Module, x: torch.Tensor) -> None:
    with torch.no_grad():
        net(x, torch.tensor([0.3]))


def bench_forward(threads: int) -> None:
    torch.set_num_threads(threads)
    factor_module.INFERENCE_THREADS = threads      # score() otherwise always uses one thread
    for sig in (PICK, TOY):
        torch.manual_seed(0)
        factor = LearnedFactor(build_network(sig.nodes), sig, DEFAULT_SCHEDULE)
        net = factor.network
        sigmas = DEFAULT_SCHEDULE.sigmas(50).tolist()
        for b in BATCHES:
            x = torch.randn(b, sig.dim)
            cycle = itertools.cycle(sigmas)
            ts = _time(lambda f=factor, x=x, c=cycle: f.score(x, next(c)))
            tr = _time(lambda n=net, x=x: _raw(n, x))
            print(f"forward  threads={threads} {sig.name:5s} tokens={len(sig.nodes)} "
                  f"batch={b:5d}: score {ts * 1e3:7.3f} ms  ({ts / b * 1e6:6.2f} us/sample)   "
                  f"raw forward {tr * 1e3:7.3f} ms")


def bench_train(threads: int, steps: int) -> None:
    torch.set_num_threads(threads)
    for sig in (TOY, PICK):
        data = np.random.default_rng(0).normal(size=(4000, sig.dim)).astype(np.float32) * 0.3
        cfg = with_overrides(TrainConfig(), steps=steps, warmup_steps=min(100, steps),
                             threads=threads)
        result = train_model(data, sig, config=cfg)
        sps = steps * cfg.batch_size / result.seconds
        full = TrainConfig().steps * cfg.batch_size / sps
        print(f"training threads={threads} {sig.name:5s} tokens={len(sig.nodes)} "
              f"batch={cfg.batch_size}: {sps:8.0f} samples/s, {result.seconds / steps * 1e3:6.1f} "
              f"ms/step -> default {TrainConfig().steps} steps in ~{full:.0f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--train-steps", type=int, default=200)
    ap.add_argument("--no-train", action="store_true")
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads by default")
    for th in args.threads:
        bench_forward(th)
    if not args.no_train:
        for th in args.threads:
            bench_train(th, args.train_steps)


if __name__ == "__main__":
    main()
