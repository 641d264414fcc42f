"""What every skill declares, and the typed result of executing one.

A skill module defines one :class:`Skill` subclass whose class attribute ``spec`` (a
:class:`SkillSpec`) is the single place that states its name, its parameter space (dimension,
frame, ranges), and its pre-condition and effect nodes. ``execute(world, ...)`` returns a
:class:`SkillOutcome`; it never raises. Failure types follow the paper (S8, S11, DESIGN.md §6):

* ``type1`` — the parameters are infeasible: no IK for the target, the target pose itself in
  collision, or a pre-condition of the skill violated.
* ``type2`` — IK exists and the target is collision-free, but no collision-free motion reaches it
  (the planner or a straight-line approach is blocked), or every IK solution collides.
* ``type3`` — the simulation failed during execution: a grasp that does not hold, an object that
  falls or slips, a physics blow-up, the step budget, any exception inside the simulator.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np
import pybullet as pb

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.world import SimulationFailure, World


class Status(StrEnum):
    SUCCESS = "success"
    TYPE1 = "type1"
    TYPE2 = "type2"
    TYPE3 = "type3"


@dataclass
class SkillOutcome:
    skill: str
    status: Status
    reason: str = ""
    #: resulting poses: ``X_WO`` per object and ``X_WE`` per arm, world frame
    object_poses: dict[str, Array] = field(default_factory=dict)
    ee_poses: dict[str, Array] = field(default_factory=dict)
    seconds: float = 0.0
    sim_steps: int = 0

    @property
    def ok(self) -> bool:
        return self.status is Status.SUCCESS

    def __str__(self) -> str:
        tail = f": {self.reason}" if self.reason else ""
        return f"{self.skill} -> {self.status.value}{tail}"


class Failure(Exception):
    """Raised inside executors to end with a typed failure (caught by :func:`run_guarded`)."""

    def __init__(self, status: Status, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


def fail1(reason: str) -> Failure:
    return Failure(Status.TYPE1, reason)


def fail2(reason: str) -> Failure:
    return Failure(Status.TYPE2, reason)


def fail3(reason: str) -> Failure:
    return Failure(Status.TYPE3, reason)


@dataclass(frozen=True)
class ParamSpace:
    """A skill's parameter space.

    kind ``pose``: a 6-DoF pose X_F? in ``frame`` (``object``: the manipulated object's frame O;
    ``target``: the place target's support frame; ``arm_base``: the acting arm's base B),
    represented for the planner as a 9-vector (gfc.geometry.pose_to_vec9) with positions within
    ``low``/``high`` (m, in that frame). kind ``vector``: a plain vector with per-coordinate
    ranges. ``dim`` is the planner-side dimension (9 for poses, 0 for no parameters).
    """

    kind: str  # "pose" | "vector" | "none"
    frame: str
    dim: int
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    names: tuple[str, ...] = ()
    description: str = ""

    def to_vector(self, params: Any) -> Array:
        if self.kind == "pose":
            return gm.pose_to_vec9(params)
        if self.kind == "none":
            return np.zeros(0)
        return np.asarray(params, dtype=float).reshape(self.dim)

    def from_vector(self, v: Array) -> Any:
        if self.kind == "pose":
            return gm.vec9_to_pose(v)
        if self.kind == "none":
            return None
        return np.asarray(v, dtype=float).reshape(self.dim)


@dataclass(frozen=True)
class SkillSpec:
    """The one declaration of a skill.

    ``args`` names what ``execute`` is told (after ``world`` and ``arm``): e.g. ("obj",) or
    ("obj", "target"). ``pre`` / ``effect`` list the nodes the skill reads / changes, by role:
    ``obj`` (the manipulated object's pose X_WO), ``ee`` (the acting gripper's pose),
    ``other_ee`` (the other arm's gripper), ``tool``/``target`` (a second object's pose).
    """

    name: str
    args: tuple[str, ...]
    params: ParamSpace
    pre: tuple[str, ...]
    effect: tuple[str, ...]
    learned: bool = True
    description: str = ""
    #: the pre / effect roles the learned model covers, where they differ from ``pre`` /
    #: ``effect`` (None: the same). ReGrasp's model sees the object and the giving gripper and
    #: predicts the receiving gripper: ("obj", "other_ee") -> ("ee",).
    model_pre: tuple[str, ...] | None = None
    model_effect: tuple[str, ...] | None = None

    @property
    def learned_pre(self) -> tuple[str, ...]:
        return self.pre if self.model_pre is None else self.model_pre

    @property
    def learned_effect(self) -> tuple[str, ...]:
        return self.effect if self.model_effect is None else self.model_effect


#: s a transit's motion planner searches before giving up: of 9 Hammer Nail carries of the
#: nail under the waiting hammer whose planner had given up after 3 s, 4 found a path within
#: 10 s in replay
PLANNING_TIMEOUT = 10.0


class Skill:
    spec: ClassVar[SkillSpec]


def snapshot(world: World) -> tuple[dict[str, Array], dict[str, Array]]:
    try:
        return world.object_poses(), {a: world.ee_pose(a) for a in world.arms}
    except pb.error:
        return {}, {}


def run_guarded(name: str, world: World, body: Callable[[], str]) -> SkillOutcome:
    """Run an executor body; map every way it can end to a :class:`SkillOutcome`.

    ``body`` returns a reason on success ('' is fine) or raises :class:`Failure`. Physics
    trouble and any other exception become ``type3`` (the run is never ended by a crash).
    """
    t0 = time.perf_counter()
    steps0 = world.budget.used
    world.budget.max_steps = steps0 + 20000  # per-skill step budget (~83 s of sim time)
    try:
        reason = body()
        status = Status.SUCCESS
    except Failure as f:
        status, reason = f.status, f.reason
    except SimulationFailure as exc:
        status, reason = Status.TYPE3, f"simulation failure: {exc}"
    except Exception as exc:  # noqa: BLE001 - any simulator exception is a Type 3 outcome
        status = Status.TYPE3
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        reason = f"exception in simulator: {type(exc).__name__}: {exc} " \
                 f"({tb.filename.rsplit('/', 1)[-1]}:{tb.lineno})"
    objs, ees = snapshot(world)
    return SkillOutcome(name, status, reason, objs, ees, time.perf_counter() - t0,
                        world.budget.used - steps0)
