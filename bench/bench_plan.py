"""Sampling time of 10 candidate plans for every task with the shipped skill library
(the paper: 2.6 s for Pour Cup, 6 s for Hammer Nail on an RTX A6000).

Run: .venv/bin/python bench/bench_plan.py [--repeats 5] [--tasks hammer_nail ...]
     [--settings sde sde-thread ...]
"""

from __future__ import annotations

import argparse
import statistics

import torch

from gfc.compose import sample_plan
from gfc.data.library import load_library
from gfc.errors import GFCError
from gfc.sim.scene import make_task_scene
from gfc.tasks import task_names, task_path
from gfc.tasks.compile import compile_task
from gfc.tasks.spec import load_task

#: (column, sampler, options); mcmc-low: 10 corrector steps at each level with σ <= 0.3 and
#: 50 at σ_min, the setting of the README's `eval-skills --sampler mcmc` figures
#: sde: the temporal score in a forked child process beside the spatial one (the default where
#: torch runs one intra-op thread, as here); sde-thread: in a second thread instead;
#: sde-serial: the two one after the other in one thread. All three draw the same samples.
SETTINGS = (("ode", "ode", {}), ("sde", "sde", {}), ("sde-thread", "sde", {"overlap": "thread"}),
            ("sde-serial", "sde", {"overlap": False}),
            ("mcmc", "mcmc", {"final_steps": 200}),
            ("mcmc-low", "mcmc", {"corrector_steps": 10, "final_steps": 50,
                                  "corrector_below": 0.3}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--candidates", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tasks", nargs="+", default=None, help="only these tasks (default: all)")
    labels = [label for label, _, _ in SETTINGS]
    ap.add_argument("--settings", nargs="+", default=labels, choices=labels,
                    help="only these columns (default: all; the mcmc ones take most of the time)")
    args = ap.parse_args()
    settings = [s for s in SETTINGS if s[0] in args.settings]
    names = task_names()
    unknown = sorted(set(args.tasks or ()) - set(names))
    if unknown:
        ap.error(f"unknown task(s) {', '.join(unknown)}; known: {', '.join(names)}")
    torch.set_num_threads(args.threads)
    library = load_library()
    print(f"{args.candidates} candidates, 50 steps, {args.threads} intra-op thread(s); median of "
          f"{args.repeats}, the settings in alternation (sampler wall time, models loaded, "
          f"graph compiled)")
    heads = {label: "mcmc(200) s" if label == "mcmc" else f"{label} s" for label, _, _ in settings}
    widths = {label: max(7, len(head)) for label, head in heads.items()}
    print(f"{'task':16s} {'skills':>6s} {'models':>6s} {'free dims':>9s} "
          + " ".join(f"{heads[label]:>{widths[label]}s}" for label, _, _ in settings))
    for name in args.tasks or names:
        task = load_task(task_path(name))
        try:
            ct = compile_task(task, make_task_scene(task.scene, 0), library)
        except GFCError as exc:
            print(f"{name:16s} {task.horizon:6d}  skipped: {exc}")
            continue
        layout = ct.graph.compile()
        runs: dict[str, list[float]] = {label: [] for label, _, _ in settings}
        for _, sampler, opts in settings:                                       # warm-up
            sample_plan(layout, args.candidates, sampler=sampler, seed=0, **opts)
        for r in range(args.repeats):    # the settings in alternation: the machine's speed drifts
            for label, sampler, opts in settings:
                runs[label].append(sample_plan(layout, args.candidates, sampler=sampler, seed=r,
                                               **opts).seconds)
        times = {label: statistics.median(ts) for label, ts in runs.items()}
        print(f"{name:16s} {task.horizon:6d} {len(layout.groups):6d} {layout.free_dim:9d} "
              + " ".join(f"{times[label]:{widths[label]}.3f}" for label, _, _ in settings))


if __name__ == "__main__":
    main()
