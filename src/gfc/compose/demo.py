"""The composed-sampling demo: GFC's samplers against the closed form on a Gaussian plan."""

from __future__ import annotations

import numpy as np

from gfc.compose.closed_form import gaussian_target
from gfc.compose.examples import parallel_chains
from gfc.compose.sampling import sample_plan
from gfc.graph import load_graph


def law_errors(samples: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """(largest |mean error| in target stds, relative Frobenius error of the covariance)."""
    std = np.sqrt(np.diag(cov))
    mean_err = float(np.max(np.abs(samples.mean(0) - mean) / std))
    cov_err = float(np.linalg.norm(np.cov(samples.T) - cov) / np.linalg.norm(cov))
    return mean_err, cov_err


def run_demo(seed: int = 0, candidates: int = 4000) -> None:
    graph = load_graph(parallel_chains(seed))
    names, mean, cov = gaussian_target(graph)
    _, mean_u, cov_u = gaussian_target(graph, compensate=False)
    print("GFC composed sampling on a two-arm Gaussian plan with a known answer")
    print(f"  nodes: {', '.join(graph.nodes)}")
    print(f"  temporal factors: {', '.join(f.name for f in graph.temporal)}")
    print(f"  spatial factor joining the arms: {', '.join(f.name for f in graph.spatial)}")
    print(f"  compensated (shared) nodes: {', '.join(graph.compensated_nodes())}")
    print(f"  {candidates} candidates, 50 steps; errors against the stationary law of "
          "Algorithm 1's")
    print("  composed field (mean in target stds, covariance relative Frobenius):")
    print(f"  {'sampler':8s} {'mean err':>9s} {'cov err':>8s} {'cov err vs uncompensated':>26s}"
          f" {'seconds':>8s}")
    for sampler in ("ode", "sde", "mcmc"):
        res = sample_plan(graph, candidates, sampler=sampler, seed=seed)
        S = np.concatenate([res.samples[n] for n in names], axis=1)
        m_err, c_err = law_errors(S, mean, cov)
        _, c_err_u = law_errors(S, mean_u, cov_u)
        print(f"  {sampler:8s} {m_err:9.3f} {c_err:8.3f} {c_err_u:26.3f} {res.seconds:8.2f}")
    print("  ode collapses the variance (expected for summed scores); mcmc samples the composed")
    print("  law, and is far from the uncompensated one: the compensation of Eq. S4 matters.")
