"""The skill library's catalogue: which models exist and the exact node signature of each.

One model per (skill, object) — per (skill, object, target) for Place — with data pooled over
both arms and every pose in the ACTING arm's base frame B (X_BO = inverse(X_WB) @ X_WO).

A model's nodes are, in order, ``pre_<role>`` for each of its skill's learned pre roles,
``action``, then ``effect_<role>`` for each learned effect role (SkillSpec.learned_pre /
learned_effect). Pose nodes are 9-vectors (gfc.geometry.pose_to_vec9: position / POS_SCALE and
the first two columns of R); never any per-dataset normalisation.

Roles: ``obj`` the manipulated object X_BO, ``ee`` the acting gripper X_BE (its grasp frame),
``target`` the place target (a box: its object frame X_B,box; the table: the world frame, X_BW),
``tool`` the held hook X_B,hook, ``other_ee`` the other arm's gripper (the giver at a
hand-over). Actions: Pick / ReGrasp X_OG (gripper in the object frame);
Place X_TO (object in the target's support frame: the table's is W, a box's the centre of its
floor's top face); Move X_BE; Push / Pull (x, y, r, θ) raw (m, m, m, rad) in the acting arm's
base frame B.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gfc.errors import GFCError
from gfc.skills.base import SkillSpec
from gfc.skills.move import Move
from gfc.skills.pick import Pick
from gfc.skills.place import Place
from gfc.skills.push_pull import Pull, Push
from gfc.skills.regrasp import ReGrasp

SKILL_SPECS: dict[str, SkillSpec] = {
    s.spec.name: s.spec for s in (Pick, Place, Move, ReGrasp, Push, Pull)
}

PICK_OBJECTS = ("lid", "cube", "hammer", "nail", "mug_pink", "mug_green", "pot", "hook")
MOVE_OBJECTS = ("lid", "cube", "hammer", "nail", "mug_pink", "mug_green", "pot")
#: hand-over data is collected for these (a mug held at its rim leaves little room for a
#: second hand: 0 of 32 hand-over attempts succeeded, so the mugs have no ReGrasp model yet)
REGRASP_OBJECTS = ("cube", "hammer", "nail")
#: place targets by kind: "table", "box" (the small box) and "hammer_box"
PLACE_PAIRS = tuple((o, "table") for o in MOVE_OBJECTS) + (
    ("cube", "box"), ("cube", "hammer_box"), ("hammer", "hammer_box"), ("lid", "hammer_box"))
HOOK_OBJECTS = ("cube",)
TOOL = "hook"
ROLE_DIMS = {"obj": 9, "ee": 9, "target": 9, "tool": 9, "other_ee": 9}


@dataclass(frozen=True)
class ModelKey:
    """One skill model: (skill, object kind, target kind for Place, tool kind for Push/Pull)."""

    skill: str
    obj: str
    target: str | None = None
    tool: str | None = None

    @property
    def name(self) -> str:
        return "_".join(p for p in (self.skill, self.obj, self.target) if p)

    @property
    def spec(self) -> SkillSpec:
        return SKILL_SPECS[self.skill]

    @property
    def node_names(self) -> tuple[str, ...]:
        s = self.spec
        return (tuple(f"pre_{r}" for r in s.learned_pre) + ("action",)
                + tuple(f"effect_{r}" for r in s.learned_effect))

    @property
    def node_dims(self) -> tuple[int, ...]:
        s = self.spec
        return (tuple(ROLE_DIMS[r] for r in s.learned_pre) + (s.params.dim,)
                + tuple(ROLE_DIMS[r] for r in s.learned_effect))

    def signature_dict(self) -> dict[str, Any]:
        nodes = []
        for n, d in zip(self.node_names, self.node_dims, strict=True):
            role = "action" if n == "action" else n.split("_", 1)[0]
            nodes.append({"name": n, "dim": d, "role": role})
        return {"name": self.name, "nodes": nodes}

    def to_dict(self) -> dict[str, Any]:
        return {"skill": self.skill, "object": self.obj, "target": self.target,
                "tool": self.tool}


def all_models() -> list[ModelKey]:
    keys = [ModelKey("pick", o) for o in PICK_OBJECTS]
    keys += [ModelKey("place", o, t) for o, t in PLACE_PAIRS]
    keys += [ModelKey("move", o) for o in MOVE_OBJECTS]
    keys += [ModelKey("regrasp", o) for o in REGRASP_OBJECTS]
    keys += [ModelKey(s, o, tool=TOOL) for s in ("push", "pull") for o in HOOK_OBJECTS]
    return keys


def find_models(skill: str, obj: str | None = None, target: str | None = None) -> list[ModelKey]:
    """The catalogue's models of a skill (optionally one object / target); GFCError if none."""
    if skill not in SKILL_SPECS:
        raise GFCError(f"unknown skill {skill!r}; learned skills: {', '.join(SKILL_SPECS)}")
    keys = [k for k in all_models() if k.skill == skill]
    if obj is not None:
        objs = sorted({k.obj for k in keys})
        keys = [k for k in keys if k.obj == obj]
        if not keys:
            raise GFCError(f"no {skill} model for object {obj!r}; known: {', '.join(objs)}")
    if target is not None:
        targets = sorted({str(k.target) for k in keys})
        keys = [k for k in keys if k.target == target]
        if not keys:
            raise GFCError(f"no {skill} model for target {target!r}; known: "
                           f"{', '.join(targets)}")
    return keys


def model_by_name(name: str) -> ModelKey:
    for k in all_models():
        if k.name == name:
            return k
    raise GFCError(f"unknown skill model {name!r}")
