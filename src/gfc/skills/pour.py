"""Pour: tilt the held mug over the other one (S5.8). No learned parameters.

Pre-condition (its spatial factor): the source's opening 3–20 cm above the target's opening and
within 10 cm of its axis, the target upright (gfc.sim.predicates.pour_aligned). Effect: a
deterministic tilt of 120°, 135° or 150° about a horizontal axis through the source's opening,
in a direction (of 16) that leaves its lip — the rim's lowest point, 2.3–3.9 cm behind the
opening's centre at these tilts — over the target's opening, nearest first: each as a
collision-checked straight-line motion (unchecked, the tilted mug struck the other hand and
turned in the fingers), then as a planned collision-free motion. Success (``poured``): the
source ends tilted past horizontal with its lip above the target's opening.
"""

from __future__ import annotations

import numpy as np

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.world import World
from gfc.skills.base import (
    Failure,
    ParamSpace,
    Skill,
    SkillOutcome,
    SkillSpec,
    fail1,
    fail3,
    run_guarded,
)
from gfc.skills.motion import check_holding, solve_target, transit

#: the tilts tried, past horizontal (which ``poured`` requires). Tilted by θ, the lip lies
#: r·|cos θ| behind the opening's centre (r: the rim's radius), so a steeper tilt reaches
#: further: with the opening 7-8.6 cm beside the target's axis (the plan's 6.5 cm, and the
#: drift of the carry), no 120° tilt left the lip over the target (Pour Cup: 14 such pours
#: failed again in replay at three speeds, and 4 of them passed with these tilts)
TILTS = tuple(np.deg2rad(a) for a in (120.0, 135.0, 150.0))
TILT_SPEED = 0.4  # the fraction of the joint speed limits the tilt moves at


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
            X_pivot = gm.make(a)
            X_WE0 = world.ee_pose(arm)
            # tilts about horizontal axes through the opening (each a rigid motion T of the
            # held mug and gripper), those that leave the lip (the rim's lowest point) over
            # the target's opening first, nearest first, whatever their angle
            tilts = []
            for angle in TILTS:
                for t in np.linspace(0, np.pi, 8, endpoint=False):
                    for sign in (1.0, -1.0):
                        R = _axis_angle(np.array([np.cos(t), np.sin(t), 0.0]), sign * angle)
                        T = X_pivot @ gm.make(R=R) @ gm.inverse(X_pivot)
                        miss = float(np.linalg.norm(pr.lip_point(ks, T @ X_s)[:2] - b[:2]))
                        tilts.append((miss, T @ X_WE0))
            tilts.sort(key=lambda m: m[0])
            goals = [X for miss, X in tilts if miss < pr.MUG_RADIUS] or [tilts[0][1]]
            world.sync_planning()
            path = None
            query = world.query((arm,))   # the held mug too: it must not sweep the other hand
            for X_goal in goals:
                path, _ = world.cartesian_path(arm, X_goal, query, step=0.01)
                if path is not None:
                    break
            if path is not None:
                world.execute_path({arm: path}, settle_steps=60, speed=TILT_SPEED)
            else:  # no straight tilt: reach a tilted pose by a planned collision-free motion
                q, why = None, None
                for X_goal in goals:
                    try:
                        q = solve_target(world, arm, X_goal, query, "tilted pour")
                        break
                    except Failure as exc:
                        why = why or exc
                if q is None:
                    assert why is not None
                    raise why
                transit(world, arm, q, query, "tilted pour")
            check_holding(world, arm)
            if not pr.poured(ks, world.object_pose(src), kd, world.object_pose(dst)):
                raise fail3("after the tilt the source's lip is not above the target")
            world.events.append({"event": "poured", "src": src, "dst": dst})
            return ""

        return run_guarded("pour", world, body)
