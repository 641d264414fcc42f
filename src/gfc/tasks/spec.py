"""Task specs: a task stated once as data (DESIGN.md §2, issue: the paper's tasks as graphs).

```yaml
name: hammer_place
scene: hammer_place                 # the initial scene (gfc.sim.scene.make_task_scene)
skeleton:                           # skill calls in order; "a || b" = parallel skills
  - pick(left, hammer)
  - move(left, hammer)
  - regrasp(right, hammer)
  - place(right, hammer, box)
constraints:                        # extra spatial factors (the skills add their own)
  - {kind: apart, a: ee(left)@2, b: ee(right)@3, distance: 0.1}
goal:
  - {kind: in_box, object: hammer, box: box}
```

Node references: ``OBJ@K`` is the pose of OBJ after step K (0: the initial scene; ``end``: after
the last step); ``ee(ARM)@K`` the gripper of ARM. Every error names the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gfc.specio import LocatedYAML, PathKey, load_yaml

SKILLS: dict[str, tuple[str, ...]] = {
    # skill -> the arguments after the arm
    "pick": ("obj",),
    "place": ("obj", "target"),
    "move": ("obj",),
    "regrasp": ("obj",),
    "push": ("tool", "obj"),
    "pull": ("tool", "obj"),
    "strike": ("tool", "obj", "target"),
    "pour": ("obj", "target"),
}
ARMS = ("left", "right")
_CALL = re.compile(r"^\s*([a-z_]+)\s*\(([^()]*)\)\s*$")
_REF = re.compile(r"^\s*(?:ee\((left|right)\)|([A-Za-z_][\w]*))\s*@\s*(end|\d+)\s*$")


@dataclass(frozen=True)
class SkillCall:
    skill: str
    arm: str
    args: dict[str, str]          # role -> object name
    step: int                     # 1-based step index
    line: int | None = None

    def __str__(self) -> str:
        return f"{self.skill}({self.arm}, {', '.join(self.args.values())})"


@dataclass(frozen=True)
class NodeRef:
    """A pose at a moment: an object's (``obj``) or an arm's gripper (``arm``) after ``step``."""

    obj: str | None
    arm: str | None
    step: int | Literal["end"]

    def __str__(self) -> str:
        who = f"ee({self.arm})" if self.arm else str(self.obj)
        return f"{who}@{self.step}"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ApartSpec(_Strict):
    kind: Literal["apart"]
    a: str
    b: str
    distance: float = Field(gt=0)
    weight: float = Field(default=2000.0, gt=0)


class InBoxSpec(_Strict):
    kind: Literal["in_box"]
    object: str
    box: str
    weight: float = Field(default=2000.0, gt=0)


class StruckSpec(_Strict):
    kind: Literal["struck"]
    hammer: str = "hammer"
    nail: str = "nail"
    brick: str = "brick"
    weight: float = Field(default=2000.0, gt=0)


class PouredSpec(_Strict):
    kind: Literal["poured"]
    source: str
    target: str
    weight: float = Field(default=2000.0, gt=0)


class YawSpec(_Strict):
    kind: Literal["yaw"]
    object: str
    angle: float | Literal["scene"] = "scene"   # radians, or the scene's target_yaw
    weight: float = Field(default=500.0, gt=0)


ConstraintSpec = Annotated[ApartSpec | InBoxSpec | StruckSpec | PouredSpec | YawSpec,
                          Field(discriminator="kind")]


class TaskFile(_Strict):
    name: str
    scene: str
    description: str = ""
    skeleton: list[str | list[str]] = Field(min_length=1)
    constraints: list[ConstraintSpec] = Field(default_factory=list)
    goal: list[ConstraintSpec] = Field(min_length=1)


@dataclass
class TaskSpec:
    name: str
    scene: str
    description: str
    steps: list[list[SkillCall]]                  # each step: one call or parallel calls
    constraints: list[ConstraintSpec] = field(default_factory=list)
    goal: list[ConstraintSpec] = field(default_factory=list)
    doc: LocatedYAML | None = None

    @property
    def calls(self) -> list[SkillCall]:
        return [c for step in self.steps for c in step]

    @property
    def horizon(self) -> int:
        """The number of skills (the paper's task horizon)."""
        return len(self.calls)


def parse_call(text: str, step: int, doc: LocatedYAML, path: PathKey) -> SkillCall:
    m = _CALL.match(text)
    if not m:
        raise doc.error(f"cannot read skill call {text!r}: write it as skill(arm, object, ...)",
                        path, entry="skeleton")
    skill, inner = m.group(1), [a.strip() for a in m.group(2).split(",") if a.strip()]
    if skill not in SKILLS:
        raise doc.error(f"unknown skill {skill!r} (known: {', '.join(SKILLS)})", path,
                        entry="skeleton")
    if not inner or inner[0] not in ARMS:
        raise doc.error(f"{skill}: the first argument must be an arm ({' or '.join(ARMS)}), "
                        f"got {inner[0] if inner else 'nothing'!r}", path, entry="skeleton")
    roles = SKILLS[skill]
    args = inner[1:]
    if skill == "strike" and len(args) == 2:           # brick defaults
        args = [*args, "brick"]
    if len(args) != len(roles):
        raise doc.error(f"{skill} takes an arm and {len(roles)} object(s) "
                        f"({', '.join(roles)}), got {len(args)}: {text.strip()!r}",
                        path, entry="skeleton")
    return SkillCall(skill, inner[0], dict(zip(roles, args, strict=True)), step, doc.line(path))


def parse_ref(text: str, doc: LocatedYAML, path: PathKey) -> NodeRef:
    m = _REF.match(text)
    if not m:
        raise doc.error(f"cannot read node reference {text!r}: write OBJECT@STEP or "
                        "ee(ARM)@STEP", path)
    arm, obj, step = m.group(1), m.group(2), m.group(3)
    return NodeRef(obj, arm, "end" if step == "end" else int(step))


def load_task(source: str | Path) -> TaskSpec:
    doc = load_yaml(source)
    return task_from_doc(doc)


def task_from_doc(doc: LocatedYAML) -> TaskSpec:
    if not isinstance(doc.data, dict):
        raise doc.error("a task spec must be a mapping with name, scene, skeleton and goal", ())
    try:
        tf = TaskFile.model_validate(doc.data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.endswith("Spec")))
        loc = tuple(p for p in loc if p not in ("apart", "in_box", "struck", "poured", "yaw"))
        entry = ".".join(str(p) if isinstance(p, str) else f"[{p}]" for p in loc)
        raise doc.error(err["msg"], loc, entry=entry.replace(".[", "[") or None) from None
    steps: list[list[SkillCall]] = []
    for i, item in enumerate(tf.skeleton):
        path: PathKey = ("skeleton", i)
        if isinstance(item, str):
            located = [(t, path) for t in item.split("||")]
        else:
            located = [(t, (*path, j)) for j, t in enumerate(item)]
        if not located or any(not t.strip() for t, _ in located):
            raise doc.error("an empty skill call in a parallel step", path, entry="skeleton")
        calls = [parse_call(t, i + 1, doc, p) for t, p in located]
        arms = [c.arm for c in calls]
        if len(set(arms)) != len(arms):
            raise doc.error(f"parallel skills need different arms, got {arms}", path,
                            entry="skeleton")
        steps.append(calls)
    return TaskSpec(tf.name, tf.scene, tf.description, steps, list(tf.constraints),
                    list(tf.goal), doc)
