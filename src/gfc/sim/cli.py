"""``gfc render TASK [--seed S] --out FILE.png``: the task's initial scene (640x480).

``gfc build-reach [--out FILE]``: rebuild the arm's reachability map (gfc.sim.reach).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gfc.errors import GFCError


def _render(args: argparse.Namespace) -> int:
    from gfc.sim.render import render_rgb, save_png
    from gfc.sim.scene import TASKS, make_task_scene
    from gfc.sim.world import World

    if args.task not in TASKS:
        raise GFCError(f"unknown task {args.task!r}; known: {', '.join(TASKS)}")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise GFCError(f"--out must name a .png file, got {args.out!r}")
    with World(make_task_scene(args.task, args.seed), seed=args.seed) as world:
        save_png(render_rgb(world, 640, 480), out)
    print(f"wrote {out}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("render", help="render a task's initial scene to a PNG")
    p.add_argument("task", help="task name, e.g. hammer_place")
    p.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    p.add_argument("--out", required=True, help="output PNG file")
    p.set_defaults(func=_render)
    register_reach(subparsers)


def _build_reach(args: argparse.Namespace) -> int:
    import time

    from gfc.sim.reach import MAP_FILE, build_reach_map, save_reach_map

    t0 = time.perf_counter()
    m = build_reach_map(progress=True)
    path = save_reach_map(m, args.out or MAP_FILE)
    print(f"wrote {path}: {int((m.counts > 0).sum())} of {m.counts.size} cells reached "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0


def register_reach(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("build-reach",
                              help="rebuild the Panda's reachability map (shipped)")
    p.add_argument("--out", help="output .npz (default: the shipped map)")
    p.set_defaults(func=_build_reach)
