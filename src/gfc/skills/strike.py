"""Strike: hit the nail with the hammer head (S5.7). No learned parameters.

Pre-condition (its spatial factor): the hammer's striking face points down, directly above the
nail's top (gfc.sim.predicates.head_aligned), and the nail stands over the brick. The effect is
a deterministic motion: the hammer is driven straight down, fast, to 1 cm below the nail top.
Success (the ``struck`` predicate) needs the hammer to touch the nail during the strike. The
arm holding the nail then lets it go (part of the designed effect, S5: the nail is driven), so
the extended tasks can hand the hammer back to that arm.
"""

from __future__ import annotations

from gfc import geometry as gm
from gfc.sim import predicates as pr
from gfc.sim.world import World
from gfc.skills.base import ParamSpace, Skill, SkillOutcome, SkillSpec, fail1, fail3, run_guarded
from gfc.skills.motion import (
    STANDOFF_FRACTIONS,
    backed_off,
    check_holding,
    open_gripper,
    straight_first,
)

OVERSHOOT = 0.01
RELEASE_RETREAT = 0.08  # m the nail-holding gripper backs off after the strike


class Strike(Skill):
    spec = SkillSpec(
        name="strike",
        args=("tool", "obj", "target"),
        params=ParamSpace("none", "", 0, description="deterministic strike, no parameters"),
        pre=("tool", "obj", "target", "ee"),
        effect=("obj",),
        learned=False,
        description="strike the nail with the hammer head, the nail over the brick",
    )

    @staticmethod
    def execute(world: World, arm: str, hammer: str = "hammer", nail: str = "nail",
                brick: str = "brick") -> SkillOutcome:
        def body() -> str:
            h = world.held[arm]
            if h is None or h.obj != hammer:
                raise fail1(f"{arm} arm does not hold the {hammer}")
            X_h, X_n = world.object_pose(hammer), world.object_pose(nail)
            ok, why = pr.head_aligned(X_h, X_n)
            if not ok:
                raise fail1(f"strike pre-condition: {why}")
            if not pr.nail_over_brick(X_n, world.object_pose(brick)):
                raise fail1("strike pre-condition: the nail is not standing over the brick")
            face = pr.feature_point("hammer", "face", X_h)
            top = pr.feature_point("nail", "top", X_n)
            drop = float(face[2] - top[2]) + OVERSHOOT
            X_goal = gm.make((0.0, 0.0, -drop)) @ world.ee_pose(arm)
            world.sync_planning()
            path, reason = world.cartesian_path(arm, X_goal, None, step=0.005)
            if path is None:
                raise fail1(f"strike motion: {reason}")
            # besides the hit, what the striking arm and the hammer meet on the way down (the
            # descent is not collision-checked), named in the failure of a miss
            holders = tuple(world.holder_of(nail))
            watch = ((hammer, nail), *((x, y) for x in (arm, hammer)
                                       for y in ("table", brick, *holders)))
            touched = world.execute_path({arm: path}, settle_steps=60, speed=0.9, watch=watch)
            if (hammer, nail) not in touched:
                met = "; ".join(f"{x} met {y}" for x, y in watch[1:] if (x, y) in touched)
                raise fail3("the hammer head did not hit the nail" + (f" ({met})" if met else ""))
            check_holding(world, arm)
            world.events.append({"event": "struck", "hammer": hammer, "nail": nail,
                                 "brick": brick})
            # the deterministic effect: the nail, now driven, is let go by the arm holding it
            for other in world.holder_of(nail):
                open_gripper(world, other)
                world.drop(other)
                X_WE = world.ee_pose(other)
                straight_first(world, other, [backed_off(X_WE, RELEASE_RETREAT * f)
                                              for f in STANDOFF_FRACTIONS], None,
                               "release the struck nail")
            world.settle(60)
            return ""

        return run_guarded("strike", world, body)
