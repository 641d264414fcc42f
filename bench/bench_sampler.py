"""Wall time of composed sampling (4000 candidates, 50 steps) in each mode, and its accuracy
against the closed-form law. Run: .venv/bin/python bench/bench_sampler.py"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from gfc.compose import sample_plan
from gfc.compose.closed_form import gaussian_target
from gfc.compose.demo import law_errors
from gfc.compose.examples import gaussian_chain, parallel_chains
from gfc.graph import load_graph

torch.set_num_threads(1)
N = 4000
PROBLEMS = {
    "chain2 (examples/chain.yaml)": gaussian_chain(0, length=2),
    "chain5, 3-D states": gaussian_chain(12, length=5, state_dim=3),
    "two parallel chains": parallel_chains(13),
}


def main() -> None:
    print(f"in-process sampling, {N} candidates, 50 steps (sampler's own wall time)")
    print(f"{'problem':30s} {'sampler':7s} {'seconds':>8s} {'evals':>6s} {'mean err':>9s}"
          f" {'cov err':>8s} {'cov err (uncomp.)':>18s}")
    for name, g in PROBLEMS.items():
        graph = load_graph(g)
        names, mean, cov = gaussian_target(graph)
        _, mean_u, cov_u = gaussian_target(graph, compensate=False)
        for sampler in ("ode", "sde", "mcmc"):
            res = sample_plan(graph, N, sampler=sampler, seed=0)
            S = np.concatenate([res.samples[n] for n in names], axis=1)
            m, c = law_errors(S, mean, cov)
            _, cu = law_errors(S, mean_u, cov_u)
            print(f"{name:30s} {sampler:7s} {res.seconds:8.3f} {res.evaluations:6d} {m:9.3f}"
                  f" {c:8.3f} {cu:18.3f}")
    print()
    print(f"`gfc sample` end to end (process start, load, sample, write), {N} candidates:")
    with tempfile.TemporaryDirectory() as tmp:
        graph_file = Path(tmp) / "chain5.yaml"
        graph_file.write_text(yaml.safe_dump(PROBLEMS["chain5, 3-D states"]))
        gfc = [sys.executable, "-m", "gfc.cli"]
        for sampler in ("ode", "sde", "mcmc"):
            t0 = time.perf_counter()
            subprocess.run([*gfc, "sample", str(graph_file), "--out", f"{tmp}/s.npz",
                            "--candidates", str(N), "--sampler", sampler], check=True,
                           capture_output=True, env={**os.environ})
            print(f"  {sampler:5s} {time.perf_counter() - t0:7.2f} s")


if __name__ == "__main__":
    main()
