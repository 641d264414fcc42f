"""``gfc tasks``, ``gfc plan`` and ``gfc eval`` (DESIGN.md §8)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from gfc.compose.cli import sampler_option_args, sampler_options
from gfc.compose.samplers import SAMPLERS
from gfc.errors import GFCError


def register(sub: argparse._SubParsersAction) -> None:
    t = sub.add_parser("tasks", help="list the tasks")
    t.set_defaults(func=cmd_tasks)

    p = sub.add_parser("plan", help="plan a task with GFC and execute the best candidate",
                       description="Sample N candidate plans for TASK's seeded initial scene, "
                                   "rank them by goal satisfaction, write DIR/plan.json, and "
                                   "execute the best in the simulator (--execute).")
    _planning_args(p)
    p.add_argument("--out", type=Path, default=Path("out/plan"), metavar="DIR")
    p.add_argument("--execute", action="store_true",
                   help="execute the ranked candidates (up to --top) until one succeeds")
    p.add_argument("--render", type=Path, default=None, metavar="DIR",
                   help="write frames of the best executed plan (implies --execute)")
    p.set_defaults(func=cmd_plan)

    e = sub.add_parser("eval", help="evaluate a planner on a task over seeded trials")
    _planning_args(e)
    e.add_argument("--trials", type=int, default=100)
    e.add_argument("--planner", default="gfc")
    e.add_argument("--workers", type=int, default=1)
    e.add_argument("--out", type=Path, required=True, metavar="DIR")
    e.set_defaults(func=cmd_eval)


def _planning_args(p: argparse.ArgumentParser) -> None:
    """The arguments `plan` and `eval` share: the task, the seed and the sampler's settings."""
    p.add_argument("task", metavar="TASK")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--candidates", type=int, default=10)
    p.add_argument("--top", type=int, default=5)
    p.add_argument("--sampler", choices=sorted(SAMPLERS), default="sde")
    p.add_argument("--steps", type=int, default=50)
    sampler_option_args(p)
    hold_arg(p)


def hold_arg(p: argparse.ArgumentParser) -> None:
    """How the executing world holds a grasp (`plan --execute`, `eval`, `eval-skills`)."""
    from gfc.sim import HOLDS

    p.add_argument("--hold", choices=HOLDS, default="firm",
                   help="how a grasp holds once friction has verified it: 'firm' fixes the "
                        "object in the hand with a constraint of bounded force until the "
                        "fingers open; 'friction' leaves it to the pads (default: firm)")


def cmd_tasks(args: argparse.Namespace) -> int:
    from gfc.tasks import task_names, task_path
    from gfc.tasks.spec import load_task

    for name in task_names():
        t = load_task(task_path(name))
        print(f"{name:16s} {t.horizon:3d} skills  {t.description.split('.')[0]}")
    return 0


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def cmd_plan(args: argparse.Namespace) -> int:
    from gfc.data.library import load_library
    from gfc.eval.execute import execute_plan
    from gfc.eval.planner import GFCPlanner
    from gfc.sim.scene import make_task_scene
    from gfc.tasks import task_path
    from gfc.tasks.spec import load_task

    if args.top < 1 or args.top > args.candidates:
        raise GFCError(f"--top must be between 1 and --candidates ({args.candidates})")
    task = load_task(task_path(args.task))
    scene = make_task_scene(task.scene, args.seed)
    planner = GFCPlanner(load_library(), candidates=args.candidates, steps=args.steps,
                         sampler=args.sampler, **sampler_options(args))
    planner.plan(task, scene, args.seed)          # warm-up: first-call overheads
    plan = planner.plan(task, scene, args.seed)
    print(f"{task.name}: {task.horizon} skills, {len(plan.compiled.graph.nodes)} nodes, "
          f"{len(plan.compiled.graph.temporal)} skill factors, "
          f"{len(plan.compiled.graph.spatial)} spatial factors; sampled {args.candidates} "
          f"candidates with {args.sampler} in {plan.sample_seconds:.3f} s")
    print(f"{'rank':>4s} {'candidate':>9s} {'goal energy':>12s} {'checks failed':>13s} "
          f"{'denoising error':>15s}")
    for c in plan.candidates:
        print(f"{c.rank:4d} {c.index:9d} {c.goal_energy:12.4f} {c.checks_failed:13d} "
              f"{c.denoising_error:15.3f}")
    record: dict[str, Any] = {
        "task": task.name, "seed": args.seed, "planner": plan.planner,
        "sample_seconds": plan.sample_seconds, "plan_seconds": plan.plan_seconds,
        "sampler": args.sampler, "steps": args.steps,
        "handovers_clear": plan.info.get("handovers_clear"),
        "candidates": [{"rank": c.rank, "index": c.index, "goal_energy": c.goal_energy,
                        "checks_failed": c.checks_failed,
                        "denoising_error": c.denoising_error,
                        "actions": {b.action: c.sample[b.action] for st in plan.compiled.bindings
                                    for b in st if b.action}}
                       for c in plan.candidates],
    }
    if args.execute or args.render:
        from gfc.sim.render import render_rgb, save_png

        record["hold"] = args.hold
        record["executions"] = []
        for c in plan.candidates[: args.top]:
            frames: list[tuple[int, np.ndarray]] = []

            def keyframe(k: int, world: Any, frames: list = frames) -> None:
                if args.render:
                    frames.append((k, render_rgb(world, 640, 480)))

            ex = execute_plan(plan.compiled, c.sample, seed=args.seed, on_step=keyframe,
                              hold=args.hold)
            steps = [{"step": s.step, "skills": s.skills, "status": s.status,
                      "reason": s.reason} for s in ex.steps]
            record["executions"].append({"rank": c.rank, "success": ex.success,
                                         "goal_reached": ex.goal_reached, "steps": steps})
            for s in ex.steps:
                print(f"  rank {c.rank} step {s.step:2d} {' || '.join(s.skills):44s} "
                      f"{s.status}{': ' + s.reason if s.reason else ''}")
            verdict = "SUCCESS" if ex.success else (
                "goal not reached: " + ex.goal_reason if ex.goal_reason else "failed")
            print(f"executed rank {c.rank}: {verdict}")
            if args.render:
                d = args.render / f"rank{c.rank}"
                for k, img in frames:
                    save_png(img, d / f"step{k:02d}.png")
                print(f"  key frames of this execution in {d}/")
            if ex.success:
                break
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = args.out / "plan.json.tmp"
    tmp.write_text(json.dumps(_jsonable(record), indent=1))
    os.replace(tmp, args.out / "plan.json")
    print(f"wrote {args.out / 'plan.json'}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from gfc.eval.harness import TrialConfig, evaluate, format_table
    from gfc.tasks import task_path

    task_path(args.task)  # a clear error for an unknown task
    if args.trials < 1:
        raise GFCError("--trials must be >= 1")
    cfg = TrialConfig(args.task, args.planner, args.candidates, args.top, args.sampler,
                      args.steps, sampler_options(args), args.hold)
    summary = evaluate(cfg, trials=args.trials, seed=args.seed, out=args.out,
                       workers=args.workers)
    print(format_table(summary))
    print(f"wrote {args.out / 'results.json'}, {args.out / 'trials.jsonl'}, "
          f"{args.out / 'steps.png'}")
    return 0
