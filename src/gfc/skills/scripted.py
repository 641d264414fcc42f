"""Hand-written parameters and scripted sequences: proof that the world and skills can do the
paper's tasks at all (not a planner). Used by the end-to-end tests and bench/bench_sim.py."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim import predicates as pr
from gfc.sim.objects import KINDS
from gfc.sim.world import World
from gfc.skills.base import SkillOutcome
from gfc.skills.move import Move
from gfc.skills.pick import Pick, top_grasp
from gfc.skills.place import Place
from gfc.skills.regrasp import ReGrasp

#: hammer grasps (O is the COM, near the head): close to the head, and at the tail
HAMMER_NEAR_HEAD = top_grasp(0.0, 0.0, x=-0.05)
HAMMER_TAIL = top_grasp(0.0, 0.0, x=-0.17)
#: hand-over pose of the hammer: above the middle strip, handle pointing to the right arm
HANDOVER_X_WO = gm.make((0.45, 0.10, 0.25), gm.rot_z(np.pi / 2))


def pot_handle_grasp(side: str) -> Array:
    p = KINDS["pot"].point_O(f"handle{side}y")
    return top_grasp(float(p[2]), np.pi / 2, x=float(p[0]), y=float(p[1]))


def _run(steps: list[Callable[[], SkillOutcome]]) -> list[SkillOutcome]:
    out: list[SkillOutcome] = []
    for step in steps:
        o = step()
        out.append(o)
        if not o.ok:
            break
    return out


def hammer_place(world: World) -> list[SkillOutcome]:
    """Pick (left, near the head) -> Move to the hand-over -> ReGrasp (right, tail) -> Place
    into the box."""
    X_BE = gm.inverse(world.X_WB["left"]) @ HANDOVER_X_WO @ HAMMER_NEAR_HEAD
    return _run([
        lambda: Pick.execute(world, "left", "hammer", HAMMER_NEAR_HEAD),
        lambda: Move.execute(world, "left", X_BE),
        lambda: ReGrasp.execute(world, "right", "hammer", HAMMER_TAIL),
        lambda: Place.execute(world, "right", "hammer", "box", gm.make((0.079, 0.0, 0.02))),
    ])


def hammer_place_done(world: World) -> bool:
    return pr.in_box_w(world, "hammer", "box") and not world.holder_of("hammer")


def pot_reorient(world: World) -> list[SkillOutcome]:
    """Pick ∥ Pick (both handles) -> Move ∥ Move to the target yaw, 5 cm higher."""
    outs = _run([lambda: Pick.execute_parallel(  # type: ignore[attr-defined]
        world, {"left": ("pot", pot_handle_grasp("+")), "right": ("pot", pot_handle_grasp("-"))})])
    if not outs[-1].ok:
        return outs
    X_WO = world.object_pose("pot")
    X_goal = gm.make(gm.position(X_WO) + np.array([0, 0, 0.05]),
                     gm.rot_z(world.scene.info["target_yaw"]))
    targets = {a: gm.inverse(world.X_WB[a]) @ X_goal @ gm.inverse(world.held[a].X_EO)  # type: ignore
               for a in ("left", "right")}
    return outs + _run([lambda: Move.execute_parallel(world, targets)])


def pot_reorient_done(world: World) -> bool:
    info = world.scene.info
    return pr.pot_yaw_w(world, "pot", info["target_yaw"], info["yaw_tolerance"]) and all(
        pr.held_by_w(world, "pot", a) for a in ("left", "right"))
