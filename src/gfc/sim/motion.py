"""Collision-free joint-space motion with OMPL (RRT-Connect), checked on the planning scene.

Edge checking: OMPL's discrete motion validator checks states every
``resolution * maximum_extent`` along an edge. We set it so that consecutive checked states are
at most ``EDGE_STEP`` rad apart (L2 over the 7 joints). No point of an arm or of what it holds is
farther than ~1.1 m from any joint axis, so a step moves every point by at most
``sqrt(7) * 1.1 * EDGE_STEP`` ≈ 0.9 cm: less than a 1 cm wall plus a finger's thickness, so no
wall of 1 cm can be jumped over (tests/test_sim_world.py checks one).

The planner searches with edges checked at ``COARSE_EDGE_STEP`` first and checks every edge of
the path it finds at ``EDGE_STEP``; only a path that fails that check is searched for again at
``EDGE_STEP``, in the time left. At ``EDGE_STEP`` throughout, an extension of 0.6 rad costs 200
collision checks (about 12 ms), and RRT-Connect ran out of its 3 s on paths it finds at the
coarse step: of 6 Pour Cup carries that had failed so, 4 found a path in 3 s (4 in 20 s at
``EDGE_STEP``).

Reproducibility: the planner and the path simplifier stop after a number of collision checks,
not after a time (``timeout`` seconds buy ``timeout / CHECK_SECONDS`` checks), so a query
gives the same path on a busy machine as on an idle one; a wall-clock limit of
``WALL_FACTOR`` times the nominal time stays as a safety net only. OMPL's random numbers come
from one seed sequence per process (its seed cannot be reset once drawn from), so a query's
path also depends on the queries the process made before it: the evaluation harness runs
every trial in a fresh process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gfc.geometry import Array
from gfc.sim.arm import Q_HIGH, Q_LOW, Q_MARGIN
from gfc.sim.planning import PlanningScene, Query

EDGE_STEP = 0.003  # rad
#: the planner's first pass checks edges this finely (rad); its path is then checked at EDGE_STEP
COARSE_EDGE_STEP = 0.02
#: transit clearance: away from its endpoints a path keeps this distance (m) from obstacles, so
#: that tracking errors under load do not touch what the plan avoided
CLEARANCE = 0.01
#: within this joint distance (rad) of the start or goal, plain non-penetration suffices
NEAR_ENDPOINT = 0.25
#: s: the nominal cost of one of the planner's collision checks, which turns a time limit into
#: a budget: `bench/bench_sim.py` measured 300 µs per check (OMPL's time included) over 30
#: queries between random configurations in a Hammer Nail scene, on this 2-core machine idle
CHECK_SECONDS = 3e-4
#: the wall-clock safety net, as a multiple of a budget's nominal time
WALL_FACTOR = 10.0


def _ompl():  # imported lazily: the bindings are heavy and print at interpreter exit
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_ERROR)
    return ob, og, ou


@dataclass
class PlanStats:
    calls: int = 0
    solved: int = 0
    seconds: float = 0.0
    checks: int = 0          # the planners' and simplifiers' collision checks


STATS = PlanStats()


@dataclass
class PlanResult:
    path: list[Array] | None
    reason: str = ""
    seconds: float = 0.0


def edge_free(ps: PlanningScene, arm: str, q0: Array, q1: Array, query: Query,
              step: float = EDGE_STEP) -> bool:
    """Check the straight joint-space edge q0 -> q1 at the planner's resolution."""
    n = max(1, int(np.ceil(np.linalg.norm(q1 - q0) / step)))
    for t in np.linspace(0.0, 1.0, n + 1)[1:]:
        if not ps.free({arm: q0 + t * (q1 - q0)}, query):
            return False
    return True


def _edge_ok(ok, q0: Array, q1: Array, step: float = EDGE_STEP) -> bool:  # noqa: ANN001
    n = max(1, int(np.ceil(np.linalg.norm(q1 - q0) / step)))
    return all(ok(q0 + t * (q1 - q0)) for t in np.linspace(0.0, 1.0, n + 1)[1:])


def plan_joint_path(ps: PlanningScene, arm: str, q_start: Array, q_goal: Array, query: Query,
                    timeout: float = 3.0, seed: int = 0, simplify: float = 0.3) -> PlanResult:
    """A collision-free joint path from q_start to q_goal (both included), or a reason.
    ``timeout`` and ``simplify`` are nominal seconds, spent as collision-check budgets."""
    t0 = time.perf_counter()
    STATS.calls += 1
    try:
        q_start = np.asarray(q_start, dtype=float)
        q_goal = np.asarray(q_goal, dtype=float)
        if not ps.free({arm: q_start}, query):
            return PlanResult(None, "start configuration in collision")
        if not ps.free({arm: q_goal}, query):
            return PlanResult(None, "goal configuration in collision")
        wide = Query(query.arms, query.carry, query.allow, max(query.margin, CLEARANCE))

        def ok(q: Array) -> bool:
            if min(np.linalg.norm(q - q_start), np.linalg.norm(q - q_goal)) < NEAR_ENDPOINT:
                return ps.free({arm: q}, query)
            return ps.free({arm: q}, wide)

        if _edge_ok(ok, q_start, q_goal):
            STATS.solved += 1
            return PlanResult([q_start, q_goal])
        ob, og, ou = _ompl()
        # only a process's first seeding takes effect (OMPL logs later ones as errors, silenced
        # here): it fixes the seed sequence that every planner of the process draws from
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
        ou.RNG.setSeed(int(seed) + 1)
        ou.setLogLevel(ou.LogLevel.LOG_ERROR)
        checks = [0]
        space = ob.RealVectorStateSpace(7)
        bounds = ob.RealVectorBounds(7)
        for i in range(7):
            bounds.setLow(i, float(min(Q_LOW[i] + Q_MARGIN, q_start[i], q_goal[i])))
            bounds.setHigh(i, float(max(Q_HIGH[i] - Q_MARGIN, q_start[i], q_goal[i])))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)

        def valid(s: object) -> bool:
            checks[0] += 1
            STATS.checks += 1
            return ok(np.array([s[i] for i in range(7)]))  # type: ignore[index]

        def stop_after(n: int) -> object:
            """Terminate after ``n`` more collision checks (or WALL_FACTOR times their
            nominal time)."""
            until, wall = checks[0] + n, time.perf_counter() + WALL_FACTOR * n * CHECK_SECONDS
            return ob.PlannerTerminationCondition(
                lambda: checks[0] >= until or time.perf_counter() > wall)

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        start, goal = space.allocState(), space.allocState()
        for i in range(7):
            start[i] = float(q_start[i])
            goal[i] = float(q_goal[i])
        ss.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        planner.setRange(0.6)
        ss.setPlanner(planner)
        # coarse edges first, then every edge of the result at EDGE_STEP; a coarse path that
        # fails the fine check is planned again at EDGE_STEP with the budget left
        budget = int(timeout / CHECK_SECONDS)
        for step in (COARSE_EDGE_STEP, EDGE_STEP):
            left = budget - checks[0]
            if left <= 0:
                break
            si.setStateValidityCheckingResolution(step / space.getMaximumExtent())
            ss.clear()
            solved = ss.solve(stop_after(left))
            if not solved or not ss.haveExactSolutionPath():
                break
            if simplify > 0:
                ss.getPathSimplifier().simplify(ss.getSolutionPath(),
                                                stop_after(int(simplify / CHECK_SECONDS)))
            p = ss.getSolutionPath()
            path = [np.array([p.getState(k)[i] for i in range(7)])
                    for k in range(p.getStateCount())]
            path[0], path[-1] = q_start, q_goal
            if step == EDGE_STEP or all(_edge_ok(ok, a, b) for a, b in
                                        zip(path[:-1], path[1:], strict=True)):
                STATS.solved += 1
                return PlanResult(path)
        return PlanResult(None, f"no collision-free path found in {budget} collision checks "
                                f"(nominally {timeout:.1f} s)")
    finally:
        STATS.seconds += time.perf_counter() - t0


def densify(path: list[Array], max_step: Array) -> list[Array]:
    """Resample a joint path so that no joint moves more than max_step between samples."""
    out = [np.asarray(path[0], dtype=float)]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, int(np.ceil(np.max(np.abs(b - a) / max_step))))
        for t in np.linspace(0, 1, n + 1)[1:]:
            out.append(a + t * (b - a))
    return out
