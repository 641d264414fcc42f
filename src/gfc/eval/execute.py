"""Executing a sampled plan open-loop in the simulator, step by step (DESIGN.md §6, §7).

Each skill call reads its parameters from the plan's action node (mapped into the frame its
executor expects) and returns a typed outcome; the run stops at the first failure. Parallel
calls of one step run as one parallel skill where the skills support it (two Picks, two Moves),
otherwise one after the other, as in the paper's serialised tables.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.world import World
from gfc.skills.base import SkillOutcome, Status
from gfc.tasks.compile import ACTION_FRAME, CompiledTask, StepBinding
from gfc.tasks.spec import InBoxSpec, PouredSpec, StruckSpec, YawSpec


@dataclass
class StepRecord:
    step: int
    skills: list[str]                  # e.g. ["move(left, nail)", "move(right, hammer)"]
    status: str                        # success | type1 | type2 | type3
    reason: str = ""
    seconds: float = 0.0


@dataclass
class Execution:
    steps: list[StepRecord] = field(default_factory=list)
    goal_reached: bool = False
    goal_reason: str = ""

    @property
    def success(self) -> bool:
        return self.goal_reached and all(s.status == "success" for s in self.steps)

    @property
    def failed_step(self) -> int | None:
        for s in self.steps:
            if s.status != "success":
                return s.step
        return None


def params_of(b: StepBinding, action: np.ndarray, world: World) -> Any:
    """The executor's parameters from a sampled action vector."""
    c = b.call
    if c.skill in ("push", "pull"):
        return np.asarray(action, dtype=float)
    X = gm.vec9_to_pose(np.asarray(action, dtype=float))
    if ACTION_FRAME[c.skill] == "world":            # Move: stored in W, executed in B
        return gm.inverse(world.X_WB[c.arm]) @ X
    return X


def _execute_call(world: World, b: StepBinding, sample: dict[str, np.ndarray]) -> SkillOutcome:
    from gfc.skills.move import Move
    from gfc.skills.pick import Pick
    from gfc.skills.place import Place
    from gfc.skills.pour import Pour
    from gfc.skills.push_pull import Pull, Push
    from gfc.skills.regrasp import ReGrasp
    from gfc.skills.strike import Strike

    c, c_args = b.call, b.call.args
    p = params_of(b, sample[b.action], world) if b.action else None
    if c.skill == "pick":
        return Pick.execute(world, c.arm, c_args["obj"], p)
    if c.skill == "place":
        return Place.execute(world, c.arm, c_args["obj"], c_args["target"], p)
    if c.skill == "move":
        return Move.execute(world, c.arm, p)
    if c.skill == "regrasp":
        return ReGrasp.execute(world, c.arm, c_args["obj"], p)
    if c.skill == "push":
        return Push.execute(world, c.arm, c_args["tool"], c_args["obj"], p)
    if c.skill == "pull":
        return Pull.execute(world, c.arm, c_args["tool"], c_args["obj"], p)
    if c.skill == "strike":
        return Strike.execute(world, c.arm, c_args["tool"], c_args["obj"], c_args["target"])
    if c.skill == "pour":
        return Pour.execute(world, c.arm, c_args["obj"], c_args["target"])
    raise AssertionError(f"no executor for {c.skill}")  # the spec parser rejects these


def _node_pose(compiled: CompiledTask, sample: dict[str, np.ndarray], name: str) -> np.ndarray:
    """X_W of a pose node: its sampled value, or its observed one."""
    v = sample[name] if name in sample else compiled.graph.nodes[name].observed
    return gm.vec9_to_pose(np.asarray(v, dtype=float))


def _carry_goal(compiled: CompiledTask, bs: list[StepBinding], sample: dict[str, np.ndarray],
                world: World) -> np.ndarray | None:
    """The object pose a two-arm carry of one object is planned to reach, or None.

    Each arm's target with the grasp the plan gave it (its pre-move gripper and object nodes)
    implies an object pose; the two must agree (the plan's rigid-carry factor). The executor
    then carries the object there keeping the grasps it actually has, which may have shifted
    in the hands since the plan was made.
    """
    from gfc.skills.base import fail1
    from gfc.skills.move import RIGID_POS_TOL, RIGID_ROT_TOL

    goals = []
    for b in bs:
        if "pre_obj" not in b.nodes or "pre_ee" not in b.nodes:
            return None
        X_EO_plan = gm.inverse(_node_pose(compiled, sample, b.nodes["pre_ee"])) \
            @ _node_pose(compiled, sample, b.nodes["pre_obj"])
        X_WE = world.X_WB[b.call.arm] @ params_of(b, sample[b.action], world)
        goals.append(X_WE @ X_EO_plan)
    dp, dr = gm.pose_distance(goals[0], goals[1])
    if dp > RIGID_POS_TOL or dr > RIGID_ROT_TOL:
        raise fail1(f"the two move targets break the planned grasp transform "
                    f"({dp * 100:.1f} cm, {dr:.2f} rad)")
    return goals[0]


def _execute_step(world: World, bs: list[StepBinding], sample: dict[str, np.ndarray],
                  compiled: CompiledTask | None = None) -> SkillOutcome:
    from gfc.skills.move import Move
    from gfc.skills.pick import execute_parallel as pick_parallel

    skills = {b.call.skill for b in bs}
    if len(bs) == 2 and skills == {"pick"}:
        return pick_parallel(world, {b.call.arm: (b.call.args["obj"],
                                                  params_of(b, sample[b.action], world))
                                     for b in bs})
    if len(bs) == 2 and skills == {"move"}:
        targets = {b.call.arm: params_of(b, sample[b.action], world) for b in bs}
        held = {world.held[b.call.arm].obj if world.held[b.call.arm] else None for b in bs}
        if compiled is not None and len(held) == 1 and None not in held:
            from gfc.skills.base import Failure

            try:
                goal = _carry_goal(compiled, bs, sample, world)
            except Failure as f:
                return SkillOutcome("move", f.status, f.reason)
            if goal is not None:
                return Move.execute_parallel(world, targets, X_WO_goal=goal)
        return Move.execute_parallel(world, targets)
    out = None
    for b in bs:
        out = _execute_call(world, b, sample)
        if not out.ok:
            return out
    assert out is not None
    return out


def goal_reached(world: World, compiled: CompiledTask) -> tuple[bool, str]:
    """The task's goal, judged in the simulated world (never from the plan's predictions)."""
    for g in compiled.task.goal:
        if isinstance(g, InBoxSpec):
            if not pr.in_box_w(world, g.object, g.box) or world.holder_of(g.object):
                return False, f"{g.object} is not resting in {g.box}"
        elif isinstance(g, StruckSpec):
            if not pr.struck_w(world, g.nail):
                return False, f"{g.nail} was not struck"
        elif isinstance(g, PouredSpec):
            if not pr.poured_w(world, g.source, g.target):
                return False, f"{g.source} was not poured into {g.target}"
        elif isinstance(g, YawSpec):
            info = compiled.scene.info
            target = info["target_yaw"] if g.angle == "scene" else float(g.angle)
            tol = float(info.get("yaw_tolerance", np.deg2rad(5)))
            if not pr.pot_yaw_w(world, g.object, target, tol):
                return False, f"{g.object} yaw is not within {np.rad2deg(tol):.0f} deg of target"
    return True, ""


def execute_plan(compiled: CompiledTask, sample: dict[str, np.ndarray], *, seed: int = 0,
                 on_step: Callable[[int, World], None] | None = None) -> Execution:
    """Run one candidate (``sample``: node -> (dim,) values) in a fresh world of its scene.
    ``on_step(k, world)`` is called before the first step (k = 0) and after each step."""
    ex = Execution()
    with World(compiled.scene, seed=seed) as world:
        if on_step is not None:
            on_step(0, world)
        for k, bs in enumerate(compiled.bindings, start=1):
            out = _execute_step(world, bs, sample, compiled)
            ex.steps.append(StepRecord(k, [str(b.call) for b in bs], out.status.value,
                                       out.reason, out.seconds))
            if on_step is not None:
                on_step(k, world)
            if out.status is not Status.SUCCESS:
                return ex
        ex.goal_reached, ex.goal_reason = goal_reached(world, compiled)
    return ex
