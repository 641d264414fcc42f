"""Push and Pull: move an object across the table with the held hook (S5.5, S5.6).

Parameters (x, y, r, θ), in the acting arm's base frame B: the hook's frame is put at (x, y)
on the table with yaw θ, then moved by r along the radial direction from B's origin through
(x, y) — outward for Push, inward for Pull — and lifted away. Success: the object moved at
least a third of r in that direction and still rests on the table, and the hook stayed in hand.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim import predicates as pr
from gfc.sim.planning import Query, allow
from gfc.sim.world import World
from gfc.skills.base import (
    ParamSpace,
    Skill,
    SkillOutcome,
    SkillSpec,
    fail1,
    fail3,
    run_guarded,
)
from gfc.skills.motion import check_holding, raised, solve_target, straight, transit

HOVER = 0.08
CLEARANCE = 0.004  # hook bottom above the table while sliding (m)


def hook_down_pose(world: World, arm: str, tool: str, params: Array) -> Array:
    """X_WO of the held tool set down at the parameters (x, y, r, θ): at (x, y) in the arm's
    base frame, its yaw θ, its in-hand roll and pitch kept, CLEARANCE above the table."""
    x, y, _, theta = (float(v) for v in np.asarray(params, dtype=float).reshape(4))
    X_WO_now = world.object_pose(tool)
    R_flat = gm.rot_z(theta - gm.yaw_of(X_WO_now)) @ X_WO_now[:3, :3]
    X_WO = world.X_WB[arm] @ gm.make((x, y, 0.0), R_flat)
    lo, _ = pr.world_aabb(world.kinds[tool], X_WO)
    X_WO[2, 3] += -lo[2] + CLEARANCE
    return X_WO


class _HookSkill(Skill):
    direction: ClassVar[float] = 1.0

    @classmethod
    def execute(cls, world: World, arm: str, tool: str, obj: str, params: Array) -> SkillOutcome:
        name = cls.spec.name

        def body() -> str:
            x, y, r, _ = (float(v) for v in np.asarray(params, dtype=float).reshape(4))
            h = world.held[arm]
            if h is None or h.obj != tool:
                raise fail1(f"{arm} arm does not hold the {tool}")
            if not 0.0 < r <= 0.4 or np.hypot(x, y) < 0.1:
                raise fail1(f"{name} parameters out of range (r={r:.2f})")
            X_WE = hook_down_pose(world, arm, tool, params) @ gm.inverse(h.X_EO)
            u = np.array([x, y, 0.0]) / np.hypot(x, y)
            u_W = world.X_WB[arm][:3, :3] @ u * cls.direction
            X_WE_end = gm.make((r * u_W).tolist()) @ X_WE
            query = world.query((arm,))
            q_down = solve_target(world, arm, X_WE, world.query((arm,), ((tool, "table"),)),
                                  "hook")
            q_hover = solve_target(world, arm, raised(X_WE, HOVER), query, "hook hover",
                                   q_seed=q_down)
            if world.ik(arm, X_WE_end, None, q_seed=q_down) is None:
                raise fail1(f"no IK for the end of the {name}")
            X_obj0 = world.object_pose(obj)
            transit(world, arm, q_hover, query, "hook hover")
            straight(world, arm, X_WE, Query((arm,), query.carry, allow((tool, "table")), 0.0),
                     "hook descent")
            straight(world, arm, X_WE_end, None, name)
            check_holding(world, arm)
            straight(world, arm, raised(world.ee_pose(arm), HOVER), None, "hook lift")
            world.settle_until_still(240)
            check_holding(world, arm)
            shift = gm.position(world.object_pose(obj)) - gm.position(X_obj0)
            along = float(shift @ u_W)
            if along < max(0.01, r / 3):
                raise fail1(f"the hook moved {obj} only {along * 100:.1f} cm along the "
                            f"{name} direction")
            if not pr.on_table_w(world, obj):
                raise fail3(f"{obj} left the table")
            return ""

        return run_guarded(name, world, body)

    @staticmethod
    def propose(rng: np.random.Generator) -> Array:
        return np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.4, 0.4), rng.uniform(0.05, 0.25),
                         rng.uniform(-np.pi, np.pi)])


_HOOK_PARAMS = ParamSpace("vector", "arm_base", 4, (0.1, -0.8, 0.0, -np.pi),
                          (0.85, 0.8, 0.4, np.pi), ("x", "y", "r", "theta"),
                          "hook at (x, y) with yaw theta in B, moved r radially")


class Push(_HookSkill):
    direction = 1.0
    spec = SkillSpec("push", ("tool", "obj"), _HOOK_PARAMS, ("tool", "obj", "ee"),
                     ("tool", "obj", "ee"), description="push an object away with the hook")


class Pull(_HookSkill):
    direction = -1.0
    spec = SkillSpec("pull", ("tool", "obj"), _HOOK_PARAMS, ("tool", "obj", "ee"),
                     ("tool", "obj", "ee"), description="pull an object closer with the hook")
