"""Pour: tilt the held mug over the other one (S5.8). No learned parameters.

Pre-condition (its spatial factor): the source's opening 3–20 cm above the target's opening and
within 10 cm of its axis, the target upright (gfc.sim.predicates.pour_aligned). Effect: a
deterministic tilt of 120° about the horizontal axis through the source's opening, turning its
lip toward the target (straight above it: sideways, about the horizontal line from the
gripper to the mug's axis). Success (``poured``): the source ends tilted past horizontal with
its lip above the target's opening. Where no straight-line tilt exists (joint limits), the tilted
pose is reached by a planned collision-free motion instead.
"""

from __future__ import annotations

import numpy as np

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.world import World
from gfc.skills.base import ParamSpace, Skill, SkillOutcome, SkillSpec, fail1, fail3, run_guarded
from gfc.skills.motion import check_holding, solve_target, transit

TILT = np.deg2rad(120.0)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


class Pour(Skill):
    spec = SkillSpec(
        name="pour",
        args=("obj", "target"),
        params=ParamSpace("none", "", 0, description="deterministic tilt, no parameters"),
        pre=("obj", "target", "ee"),
        effect=("obj",),
        learned=False,
        description="pour the held mug into the other mug",
    )

    @staticmethod
    def execute(world: World, arm: str, src: str, dst: str) -> SkillOutcome:
        def body() -> str:
            h = world.held[arm]
            if h is None or h.obj != src:
                raise fail1(f"{arm} arm does not hold {src}")
            X_s, X_d = world.object_pose(src), world.object_pose(dst)
            ks, kd = world.kinds[src], world.kinds[dst]
            if not pr.pour_aligned(ks, X_s, kd, X_d):
                raise fail1("pour pre-condition: the source's opening is not above the target's")
            a = pr.feature_point(ks, "opening", X_s)
            b = pr.feature_point(kd, "opening", X_d)
            d = b[:2] - a[:2]
            if np.linalg.norm(d) > 0.02:  # tip toward the target
                d = d / np.linalg.norm(d)
                axis = np.array([-d[1], d[0], 0.0])  # rotating about it turns +z toward d
            else:  # straight above: tip sideways, about the line from the gripper to the axis
                g = a[:2] - world.ee_pose(arm)[:2, 3]
                g = g / np.linalg.norm(g) if np.linalg.norm(g) > 1e-3 else np.array([1.0, 0])
                axis = np.array([g[0], g[1], 0.0])
            X_pivot = gm.make(a)
            X_WE0 = world.ee_pose(arm)
            world.sync_planning()
            path, reason = None, ""
            for sign in ((1.0, -1.0) if np.linalg.norm(b[:2] - a[:2]) <= 0.02 else (1.0,)):
                R = _axis_angle(axis, sign * TILT)
                X_goal = X_pivot @ gm.make(R=R) @ gm.inverse(X_pivot) @ X_WE0
                path, reason = world.cartesian_path(arm, X_goal, None, step=0.01)
                if path is not None:
                    break
            if path is not None:
                world.execute_path({arm: path}, settle_steps=60, speed=0.4)
            else:  # no straight tilt: reach the tilted pose by a planned collision-free motion
                R = _axis_angle(axis, TILT)
                X_goal = X_pivot @ gm.make(R=R) @ gm.inverse(X_pivot) @ X_WE0
                q = solve_target(world, arm, X_goal, world.query((arm,)), "tilted pour")
                transit(world, arm, q, world.query((arm,)), "tilted pour")
            check_holding(world, arm)
            if not pr.poured(ks, world.object_pose(src), kd, world.object_pose(dst)):
                raise fail3("after the tilt the source's lip is not above the target")
            world.events.append({"event": "poured", "src": src, "dst": dst})
            return ""

        return run_guarded("pour", world, body)
