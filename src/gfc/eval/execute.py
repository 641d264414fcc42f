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


def _execute_call(world: World, b: StepBinding, sample: dict[str, np.ndarray],
                  compiled: CompiledTask | None = None) -> SkillOutcome:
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
        return Pick.execute(world, c.arm, c_args["obj"], p, symmetric=True)
    if c.skill == "place":
        return Place.execute(world, c.arm, c_args["obj"], c_args["target"], p)
    if c.skill == "move":
        # aimed so that the held object arrives where the plan has it (hand_target)
        grasps = _planned_grasps(compiled, [b], sample) if compiled is not None else None
        return Move.execute(world, c.arm, p, None if grasps is None else grasps[c.arm])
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


def _planned_grasps(compiled: CompiledTask, bs: list[StepBinding],
                    sample: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """X_EO per arm as the plan has it before a two-arm move (its pre-move gripper and object
    nodes), or None if a move does not read both."""
    out = {}
    for b in bs:
        if "pre_obj" not in b.nodes or "pre_ee" not in b.nodes:
            return None
        out[b.call.arm] = gm.inverse(compiled.node_pose(b.nodes["pre_ee"], sample)) \
            @ compiled.node_pose(b.nodes["pre_obj"], sample)
    return out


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
        # a carry reads its targets with the grasps the plan assumed, not the measured ones;
        # two objects: each hand aimed so that its object arrives where the plan has it
        grasps = _planned_grasps(compiled, bs, sample) if compiled is not None else None
        return Move.execute_parallel(world, {b.call.arm: params_of(b, sample[b.action], world)
                                             for b in bs}, X_EO=grasps)
    out = None
    for b in bs:
        out = _execute_call(world, b, sample, compiled)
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
                 on_step: Callable[[int, World], None] | None = None,
                 hold: str = "friction") -> Execution:
    """Run one candidate (``sample``: node -> (dim,) values) in a fresh world of its scene,
    whose grasps hold by ``hold`` (gfc.sim.world.HOLDS).
    ``on_step(k, world)`` is called before the first step (k = 0) and after each step."""
    ex = Execution()
    with World(compiled.scene, seed=seed, hold=hold) as world:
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
