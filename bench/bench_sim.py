"""Timings of the simulated world: per skill execution, per IK, collision check and
motion-planning call. Prints figures; asserts nothing.

    .venv/bin/python bench/bench_sim.py [--seeds 3] [--queries 30]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import numpy as np
from tqdm import tqdm

from gfc import geometry as gm
from gfc.sim import motion
from gfc.sim.arm import Q_HIGH, Q_LOW
from gfc.sim.scene import make_task_scene
from gfc.sim.world import World
from gfc.skills import scripted


def _fmt(xs: list[float], unit: float = 1e3, suffix: str = "ms") -> str:
    if not xs:
        return "-"
    return (f"median {statistics.median(xs) * unit:7.2f} {suffix}  "
            f"mean {statistics.fmean(xs) * unit:7.2f} {suffix}  n={len(xs)}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--queries", type=int, default=30,
                    help="planning queries between random configurations (per-check cost)")
    args = ap.parse_args()

    t0 = time.perf_counter()
    w = World(make_task_scene("hammer_nail", 0))
    build = time.perf_counter() - t0
    ps = w.sync_planning()
    kin = ps.arms["left"]
    rng = np.random.default_rng(0)

    # IK on reachable poses (FK of random configurations in front of the arm)
    ik_times, ik_ok = [], 0
    for _ in tqdm(range(200), desc="ik", leave=False):
        q = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-0.5, 1.0), rng.uniform(-1, 1),
                      rng.uniform(-2.6, -0.8), rng.uniform(-1, 1), rng.uniform(1.0, 3.0),
                      rng.uniform(-1, 1)])
        X = kin.fk(q)
        t = time.perf_counter()
        ik_ok += kin.ik(X, None, rng) is not None
        ik_times.append(time.perf_counter() - t)

    # collision checks: contact-only and with the 1 cm transit clearance
    query = w.query(("left",))
    wide = type(query)(query.arms, query.carry, query.allow, motion.CLEARANCE)
    cc, cc_wide = [], []
    for _ in tqdm(range(500), desc="collision", leave=False):
        q = rng.uniform(-1.5, 1.5, 7)
        t = time.perf_counter()
        ps.free({"left": q}, query)
        cc.append(time.perf_counter() - t)
        t = time.perf_counter()
        ps.free({"left": q}, wide)
        cc_wide.append(time.perf_counter() - t)

    # motion planning between collision-free IK solutions of table-top poses
    plans, plan_ok = [], 0
    for _ in tqdm(range(20), desc="plan", leave=False):
        goals = []
        for _ in range(2):
            p = (rng.uniform(0.3, 0.7), rng.uniform(-0.1, 0.5), rng.uniform(0.15, 0.4))
            goals.append(w.ik("left", gm.make(p, gm.rot_x(np.pi)), query))
        if goals[0] is None or goals[1] is None:
            continue
        t = time.perf_counter()
        res = motion.plan_joint_path(ps, "left", goals[0], goals[1], query, timeout=3.0)
        plans.append(time.perf_counter() - t)
        plan_ok += res.path is not None
    # the planner's cost per collision check (its budgets are counted in checks,
    # gfc.sim.motion.CHECK_SECONDS), over queries between random collision-free
    # configurations, which, unlike the table-top ones, mostly need the planner
    def random_free() -> np.ndarray:
        while True:
            q = rng.uniform(Q_LOW, Q_HIGH)
            if ps.free({"left": q}, query):
                return q

    planner_seconds, checks0 = 0.0, motion.STATS.checks
    for _ in tqdm(range(args.queries), desc="planner checks", leave=False):
        a, b = random_free(), random_free()
        c0, t = motion.STATS.checks, time.perf_counter()
        motion.plan_joint_path(ps, "left", a, b, query, timeout=3.0)
        if motion.STATS.checks > c0:           # OMPL ran, not the straight edge alone
            planner_seconds += time.perf_counter() - t
    planner_checks = motion.STATS.checks - checks0
    w.close()

    # skill executions inside the scripted sequences
    per_skill: dict[str, list[float]] = defaultdict(list)
    seq: dict[str, list[float]] = defaultdict(list)
    steps: dict[str, list[int]] = defaultdict(list)
    for task, fn in (("hammer_place", scripted.hammer_place),
                     ("pot_reorient", scripted.pot_reorient)):
        for seed in tqdm(range(args.seeds), desc=task, leave=False):
            with World(make_task_scene(task, seed), seed=seed) as world:
                t = time.perf_counter()
                outs = fn(world)
                seq[task].append(time.perf_counter() - t)
                for o in outs:
                    key = f"{task}:{o.skill}" + ("" if o.ok else f" ({o.status.value})")
                    per_skill[key].append(o.seconds)
                    steps[key].append(o.sim_steps)

    print(f"world build (hammer_nail scene, 2 clients): {build * 1e3:.0f} ms")
    print(f"IK (DESIGN §6 recipe, kinematic copy):      {_fmt(ik_times)}  solved {ik_ok}/200")
    print(f"collision check (contacts):                {_fmt(cc, 1e6, 'us')}")
    print(f"collision check (1 cm clearance):          {_fmt(cc_wide, 1e6, 'us')}")
    print(f"motion planning (OMPL RRT-Connect):        {_fmt(plans)}  "
          f"solved {plan_ok}/{len(plans)}")
    if planner_checks:
        per = planner_seconds / planner_checks * 1e6
        print(f"planner time per collision check:          {per:7.1f} us over "
              f"{planner_checks} checks (gfc.sim.motion.CHECK_SECONDS: "
              f"{motion.CHECK_SECONDS * 1e6:.0f} us)")
    for key, xs in sorted(per_skill.items()):
        print(f"skill {key:28s} {_fmt(xs)}  sim steps {statistics.median(steps[key]):.0f}")
    for task, xs in seq.items():
        print(f"sequence {task:25s} {_fmt(xs)}")


if __name__ == "__main__":
    main()
