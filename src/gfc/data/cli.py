"""``gfc collect``, ``gfc build-library``, ``gfc skills`` and ``gfc eval-skills``."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from gfc.compose.cli import sampler_option_args, sampler_options
from gfc.errors import GFCError
from gfc.eval.cli import hold_arg

DATA_DIR = "out/data"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("collect", help="collect skill data in the simulator")
    p.add_argument("skill", help="pick, place, move, regrasp, push, pull (or 'all')")
    p.add_argument("--object", help="one object kind (default: every object of the skill)")
    p.add_argument("--target", help="Place target kind: table, box, hammer_box")
    p.add_argument("--n", type=int, help="successful transitions per model (default per skill)")
    p.add_argument("--data", default=DATA_DIR, help=f"data directory (default {DATA_DIR})")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run_collect)

    p = subparsers.add_parser("build-library",
                              help="collect every skill's data and train the whole library")
    p.add_argument("--data", default=DATA_DIR)
    p.add_argument("--library", help="library directory (default: the shipped gfc/library)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, help="training steps per model")
    p.add_argument("--network", help="network config (default: the shipped library's)")
    p.add_argument("--fresh", action="store_true",
                   help="from scratch: delete the data directory first")
    p.add_argument("--train-only", action="store_true", help="train on the data collected")
    p.add_argument("--models", nargs="*", help="only these models (names, see gfc skills)")
    p.set_defaults(func=run_build)

    p = subparsers.add_parser("skills", help="list the skill library")
    p.add_argument("--library", help="library directory (default: the shipped one)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_skills)

    p = subparsers.add_parser("eval-skills",
                              help="execute each skill model's samples from fresh scenes")
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--library")
    p.add_argument("--models", nargs="*")
    p.add_argument("--sampler", default="sde", choices=("ode", "sde", "mcmc"))
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--workers", type=int, default=1,
                   help="processes; each evaluates whole models (default 1)")
    sampler_option_args(p)
    hold_arg(p)
    p.set_defaults(func=run_eval)


def _keys(skill: str, obj: str | None, target: str | None) -> list[Any]:
    from gfc.data.models import all_models, find_models

    if skill == "all":
        return list(all_models())
    return find_models(skill, obj, target)


def run_collect(args: argparse.Namespace) -> int:
    from gfc.data.collect import collect

    keys = _keys(args.skill, args.object, args.target)
    res = collect(keys, args.data, seed=args.seed, workers=args.workers, target=args.n)
    for name, s in res.items():
        c = s["counts"]
        print(f"{name:28s} {s['successes']:5d} ok / {c.get('attempts', 0):5d} attempts "
              f"(type1 {c.get('type1', 0)}, type2 {c.get('type2', 0)}, "
              f"type3 {c.get('type3', 0)})  {s['seconds']:.0f} s")
    return 0


def run_build(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from gfc.data.collect import collect
    from gfc.data.library import LIBRARY_DIR, NETWORK, TRAIN_STEPS, train_library
    from gfc.data.models import all_models

    keys = all_models()
    if args.models:
        known = {k.name for k in keys}
        bad = [m for m in args.models if m not in known]
        if bad:
            raise GFCError(f"unknown models {bad}; see `gfc skills`")
        keys = [k for k in keys if k.name in args.models]
    t0 = time.perf_counter()
    if args.fresh and Path(args.data).exists():
        shutil.rmtree(args.data)
    if not args.train_only:
        print("collecting data (resumes where it stopped)")
        collect(list(keys), args.data, seed=args.seed, workers=args.workers)
    t1 = time.perf_counter()
    print(f"collection: {t1 - t0:.0f} s; training {len(keys)} models")
    lib = args.library or LIBRARY_DIR
    path = train_library([k.name for k in keys], args.data, lib, workers=args.workers,
                         steps=args.steps or TRAIN_STEPS, network=args.network or NETWORK,
                         seed=args.seed)
    print(f"library written: {path}  (collection {t1 - t0:.0f} s, training "
          f"{time.perf_counter() - t1:.0f} s)")
    return 0


def run_skills(args: argparse.Namespace) -> int:
    from gfc.data.library import load_library

    lib = load_library(args.library)
    if args.json:
        print(json.dumps([e.to_dict() for e in lib.entries], indent=1))
        return 0
    print(f"{'model':28s} {'skill':8s} {'object':10s} {'target':10s} {'data':>5s} "
          f"{'yield':>6s}  nodes")
    for e in lib.entries:
        att = sum(y.get("attempts", 0) for y in e.yields.values())
        ok = sum(y.get("successes", 0) for y in e.yields.values())
        yl = f"{ok / att:.2f}" if att else "-"
        nodes = ", ".join(f"{n}:{d}" for n, d in zip(e.node_names, e.node_dims, strict=True))
        print(f"{e.name:28s} {e.skill:8s} {e.object:10s} {e.target or '-':10s} "
              f"{e.dataset_size:5d} {yl:>6s}  {nodes}")
    print(f"{len(lib.entries)} models, {lib.size_bytes() / 1e6:.1f} MB at {lib.root}")
    return 0


def run_eval(args: argparse.Namespace) -> int:
    from gfc.data.evaluate import eval_skills
    from gfc.data.library import load_library

    lib = load_library(args.library)
    if args.models:
        known = {e.name for e in lib.entries}
        bad = [m for m in args.models if m not in known]
        if bad:
            raise GFCError(f"unknown models {bad}; see `gfc skills`")
    if args.workers < 1:
        raise GFCError(f"--workers must be >= 1, got {args.workers}")
    opts = sampler_options(args)
    rep = eval_skills(lib, args.trials, args.seed, args.out, models=args.models,
                      sampler=args.sampler, steps=args.steps, options=opts,
                      workers=args.workers, hold=args.hold)
    print(f"{'model':28s} {'trials':>6s} {'success':>8s} {'t1':>4s} {'t2':>4s} {'t3':>4s}")
    for r in rep["skills"]:
        print(f"{r['model']:28s} {r['trials']:6d} {r['success']:8.2f} {r['type1']:4d} "
              f"{r['type2']:4d} {r['type3']:4d}")
    print(f"mean success {rep['mean_success']:.3f}, min {rep['min_success']:.3f} "
          f"({rep['sampler']}, {rep['hold']} hold, {rep['seconds']:.0f} s) -> "
          f"{args.out}/skills.json")
    return 0
