"""The one evaluation harness for every task and planner (DESIGN.md §7).

A trial: a seeded randomised initial scene, a plan of N candidates ranked by the planner, the
top k executed open-loop in the simulator, each in a fresh world. Reported: top-1 success,
any-of-top-k success, the planning time, and the per-skill-step failure table of Tables S2–S7.
Trials are appended to DIR/trials.jsonl as they finish, so an interrupted evaluation resumes.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gfc.data.store import open_jsonl_append, read_jsonl
from gfc.errors import GFCError
from gfc.eval.execute import Execution, execute_plan
from gfc.eval.planner import Plan, Planner
from gfc.sim.scene import make_task_scene
from gfc.tasks import task_path
from gfc.tasks.spec import TaskSpec, load_task

FAILURES = ("type1", "type2", "type3")


@dataclass
class TrialConfig:
    task: str
    planner: str
    candidates: int = 10
    top: int = 5
    sampler: str = "sde"
    steps: int = 50
    #: the sampler's own settings (mcmc: corrector_steps, final_steps, corrector_below)
    options: dict[str, Any] = field(default_factory=dict)
    #: how the executing world holds a verified grasp (gfc.sim.world.HOLDS)
    hold: str = "friction"

    def key(self) -> dict[str, Any]:
        d = asdict(self)
        if not d["options"]:       # trials recorded before the field existed still match
            del d["options"]
        if d["hold"] == "friction":   # ... and those recorded before this one (friction)
            del d["hold"]
        return d


def make_planner(cfg: TrialConfig) -> Planner:
    """The planners the harness knows, by name."""
    if cfg.planner in ("gfc", f"gfc-{cfg.sampler}"):
        from gfc.data.library import load_library
        from gfc.eval.planner import GFCPlanner

        return GFCPlanner(load_library(), candidates=cfg.candidates, steps=cfg.steps,
                          sampler=cfg.sampler, **cfg.options)
    raise GFCError(f"unknown planner {cfg.planner!r} (available: gfc)")


def trial_seed(seed: int, i: int) -> int:
    return int(seed) * 100_003 + i


def best_execution(executions: list[Execution]) -> int:
    """The executed candidate a trial is judged by: the first success, else the one that got
    furthest (the better-ranked one on ties)."""
    for i, e in enumerate(executions):
        if e.success:
            return i
    reach = [len([s for s in e.steps if s.status == "success"]) for e in executions]
    return int(np.argmax(reach))


def run_trial(task: TaskSpec, planner: Planner, cfg: TrialConfig, seed: int,
              index: int) -> dict[str, Any]:
    scene = make_task_scene(task.scene, seed)
    plan: Plan = planner.plan(task, scene, seed)
    executions = []
    for cand in plan.candidates[: cfg.top]:
        executions.append(execute_plan(plan.compiled, cand.sample, seed=seed, hold=cfg.hold))
    best = best_execution(executions)
    return {
        "trial": index, "seed": seed, "config": cfg.key(),
        "sample_seconds": plan.sample_seconds, "plan_seconds": plan.plan_seconds,
        "goal_energies": [c.goal_energy for c in plan.candidates],
        "executions": [{"rank": r, "success": e.success, "goal_reached": e.goal_reached,
                        "goal_reason": e.goal_reason, "steps": [asdict(s) for s in e.steps]}
                       for r, e in enumerate(executions)],
        "success_top1": bool(executions[0].success),
        "success_topk": any(e.success for e in executions),
        "judged": best,
    }


def step_table(task: TaskSpec, trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per plan step: failures by type at that step and the accumulated success
    (trials whose judged execution passed it), as in Tables S2–S7. A plan whose steps all
    succeed but whose goal is not reached counts as a Type 1 failure of its last step."""
    rows = []
    n_steps = len(task.steps)
    for k, calls in enumerate(task.steps, start=1):
        rows.append({"step": k, "skill": " - ".join(str(c) for c in calls),
                     "type1": 0, "type2": 0, "type3": 0, "accumulated_success": 0})
    for t in trials:
        ex = t["executions"][t["judged"]]
        steps = ex["steps"]
        failed = None
        for s in steps:
            if s["status"] != "success":
                failed = (s["step"], s["status"])
                break
        if failed is None and not ex["goal_reached"]:
            failed = (n_steps, "type1")
        for row in rows:
            k = row["step"]
            if failed is None or k < failed[0]:
                row["accumulated_success"] += 1
            elif k == failed[0]:
                row[failed[1]] += 1
    return rows


def summarise(task: TaskSpec, cfg: TrialConfig, trials: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(trials)
    return {
        "task": cfg.task, "planner": cfg.planner, "trials": n,
        "horizon": task.horizon,
        "candidates": cfg.candidates, "top": cfg.top, "sampler": cfg.sampler,
        "sampler_options": cfg.options, "steps_per_sample": cfg.steps, "hold": cfg.hold,
        "success_top1": sum(t["success_top1"] for t in trials) / max(n, 1),
        "success_topk": sum(t["success_topk"] for t in trials) / max(n, 1),
        "plan_seconds_median": float(np.median([t["plan_seconds"] for t in trials])) if n else 0,
        "sample_seconds_median":
            float(np.median([t["sample_seconds"] for t in trials])) if n else 0,
        "steps": step_table(task, trials),
        "judged_by": "the first successful executed candidate, else the one that got furthest",
    }


def format_table(summary: dict[str, Any]) -> str:
    lines = [f"{summary['task']} — planner {summary['planner']}, {summary['trials']} trials, "
             f"top-1 {100 * summary['success_top1']:.0f}%, any of top-{summary['top']} "
             f"{100 * summary['success_topk']:.0f}%, median plan "
             f"{summary['plan_seconds_median']:.2f} s, {summary.get('hold', 'friction')} hold",
             f"{'step':>4s}  {'skills':48s} {'type1':>5s} {'type2':>5s} {'type3':>5s} "
             f"{'accu. success':>13s}"]
    for r in summary["steps"]:
        lines.append(f"{r['step']:>4d}  {r['skill'][:48]:48s} {r['type1']:5d} {r['type2']:5d} "
                     f"{r['type3']:5d} {r['accumulated_success']:13d}")
    return "\n".join(lines)


def plot_summary(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["steps"]
    fig, ax = plt.subplots(figsize=(max(5, 0.7 * len(rows) + 2), 3.5))
    x = np.arange(len(rows))
    bottom = np.array([r["accumulated_success"] for r in rows], dtype=float)
    ax.bar(x, bottom, color="#4c9f70", label="accumulated success")
    for kind, color in zip(FAILURES, ("#d95f02", "#7570b3", "#e7298a"), strict=True):
        v = np.array([r[kind] for r in rows], dtype=float)
        ax.bar(x, v, bottom=bottom, color=color, label=kind.replace("type", "Type "))
        bottom = bottom + v
    ax.set_xticks(x, [str(r["step"]) for r in rows])
    ax.set_xlabel("skill step")
    ax.set_ylabel("trials")
    ax.set_title(f"{summary['task']} ({summary['planner']}): any of top-{summary['top']} "
                 f"{100 * summary['success_topk']:.0f}%")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- parallel trials

_WORKER: dict[str, Any] = {}


def _init_worker(cfg_dict: dict[str, Any]) -> None:
    import torch

    torch.set_num_threads(1)
    cfg = TrialConfig(**cfg_dict)
    _WORKER["cfg"] = cfg
    _WORKER["task"] = load_task(task_path(cfg.task))
    _WORKER["planner"] = make_planner(cfg)


def _run_one(args: tuple[int, int]) -> dict[str, Any]:
    index, seed = args
    return run_trial(_WORKER["task"], _WORKER["planner"], _WORKER["cfg"], seed, index)


def _read_done(path: Path, cfg: TrialConfig) -> dict[int, dict[str, Any]]:
    return {int(rec["trial"]): rec for rec in read_jsonl(path) if rec.get("config") == cfg.key()}


def evaluate(cfg: TrialConfig, *, trials: int, seed: int, out: Path, workers: int = 1,
             progress: bool = True,
             run: Callable[[list[tuple[int, int]]], Iterator[dict[str, Any]]] | None = None
             ) -> dict[str, Any]:
    task = load_task(task_path(cfg.task))
    out.mkdir(parents=True, exist_ok=True)
    log = out / "trials.jsonl"
    done = _read_done(log, cfg)
    todo = [(i, trial_seed(seed, i)) for i in range(trials) if i not in done]
    bar = tqdm(total=trials, initial=trials - len(todo), desc=f"eval {cfg.task}",
               disable=not progress)
    with open_jsonl_append(log) as fh:
        if todo:
            if run is not None:
                results: Iterator[dict[str, Any]] = run(todo)
            else:
                # a fresh process per trial: the motion planner's random numbers come from one
                # sequence per process, so a trial run after others would plan differently
                # (gfc.sim.motion). A trial's record then depends on its seed alone, not on
                # the number of workers or on which trials a worker ran before
                ctx = mp.get_context("spawn")
                pool = ctx.Pool(max(1, workers), initializer=_init_worker,
                                initargs=(cfg.key(),), maxtasksperchild=1)
                results = pool.imap_unordered(_run_one, todo)
            for rec in results:
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
                done[int(rec["trial"])] = rec
                bar.update(1)
            if run is None:
                pool.close()
                pool.join()
    bar.close()
    records = [done[i] for i in sorted(done) if i < trials]
    summary = summarise(task, cfg, records)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, out / "results.json")
    plot_summary(summary, out / "steps.png")
    return summary
