"""Compile a task spec and an initial scene into a spatial-temporal factor graph (DESIGN.md §2).

No per-task code: the skeleton's skill calls become temporal factors (each skill's node roles
come from its one declaration, ``SkillSpec.learned_pre`` / ``learned_effect``), the skills add
their own spatial factors (grippers apart at a hand-over, a placement inside its box, a rigid
two-arm carry, the pre-conditions of Strike and Pour), and the spec's constraints and goal add
the rest. Models are looked up by (skill, object kind, target kind).

Nodes live in the world frame W (poses as 9-vectors, gfc.geometry.pose_to_vec9). Each skill
model sees its nodes in the acting arm's base frame B: the factor's FrameMap is the
orthogonal-linear map W → B on every pose node, so its score maps back exactly (DESIGN.md §3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Protocol

import numpy as np

from gfc import geometry as gm
from gfc.compose.analytic import QuadraticEnergy
from gfc.compose.spatial import (
    BAR_ALONG_COS,
    AheadAlong,
    ClearOfColumn,
    FootprintInside,
    FootprintsApart,
    GraspBelow,
    GraspClear,
    GraspClearOf,
    GraspClearOfColumn,
    GripperAbove,
    GripperClear,
    InRegion,
    MinDistance,
    PointOffset,
    RelativeIs,
    RestsFlat,
    SameRelativePose,
    Uncrossed,
    WithinReach,
    YawUpright,
    YawWithin,
    part_boxes_O,
    part_rings_O,
)
from gfc.errors import GFCError, SpecError
from gfc.graph.core import FactorGraph, FrameMap, Node, SpatialFactor, TemporalFactor
from gfc.sim.objects import KINDS, WALL
from gfc.sim.predicates import BOX_INNER, cover_pose_T, in_box, support_frame
from gfc.sim.scene import ObjectSpec, SceneSpec, other_arm
from gfc.skills.place import covering
from gfc.tasks.spec import (
    ApartSpec,
    ConstraintSpec,
    InBoxSpec,
    NodeRef,
    PouredSpec,
    SkillCall,
    StruckSpec,
    TaskSpec,
    YawSpec,
    parse_ref,
)

POSE_DIM = 9
#: skill -> frame of its action node ("world": a pose stored in W and mapped into B;
#: "own": expressed in its own frame (object / target / base), never mapped)
ACTION_FRAME = {"pick": "own", "regrasp": "own", "place": "own", "move": "world",
                "push": "own", "pull": "own"}
HANDOVER_APART = 0.15     # m between the two grippers at a hand-over (hands: 0.2 m wide)
#: weights of the spatial factors a skill brings. Rigid-body facts (a carried object stays in its
#: grasp, two grippers on one object keep their transform, two arms' copies of one object agree)
#: must beat the skill models' own pulls at σ_min (stiffness ~1/σ_min² = 1e4), so they are
#: heavier; the annealing w / (1 + n w σ²) keeps every explicit step stable at any weight.
RIGID_WEIGHT = 1e5
CONSTRAINT_WEIGHT = 2000.0
CW = CONSTRAINT_WEIGHT
ANY_FACE_KINDS = ("cube",)   # kinds that rest on any face (the others only as designed)
#: m: a two-handed pick's left grasp at least this much further left than its right grasp
UNCROSSED_MARGIN = 0.12
#: m: at a hand-over, the left arm's grasp at least this much further left than the right's
HANDOVER_UNCROSSED = 0.06
#: the grippers-apart factors at a hand-over and a two-handed pick: preferences while sampling,
#: not constraints of the projection (see skill_constraints)
APART_WEIGHT = CONSTRAINT_WEIGHT / 2
#: the weight of a factor that only the ranking checks (CompiledTask.checks): the sampler and
#: the projection leave it alone
CHECK_WEIGHT = 0.0
#: rotation against position in the rigid factors: ‖ΔR‖²_F / 8 ≈ θ²/4 against (Δp / 0.5 m)²
#: at 1 would let 0.1 rad pass for 1.5 cm; the executor allows 0.05 rad and 1 cm
RIGID_ROT_WEIGHT = 4.0
PLACE_CLEARANCE = 0.02    # m between footprints of a placed object and the others
#: an arm's base link in its base frame B (pybullet's bounds of panda_link0): centre, half
BASE_FOOTPRINT = ((-0.041, 0.0), (0.117, 0.099))
#: m below / above its resting height that a placement may lie: with 5 cm above, the hand's
#: clearance over a box's floor (GripperAbove) was met by placing the hammer 5 cm up in the air
#: (19 of 20 candidates), to drop it, rather than by a grasp that can set it down
PLACE_Z = (0.005, 0.01)
#: m a lid covering a box may lie off the box's centre (the covers predicate allows 1.5 cm)
COVER_TOL = 0.005
#: rad a covering lid may be turned off its box (the covers predicate allows 0.15), and the
#: arm (m) that turns that angle into a distance in its energy (about the lid's half width)
COVER_YAW_TOL = 0.05
COVER_YAW_LEVER = 0.15
GRIPPER_MARGIN = 0.01     # m between a gripper and an object the other arm holds
#: m (in the plane) from an object to be picked within which a box's walls are kept clear of
#: the grasping hand and wrist (the wrist box reaches 26.5 cm behind the grasp frame)
NEAR_BOX = 0.40
#: m from a placing hand's lowest point down to the surface: in the collected hammer places
#: (table and box) that point was 0.6 mm under to 6.5 mm (median) over it
HAND_ABOVE_MARGIN = 0.0
#: m a picking hand's lowest point keeps above the table top (z = 0), as a placing hand does
#: (and a little more: at 0, 4 of 10 nail picks reached in Hammer Nail put a finger on it)
PICK_ABOVE_MARGIN = 0.005
#: m below the struck object's top that the hand and fingers holding it keep (Strike's
#: pre-condition; the wrist, 20 cm behind the grasp, is left to the gripper's clearance of the
#: hammer: with it, a side grasp on the nail had a 1 cm band between the table and the top)
STRUCK_BELOW_MARGIN = 0.0
#: m the hand holding a struck object keeps further towards its own arm than the striking
#: hand (gfc.compose.spatial.AheadAlong)
STRIKE_SIDE_MARGIN = 0.05
#: m the striking hand's lowest point (hand, fingers and wrist boxes) keeps above the table
#: top at the aligned pose: the strike's descent at most (the face 3-9 cm above the nail's
#: top, strike_aligned, plus the Strike's 1 cm overshoot) and 2 cm to spare at its end. In
#: Hammer Nail v1 (4 trials at 8eb1a50), 3 of 4 misses had the striking arm meet the table:
#: a hammer taken from below at the hand-over, the wrist 26 cm under the handle
STRIKE_HAND_ABOVE = 0.09 + 0.01 + 0.02
#: the shoulder (joint 2's axis) in the arm's base; the wrist, 0.21 m behind the grasp frame
#: along its approach axis; and the farthest the wrist gets from the shoulder. In the collected
#: data (3955 successful gripper poses of every Pick, Place and Move model) the grasp frame
#: reaches 0.78-0.94 m from the shoulder, depending on where the hand points, while the
#: wrist never passes 0.806 m (99th percentile 0.796): the arm's reach is the wrist's, and
#: the grasp frame's depends on the approach (0.21 m makes the wrist's limit sharpest)
SHOULDER_B = (0.0, 0.0, 0.333)
WRIST_E = (0.0, 0.0, -0.21)
REACH = 0.80
#: and no nearer than this: over 10,538 collected gripper poses the wrist came within
#: 0.244 m of the shoulder in 0.5% of them (0.155 m at least); a pre-grasp planned with its
#: wrist 0.125 m from the shoulder had no IK
REACH_INNER = 0.24
#: the arm's base and shoulder column, which its own wrist must keep clear of: a vertical
#: segment over the base from the table up to COLUMN_TOP, and the wrist's least distance from
#: it. Of 20,000 random configurations, 5.4% had the arm's links 4-7 in its base or shoulder;
#: the wrist within 0.20 m of this column (below 0.40 m) flagged 66% of those, and 77% of the
#: configurations it flagged were in collision
COLUMN_TOP = 0.40
COLUMN_RADIUS = 0.20


def box_holding(objects: Sequence[ObjectSpec], kind: str, X_WO: np.ndarray
                ) -> ObjectSpec | None:
    """The box among ``objects`` that an object of ``kind`` at X_WO lies in, if any."""
    return next((o for o in objects
                 if o.kind in BOX_INNER and in_box(kind, X_WO, o.kind, o.X_WO)), None)


def boxes_near(objects: Sequence[ObjectSpec], X_WO: np.ndarray,
               exclude: ObjectSpec | None = None) -> list[ObjectSpec]:
    """The boxes among ``objects`` whose centre lies within NEAR_BOX of X_WO (in the plane),
    other than ``exclude`` and any whose outer footprint holds X_WO (a lid on its box)."""
    out = []
    for o in objects:
        if o.kind not in BOX_INNER or o is exclude:
            continue
        d = gm.inverse(o.X_WO)[:2, :2] @ (X_WO[:2, 3] - o.X_WO[:2, 3])
        if np.linalg.norm(d) > NEAR_BOX:
            continue
        half = np.asarray(BOX_INNER[o.kind]) / 2 + WALL
        if bool(np.all(np.abs(d) <= half)):
            continue
        out.append(o)
    return out


def energy_met(energy: Any, *poses: np.ndarray) -> bool:
    """Whether a spatial energy is met exactly (zero) at these poses, one per node."""
    import torch

    v = torch.as_tensor(np.concatenate([gm.pose_to_vec9(X) for X in poses]),
                        dtype=torch.float64)[None]
    return float(energy.energy(v)[0]) == 0.0


def wrist_within_reach(X_BE: np.ndarray) -> bool:
    """Whether a gripper pose in its arm's base frame keeps the wrist between REACH_INNER and
    REACH of the shoulder: the planner's WithinReach factor, met exactly, on one pose."""
    return energy_met(WithinReach(SHOULDER_B, REACH, WRIST_E, REACH_INNER), X_BE)


POUR_HEIGHT = 0.13        # m from the target mug's opening up to the source's, at Pour
POUR_BESIDE = (0.03, 0.065)  # m from the target's axis to the source's opening, at Pour


class ModelLibrary(Protocol):
    def model(self, skill: str, obj: str, target: str | None = None) -> Any: ...


def skill_spec(skill: str) -> Any:
    """The SkillSpec declaration of a skill (its node roles and parameter space)."""
    from gfc.skills.move import Move
    from gfc.skills.pick import Pick
    from gfc.skills.place import Place
    from gfc.skills.pour import Pour
    from gfc.skills.push_pull import Pull, Push
    from gfc.skills.regrasp import ReGrasp
    from gfc.skills.strike import Strike

    classes = {"pick": Pick, "place": Place, "move": Move, "regrasp": ReGrasp, "push": Push,
               "pull": Pull, "strike": Strike, "pour": Pour}
    return classes[skill].spec


@lru_cache(maxsize=1)
def home_X_BE() -> np.ndarray:
    """The gripper's pose in its arm's base at the home configuration (forward kinematics of the
    known robot, computed once; no world is involved)."""
    import pybullet as pb
    import pybullet_data

    from gfc.sim.arm import EE_LINK, HOME_Q, KinematicArm

    client = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        body = pb.loadURDF("franka_panda/panda.urdf", useFixedBase=True, physicsClientId=client)
        arm = KinematicArm(client, body, np.eye(4))
        assert EE_LINK == 11
        return arm.fk(HOME_Q)
    finally:
        pb.disconnect(client)


@dataclass
class StepBinding:
    """How one skill call of the plan maps onto graph nodes, for execution."""

    call: SkillCall
    factor: str | None                 # temporal factor name (None for Strike / Pour)
    action: str | None                 # action node
    nodes: dict[str, str]              # role -> node read or written ("pre_obj", "effect_ee", …)


@dataclass
class CompiledTask:
    task: TaskSpec
    scene: SceneSpec
    graph: FactorGraph
    bindings: list[list[StepBinding]]
    versions: list[dict[str, str]]     # after step k (0 = initial): "obj" / "ee(arm)" -> node
    holders: list[dict[str, str | None]] = field(default_factory=list)
    #: factors (of CHECK_WEIGHT: the sampler and the projection leave them alone) whose
    #: violation the planner's ranking counts as a failed check: pre-conditions that choose
    #: a mode of a skill's parameters (a mug held by its handle, not its rim), which a
    #: projection cannot reach from the other mode without wrecking the grasp
    checks: list[str] = field(default_factory=list)

    def node_pose(self, name: str, sample: dict[str, np.ndarray]) -> np.ndarray:
        """X_W of a pose node: its sampled value(s) — ``sample[name]`` (9,) or (N, 9) — or its
        observed value; (4, 4) or (N, 4, 4)."""
        v = sample[name] if name in sample else self.graph.nodes[name].observed
        return gm.vec9_to_pose(np.asarray(v, dtype=float))

    def node_at(self, ref: NodeRef) -> str:
        k = len(self.versions) - 1 if ref.step == "end" else int(ref.step)
        key = f"ee({ref.arm})" if ref.arm else str(ref.obj)
        return self.versions[k][key]


class _Builder:
    def __init__(self, task: TaskSpec, scene: SceneSpec, library: ModelLibrary) -> None:
        self.task, self.scene, self.library = task, scene, library
        self.doc = task.doc
        self.file = self.doc.file if self.doc else None
        self.graph = FactorGraph(nodes={}, source=self.file)
        self.kinds = {o.name: o.kind for o in scene.objects}
        self.kinds["table"] = "table"      # a place target whose support frame is W
        self.cur: dict[str, str] = {}
        self.count: dict[str, int] = {}
        self.holding: dict[str, str | None] = {a: None for a in scene.arm_bases}
        self.grasp: dict[str, str | None] = {a: None for a in scene.arm_bases}  # X_OG node
        X_BE0 = home_X_BE()
        self._observe("table", np.eye(4))
        for o in scene.objects:
            self._observe(o.name, o.X_WO)
        for arm, X_WB in scene.arm_bases.items():
            self._observe(f"ee({arm})", X_WB @ X_BE0)
        self.versions = [dict(self.cur)]
        self.bindings: list[list[StepBinding]] = []
        self.checks: list[str] = []                # see CompiledTask.checks

    # ------------------------------------------------------------------ nodes
    def _observe(self, key: str, X_W: np.ndarray) -> None:
        name = f"{key}^0"
        self.graph.nodes[name] = Node(name, POSE_DIM, gm.pose_to_vec9(X_W))
        self.cur[key] = name
        self.count[key] = 0

    def _new_version(self, key: str, *, suffix: str = "") -> str:
        self.count[key] += 1
        name = f"{key}^{self.count[key]}{suffix}"
        self.graph.nodes[name] = Node(name, POSE_DIM)
        return name

    def error(self, call: SkillCall, problem: str) -> SpecError:
        return SpecError(f"{call}: {problem}", file=self.file, entry=f"skeleton step {call.step}",
                         line=call.line)

    # ------------------------------------------------------------------ frames
    def frame(self, arm: str, kinds: list[str]) -> FrameMap:
        """W → B for every world pose node of a factor; identity on the others."""
        X_BW = gm.inverse(self.scene.arm_bases[arm])
        R, p = X_BW[:3, :3], X_BW[:3, 3] / gm.POS_SCALE
        blocks, shifts = [], []
        for kind in kinds:
            if kind == "world_pose":
                blocks.append(np.kron(np.eye(3), R))
                shifts.append(np.concatenate([p, np.zeros(6)]))
            else:
                d = POSE_DIM if kind == "own_pose" else int(kind.split(":")[1])
                blocks.append(np.eye(d))
                shifts.append(np.zeros(d))
        D = sum(b.shape[0] for b in blocks)
        Q = np.zeros((D, D))
        off = 0
        for b in blocks:
            n = b.shape[0]
            Q[off:off + n, off:off + n] = b
            off += n
        return FrameMap(Q, np.concatenate(shifts))

    # ------------------------------------------------------------------ skills
    def role_key(self, call: SkillCall, role: str) -> str:
        if role == "ee":
            return f"ee({call.arm})"
        if role == "other_ee":
            return f"ee({other_arm(call.arm)})"
        if role not in call.args:
            raise self.error(call, f"the skill needs a {role!r} argument")
        return call.args[role]

    def check_call(self, call: SkillCall) -> None:
        for obj in call.args.values():
            if obj not in self.kinds:
                raise self.error(call, f"unknown object {obj!r} (the scene "
                                 f"{self.scene.task!r} has {', '.join(self.kinds)})")
        held = self.holding.get(call.arm)
        obj = call.args.get("obj")
        if call.skill == "pick" and held is not None:
            raise self.error(call, f"the {call.arm} arm already holds {held!r}; an arm holds "
                             "one object at a time")
        if call.skill in ("move", "place") and held != obj:
            raise self.error(call, f"the {call.arm} arm holds {held!r}, not {obj!r}")
        if call.skill == "regrasp":
            other = other_arm(call.arm)
            if self.holding.get(other) != obj:
                raise self.error(call, f"a regrasp takes {obj!r} from the other arm, but the "
                                 f"{other} arm holds {self.holding.get(other)!r}")
            if held is not None:
                raise self.error(call, f"the {call.arm} arm already holds {held!r}")
        if call.skill in ("strike", "push", "pull") and held != call.args["tool"]:
            raise self.error(call, f"the {call.arm} arm must hold {call.args['tool']!r}")
        if call.skill == "pour" and held != obj:
            raise self.error(call, f"the {call.arm} arm must hold {obj!r} to pour it")

    def add_step(self, calls: list[SkillCall]) -> None:
        for c in calls:
            self.check_call(c)
        before = dict(self.cur)
        produced: dict[str, str] = {}       # key -> first node produced in this step
        step_bindings = []
        for c in calls:
            spec = skill_spec(c.skill)
            if not spec.learned:
                step_bindings.append(StepBinding(c, None, None, {}))
                continue
            obj, target = c.args.get("obj"), c.args.get("target")
            try:   # one model per (skill, object kind, target kind)
                model = self.library.model(c.skill, self.kinds[str(obj)],
                                           self.kinds[target] if target else None)
            except GFCError as exc:
                raise self.error(c, str(exc)) from None
            nodes, kinds, roles, bind = [], [], [], {}
            for role in spec.learned_pre:
                n = before[self.role_key(c, role)]
                nodes.append(n), kinds.append("world_pose"), roles.append("pre")
                bind[f"pre_{role}"] = n
            action = f"a{c.step}.{c.skill}({c.arm})"
            adim = spec.params.dim
            self.graph.nodes[action] = Node(action, adim)
            nodes.append(action), roles.append("action")
            af = ACTION_FRAME[c.skill]
            kinds.append("world_pose" if af == "world" else
                         "own_pose" if spec.params.kind == "pose" else f"vec:{adim}")
            # the effects the model predicts get new nodes; an effect it does not model (the
            # giver's gripper backing off after a hand-over) keeps its last node
            for role in spec.learned_effect:
                key = self.role_key(c, role)
                if key in produced:        # two arms carrying one object: own copy + equality
                    n = self._new_version(key, suffix=f"|{c.arm}")
                    self.graph.spatial.append(SpatialFactor(
                        f"same {key} ({c.arm}) @{c.step}", (produced[key], n),
                        QuadraticEnergy(np.zeros(POSE_DIM), POSE_DIM), RIGID_WEIGHT))
                else:
                    n = self._new_version(key)
                    produced[key] = n
                    self.cur[key] = n
                nodes.append(n), kinds.append("world_pose"), roles.append("effect")
                bind[f"effect_{role}"] = n
            if tuple(model.node_dims) != tuple(self.graph.nodes[n].dim for n in nodes):
                declared = [self.graph.nodes[n].dim for n in nodes]
                raise self.error(c, f"the {c.skill} model has node dims {list(model.node_dims)}"
                                 f" but the skill declares {declared}")
            name = f"{c.step}:{c}"
            self.graph.temporal.append(TemporalFactor(name, tuple(nodes), model, tuple(roles),
                                                      self.frame(c.arm, kinds)))
            step_bindings.append(StepBinding(c, name, action, bind))
        for c, b in zip(calls, step_bindings, strict=True):
            self.skill_constraints(c, b, before)
        self.update_holding(calls, step_bindings)
        self.grippers_clear_of_held(calls[0].step, produced)
        self.within_reach(calls[0].step, produced)
        if len(calls) == 2 and all(c.skill == "move" for c in calls) and \
                calls[0].args["obj"] == calls[1].args["obj"]:
            # both grippers on one rigid object: their move targets keep the transform of the
            # two grasps, X_OG_L⁻¹ X_OG_R (the pick actions, exactly what was executed; read
            # only, as for a one-arm carry)
            acts = {b.call.arm: b.action for b in step_bindings}
            gl, gr = self.grasp["left"], self.grasp["right"]
            assert gl is not None and gr is not None and None not in acts.values()
            self.graph.spatial.append(SpatialFactor(
                f"rigid carry {calls[0].args['obj']} @{calls[0].step}",
                (gl, gr, str(acts["left"]), str(acts["right"])), SameRelativePose(RIGID_ROT_WEIGHT),
                RIGID_WEIGHT, reads=(gl, gr)))
        if len(calls) == 2 and all(c.skill == "pick" for c in calls) and \
                calls[0].args["obj"] == calls[1].args["obj"]:
            # two grippers grasping one object: apart, as at a hand-over. On the grasps X_OG
            # themselves (both in the object's frame), which is what is executed; on the
            # effect grippers it pushed those apart and left the grasps where they were. By
            # the hands' boxes, not a distance: 24 cm between grasp frames (hands 20 cm wide)
            # was out of reach for two rim grasps of the pot (19 cm across) and pushed them
            # off the rim, 11 mm (median) from the nearest collected grasp against 8 mm now
            from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_spheres_E

            grasps = [str(b.action) for b in step_bindings]
            self.graph.spatial.append(SpatialFactor(
                f"two-handed grasp apart @{calls[0].step}", (grasps[0], grasps[1]),
                GripperClear(GRIPPER_BOXES_E, gripper_spheres_E(), GRIPPER_MARGIN),
                APART_WEIGHT))
            # and each arm on its own side of the object: over 60 executed Pot candidates,
            # every one whose left grasp was 9 cm or more right of the right grasp failed with
            # the arms' links in collision, and every success had it 8.5 cm or more left
            arm_of = {b.call.arm: str(b.action) for b in step_bindings}
            obj_node = step_bindings[0].nodes.get("pre_obj")
            if obj_node is not None and set(arm_of) == {"left", "right"}:
                self.graph.spatial.append(SpatialFactor(
                    f"two-handed grasps uncrossed @{calls[0].step}",
                    (obj_node, arm_of["left"], arm_of["right"]),
                    Uncrossed(self.leftwards(), UNCROSSED_MARGIN), APART_WEIGHT))
        self.bindings.append(step_bindings)
        self.versions.append(dict(self.cur))

    def grippers_clear_of_held(self, step: int, produced: dict[str, str]) -> None:
        """A gripper that moved in this step keeps clear of the object the other arm holds
        (unless it holds that object too): the pour's two mugs and the hands that hold them,
        a nail held under a hammer. The models know their own arm's workspace, not the other
        arm's object, so nothing else keeps them apart (S8: collisions are a main failure)."""
        from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_spheres_E

        moved = [k[3:-1] for k in produced if k.startswith("ee(")]
        for arm in moved:
            other = other_arm(arm)
            obj = self.holding.get(other)
            if obj is None or obj == self.holding.get(arm):
                continue
            self.graph.spatial.append(SpatialFactor(
                f"ee({arm}) clear of {obj} @{step}", (self.cur[f"ee({arm})"], self.cur[obj]),
                GripperClear(GRIPPER_BOXES_E, KINDS[self.kinds[obj]].clearance_spheres_O(),
                             GRIPPER_MARGIN), CONSTRAINT_WEIGHT))
        if len(moved) == 2 and self.holding.get("left") != self.holding.get("right"):
            # two grippers that moved in one step, not on one object: clear of each other
            self.graph.spatial.append(SpatialFactor(
                f"grippers clear @{step}", (self.cur["ee(left)"], self.cur["ee(right)"]),
                GripperClear(GRIPPER_BOXES_E, gripper_spheres_E(), GRIPPER_MARGIN),
                CONSTRAINT_WEIGHT))

    def leftwards(self) -> np.ndarray:
        """The unit vector in W from the right arm's base to the left arm's."""
        axis = self.scene.arm_bases["left"][:3, 3] - self.scene.arm_bases["right"][:3, 3]
        return axis / np.linalg.norm(axis)

    def shoulder_W(self, arm: str) -> np.ndarray:
        """The arm's shoulder (SHOULDER_B) in W: the centre of its reach."""
        X_WB = self.scene.arm_bases[arm]
        return X_WB[:3, :3] @ np.asarray(SHOULDER_B) + X_WB[:3, 3]

    def column(self, arm: str, point: tuple[float, float, float]) -> ClearOfColumn:
        """``point`` of a gripper pose (in E) clear of the arm's base and shoulder column."""
        return ClearOfColumn(self.scene.arm_bases[arm][:2, 3], COLUMN_TOP, COLUMN_RADIUS, point)

    def within_reach(self, step: int, produced: dict[str, str]) -> None:
        """Every gripper pose a step produces lies within the arm's reach (its wrist within
        REACH of its shoulder)."""
        for key, node in produced.items():
            if key.startswith("ee("):
                centre = self.shoulder_W(key[3:-1])
                self.graph.spatial.append(SpatialFactor(
                    f"{key} within reach @{step}", (node,),
                    WithinReach(centre, REACH, WRIST_E, REACH_INNER), CONSTRAINT_WEIGHT))
                self.graph.spatial.append(SpatialFactor(
                    f"{key} clear of its base @{step}", (node,), self.column(key[3:-1], WRIST_E),
                    CONSTRAINT_WEIGHT))

    def update_holding(self, calls: list[SkillCall], bindings: list[StepBinding]) -> None:
        for c, b in zip(calls, bindings, strict=True):
            obj = c.args.get("obj")
            if c.skill == "pick":
                self.holding[c.arm], self.grasp[c.arm] = obj, b.action
            elif c.skill == "place":
                self.holding[c.arm] = self.grasp[c.arm] = None
            elif c.skill == "regrasp":
                other = other_arm(c.arm)
                self.holding[other] = self.grasp[other] = None
                self.holding[c.arm], self.grasp[c.arm] = obj, b.action
            elif c.skill == "strike":            # the struck nail is let go (Strike's effect)
                for arm, held in self.holding.items():
                    if held == c.args["obj"]:
                        self.holding[arm] = None

    def skill_constraints(self, c: SkillCall, b: StepBinding, before: dict[str, str]) -> None:
        """The spatial factors a skill brings with it."""
        if c.skill == "move" and b.action and self.grasp.get(c.arm) and "effect_obj" in b.nodes:
            # the carried object stays in the grasp the pick chose: T(object, target) = X_OG.
            # The grasp is the pick's decision, precise to millimetres; the carry follows it
            # and does not bend it (measured on Pour Cup: 12% of both picks succeed when the
            # grasps move with the carry, 60% when they are read only)
            self.graph.spatial.append(SpatialFactor(
                f"held {c.args['obj']} ({c.arm}) @{c.step}",
                (b.nodes["effect_obj"], b.action, str(self.grasp[c.arm])),
                RelativeIs(RIGID_ROT_WEIGHT), RIGID_WEIGHT, reads=(str(self.grasp[c.arm]),)))
        if c.skill in ("pick", "regrasp") and b.action and "effect_ee" in b.nodes:
            # the gripper ends on the object at the grasp the skill chose: T(object, gripper)
            # = X_OG, read only (as in the carry that follows, which reads these nodes)
            obj_node = b.nodes.get("effect_obj", b.nodes.get("pre_obj"))
            assert obj_node is not None
            self.graph.spatial.append(SpatialFactor(
                f"grasped {c.args['obj']} ({c.arm}) @{c.step}",
                (obj_node, b.nodes["effect_ee"], b.action), RelativeIs(RIGID_ROT_WEIGHT),
                RIGID_WEIGHT, reads=(b.action,)))
        if c.skill in ("pick", "regrasp") and "effect_ee" in b.nodes:
            # the pre-grasp pose, APPROACH back along the approach axis, within reach too:
            # a grasp from above at the edge of the reach has its pre-grasp beyond it
            from gfc.skills.motion import APPROACH

            centre = self.shoulder_W(c.arm)
            self.graph.spatial.append(SpatialFactor(
                f"pre-grasp ({c.arm}) within reach @{c.step}", (b.nodes["effect_ee"],),
                WithinReach(centre, REACH, (0.0, 0.0, WRIST_E[2] - APPROACH), REACH_INNER),
                CW))
            pre_wrist = (0.0, 0.0, WRIST_E[2] - APPROACH)
            obj_node = b.nodes.get("pre_obj") if c.skill == "pick" else None
            if obj_node is not None and b.action:
                # on the grasp itself, which the gripper's tie only reads (at a pick the
                # object stands still): Pour Cup's pre-grasps that put the arm into its own
                # base had the wrist 9-12 cm from the base's axis
                axis = self.scene.arm_bases[c.arm][:2, 3]
                for name, point in (("grasp", WRIST_E), ("pre-grasp", pre_wrist)):
                    self.graph.spatial.append(SpatialFactor(
                        f"{name} ({c.arm}) clear of its base @{c.step}", (obj_node, b.action),
                        GraspClearOfColumn(axis, COLUMN_TOP, COLUMN_RADIUS, point), CW))
            else:
                self.graph.spatial.append(SpatialFactor(
                    f"pre-grasp ({c.arm}) clear of its base @{c.step}",
                    (b.nodes["effect_ee"],), self.column(c.arm, pre_wrist), CW))
        if c.skill == "pick" and b.action and "pre_obj" in b.nodes:
            # the hand above the table top at the grasp, as at a place (a grasp low on an
            # object that stands on the table put the hand into it)
            from gfc.skills.regrasp import GRIPPER_BOXES_E

            self.graph.spatial.append(SpatialFactor(
                f"hand above the table ({c.arm}) @{c.step}", (b.nodes["pre_obj"], b.action),
                GripperAbove(GRIPPER_BOXES_E, 0.0, PICK_ABOVE_MARGIN), CW))
            pre = self.graph.nodes[b.nodes["pre_obj"]]
            if pre.is_observed:
                # and clear of the walls of a box the object lies in: 5 of 36 Hammer Nail
                # picks of the hammer from box1 had the wrist or a finger in a wall
                X_WO = gm.vec9_to_pose(np.asarray(pre.observed, dtype=float))
                box = box_holding(self.scene.objects, self.kinds[c.args["obj"]], X_WO)
                if box is not None:
                    self.graph.spatial.append(SpatialFactor(
                        f"grasp ({c.arm}) clear of {box.name}'s walls @{c.step}", (b.action,),
                        grasp_clear_of_walls(X_WO, box), CW))
                # and the hand and wrist clear of the other boxes nearby: the nail, grasped
                # from the side, its wrist low, often had every IK solution's forearm in
                # box2's wall (Hammer Nail, 100 trials: 17 of the nail's 87 failed picks met
                # box2's walls, 6 box1's)
                for other in boxes_near(self.scene.objects, X_WO, exclude=box):
                    self.graph.spatial.append(SpatialFactor(
                        f"grasp ({c.arm}) clear of {other.name}'s walls @{c.step}",
                        (b.action,), grasp_clear_of_walls(X_WO, other), CW))
        if c.skill in ("pick", "regrasp") and b.action:
            # the open hand and fingers clear of the grasped object's own parts, the gap
            # between the fingers on one of them: composed Pot grasps put a finger in the
            # pot's wall in 41% of candidates against 4% of the collected grasps (oriented
            # boxes); kept clear alone, 16 of 100 projected pot grasps closed on nothing
            self.graph.spatial.append(SpatialFactor(
                f"grasp clear of {c.args['obj']} ({c.arm}) @{c.step}", (b.action,),
                grasp_clear(self.kinds[c.args["obj"]]), CW))
        if c.skill == "move" and b.action and "effect_ee" in b.nodes:
            # the gripper ends at the move's target X_WE (both world-frame nodes): what is
            # executed is the action, so a factor on the gripper acts on the action too
            self.graph.spatial.append(SpatialFactor(
                f"reached ({c.arm}) @{c.step}", (b.action, b.nodes["effect_ee"]),
                QuadraticEnergy(np.zeros(POSE_DIM), POSE_DIM), RIGID_WEIGHT))
        if c.skill == "regrasp":
            # the two grippers apart at the hand-over: a preference while sampling, below
            # CONSTRAINT_WEIGHT so that the projection does not bend the rigid grasp ties to
            # meet it (both grasps are read only there; the planner's clearance check ranks
            # hand-overs whose grippers overlap last). On the grasps themselves it pushed the
            # receiving grasp off the handle: 7 of 35 hand-overs succeeded against 15 of 36
            other = other_arm(c.arm)
            self.graph.spatial.append(SpatialFactor(
                f"hand-over apart @{c.step}", (before[f"ee({other})"], b.nodes["effect_ee"]),
                MinDistance(HANDOVER_APART, planar=False), APART_WEIGHT))
            giver_grasp = self.grasp.get(other)
            if b.action and giver_grasp is not None:
                # and the two hands clear of each other by their boxes, on the grasps
                # themselves (both X_OG, so exactly as executed): 23 of 40 Hammer Place
                # candidates had the hands overlapping. Now that the grasps' hold on the
                # object has a gradient wherever they are, this no longer pushes the
                # receiving grasp off the handle
                from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_spheres_E

                self.graph.spatial.append(SpatialFactor(
                    f"hand-over grasps clear @{c.step}", (str(giver_grasp), b.action),
                    GripperClear(GRIPPER_BOXES_E, gripper_spheres_E(), GRIPPER_MARGIN), CW))
                # and each hand on its own arm's side, as at a two-handed pick: of 46 Hammer
                # Place hand-overs executed (12 trials), the 17 where the receiver met the
                # giver's arm had the left grasp at most 5 cm left of the right one (12 of
                # them 10-17 cm right of it); 9 of the 17 that passed had it 9 cm or more left
                if "pre_obj" in b.nodes:
                    arm_of = {c.arm: b.action, other: str(giver_grasp)}
                    self.graph.spatial.append(SpatialFactor(
                        f"hand-over grasps uncrossed @{c.step}",
                        (b.nodes["pre_obj"], arm_of["left"], arm_of["right"]),
                        Uncrossed(self.leftwards(), HANDOVER_UNCROSSED), CW))
        if c.skill == "place" and b.action and self.grasp.get(c.arm) and "effect_ee" in b.nodes:
            # the gripper lets go where the held object is placed, still at its grasp:
            # T(object, gripper) = X_OG (grasp read only, as in the carry)
            self.graph.spatial.append(SpatialFactor(
                f"released {c.args['obj']} ({c.arm}) @{c.step}",
                (b.nodes["effect_obj"], b.nodes["effect_ee"], str(self.grasp[c.arm])),
                RelativeIs(RIGID_ROT_WEIGHT), RIGID_WEIGHT, reads=(str(self.grasp[c.arm]),)))
        if c.skill == "place" and self.grasp.get(c.arm) and "effect_obj" in b.nodes and \
                not covering(self.kinds[c.args["obj"]], self.kinds[c.args["target"]]):
            # the hand above the surface it sets the object on, at the grasp it holds it by:
            # the place's pre-condition on that grasp (of Hammer Place's top-5 candidates,
            # 21 of 30 had the receiving hand up to 10 cm under the box's floor at the place,
            # grasps from below that suit the hand-over in the air)
            target = c.args["target"]
            kind_t = self.kinds[target]
            X_WT = np.eye(4) if kind_t == "table" else support_frame(
                kind_t, self.scene.object(target).X_WO)
            from gfc.skills.regrasp import GRIPPER_BOXES_E

            self.graph.spatial.append(SpatialFactor(
                f"hand above {target} ({c.arm}) @{c.step}",
                (b.nodes["effect_obj"], str(self.grasp[c.arm])),
                GripperAbove(GRIPPER_BOXES_E, float(X_WT[2, 3]), HAND_ABOVE_MARGIN), CW))
            pre_box = b.nodes.get("pre_target")
            if kind_t in BOX_INNER and "effect_ee" in b.nodes and pre_box is not None and \
                    self.graph.nodes[pre_box].is_observed:
                # and, into a box, the hand and wrist clear of its walls at the release (the
                # ranking's placements_clear, as a constraint): of Hammer Nail v2's
                # executions at 1a67985 (24 trials) that reached the hammer's place into
                # box1, 6 of 14 failed with the hand or a finger in a wall
                from gfc.skills.place import hand_boxes_E

                self.graph.spatial.append(SpatialFactor(
                    f"hand clear of {target}'s walls ({c.arm}) @{c.step}",
                    (b.nodes["effect_ee"],),
                    grasp_clear_of_walls(np.eye(4), self.scene.object(target), hand_boxes_E()),
                    CW))
        if c.skill == "place" and "effect_obj" in b.nodes and not covering(
                self.kinds[c.args["obj"]], self.kinds[c.args["target"]]):
            # the placed object rests flat (a cube on any face, the others as designed): a
            # placement tilted by a grasp that cannot set it down flat shows as a violation
            self.graph.spatial.append(SpatialFactor(
                f"{c.args['obj']} rests flat @{c.step}", (b.nodes["effect_obj"],),
                RestsFlat(any_face=self.kinds[c.args["obj"]] in ANY_FACE_KINDS), CW))
        if c.skill == "place" and self.kinds[c.args["target"]] != "table" and b.action:
            # what is executed is the action X_TO in the target's support frame: the placed
            # object is there, T(support frame, object) = X_TO
            target = c.args["target"]
            X_box_T = support_frame(self.kinds[target], np.eye(4))   # in the box's frame
            self.graph.spatial.append(SpatialFactor(
                f"placed {c.args['obj']} in {target} @{c.step}",
                (b.nodes["pre_target"], b.nodes["effect_obj"], b.action),
                RelativeIs(RIGID_ROT_WEIGHT, offset_A=X_box_T[:3, 3]), RIGID_WEIGHT))
        if c.skill == "place" and self.kinds[c.args["target"]] == "table":
            # on the table the action X_TO is the object's pose in W: the predicted effect is
            # that pose, and it keeps clear of every other object (planar footprints)
            obj = c.args["obj"]
            assert b.action is not None
            self.graph.spatial.append(SpatialFactor(
                f"placed {obj} @{c.step}", (b.action, b.nodes["effect_obj"]),
                QuadraticEnergy(np.zeros(POSE_DIM), POSE_DIM), RIGID_WEIGHT))
            for other, kind in self.kinds.items():
                if other in (obj, "table"):
                    continue
                self.add_energy(f"{obj} clear of {other} @{c.step}",
                                footprints_apart(self.kinds[obj], kind, PLACE_CLEARANCE),
                                (b.action, self.cur[other]), CW)
            # and of the arms' bases (Hammer Nail: 6 of 47 lid placements reached had the
            # lid's pre-place pose in the left arm's base link), each base's footprint a
            # rectangle in the table's frame, so that these join the other footprint terms
            # in one batch
            ca, ha = footprint(self.kinds[obj])
            for arm, X_WB in self.scene.arm_bases.items():
                cb, hb = footprint_in_W(X_WB, *BASE_FOOTPRINT)
                self.add_energy(f"{obj} clear of the {arm} arm's base @{c.step}",
                                FootprintsApart(ca, ha, cb, hb, PLACE_CLEARANCE),
                                (b.action, self.cur["table"]), CW)
            # set down on the table, not dropped onto it (the object's design bottom)
            z0 = -float(KINDS[self.kinds[obj]].aabb_O()[0][2])
            self.graph.spatial.append(SpatialFactor(
                f"{obj} on the table @{c.step}", (b.nodes["effect_obj"],),
                InRegion((-10.0, -10.0, z0 - PLACE_Z[0]), (10.0, 10.0, z0 + PLACE_Z[1])),
                CONSTRAINT_WEIGHT))
            # and on the table's top, its footprint in from the edges: a lid placed 4 cm
            # from Hammer Nail's table edge with half of it over the edge fell off
            self.graph.spatial.append(SpatialFactor(
                f"{obj} on the table's top @{c.step}", (b.nodes["effect_obj"],),
                on_table_top(self.kinds[obj]), CONSTRAINT_WEIGHT))
        elif c.skill == "place" and self.kinds[c.args["target"]] in BOX_INNER \
                and self.kinds[c.args["obj"]] != "lid":   # a lid on a box covers it
            lo, hi = box_region(self.scene, c.args["target"], self.kinds[c.args["obj"]])
            self.graph.spatial.append(SpatialFactor(
                f"in {c.args['target']} @{c.step}", (b.nodes["effect_obj"],),
                InRegion(lo, hi), CONSTRAINT_WEIGHT))
            kind = self.kinds[c.args["obj"]]
            if kind in BOX_PLACE_SLACK:
                self.graph.spatial.append(SpatialFactor(
                    f"{c.args['obj']} clear of {c.args['target']}'s walls @{c.step}",
                    (b.nodes["effect_obj"],),
                    footprint_inside(self.scene, c.args["target"], kind), CONSTRAINT_WEIGHT))
        elif c.skill == "place" and b.action and covering(self.kinds[c.args["obj"]],
                                                          self.kinds[c.args["target"]]):
            # a lid placed on a box covers it: the placement (the action, X_TO in the box's
            # support frame) centred on the box, set down on its rim. Without it, in Hammer
            # Nail v1 the lid's return (its last step) was planned 7 cm off the box's centre
            # and came to rest off it (all 3 executions that reached it, at f4f873f)
            z = float(cover_pose_T(self.kinds[c.args["obj"]], self.kinds[c.args["target"]])[2, 3])
            self.graph.spatial.append(SpatialFactor(
                f"{c.args['obj']} covers {c.args['target']} @{c.step}", (b.action,),
                InRegion((-COVER_TOL, -COVER_TOL, z - PLACE_Z[0]),
                         (COVER_TOL, COVER_TOL, z + PLACE_Z[1])), CONSTRAINT_WEIGHT))
            # and turned with it (modulo half a turn): in v1 at 8eb1a50 the lid's return was
            # planned 0.167 rad off the box's yaw and came to rest so, off the 0.15 the
            # covers predicate allows
            self.graph.spatial.append(SpatialFactor(
                f"{c.args['obj']} turned with {c.args['target']} @{c.step}", (b.action,),
                YawWithin(np.pi, COVER_YAW_TOL, COVER_YAW_LEVER), CONSTRAINT_WEIGHT))
        elif c.skill == "strike":
            # the hand that holds the struck object keeps below its top, where the face comes
            # down: of 20 Hammer Nail candidates (2 scenes), 14 held the nail from above at
            # its head, and every one left the carry's ties and the alignment in conflict
            struck = c.args["obj"]
            top = float(KINDS[self.kinds[struck]].point_O("top")[2])
            from gfc.skills.regrasp import FINGER_BOXES_E, HAND_BOX_E

            for arm, held in self.holding.items():
                grasp = self.grasp.get(arm)
                if held == struck and grasp is not None:
                    self.graph.spatial.append(SpatialFactor(
                        f"{struck} held below its top ({arm}) @{c.step}", (grasp,),
                        GraspBelow((HAND_BOX_E, *FINGER_BOXES_E), top, STRUCK_BELOW_MARGIN),
                        CW))
                if held == struck and arm != c.arm:
                    # and the striking hand on its own arm's side of the holding hand:
                    # replayed Hammer Nail misses had the hammer, held from the holding
                    # arm's side, come down on that arm's elbow, for every configuration of
                    # it that holds the nail there
                    away = self.leftwards() if arm == "left" else -self.leftwards()
                    self.graph.spatial.append(SpatialFactor(
                        f"strike from its own side ({c.arm}) @{c.step}",
                        (self.cur[f"ee({arm})"], self.cur[f"ee({c.arm})"]),
                        AheadAlong(away, STRIKE_SIDE_MARGIN), CW))
            striking = self.grasp.get(c.arm)
            if striking is not None:
                from gfc.skills.regrasp import GRIPPER_BOXES_E

                self.graph.spatial.append(SpatialFactor(
                    f"striking hand above the table ({c.arm}) @{c.step}",
                    (self.cur[c.args["tool"]], str(striking)),
                    GripperAbove(GRIPPER_BOXES_E, 0.0, STRIKE_HAND_ABOVE), CW))
            self.add_energy(f"strike aligned @{c.step}", strike_aligned(),
                            (self.cur[c.args["obj"]], self.cur[c.args["tool"]]), CW)
            self.add_energy(f"nail over brick @{c.step}", nail_over_brick(),
                            (self.cur[c.args["target"]], self.cur[c.args["obj"]]), CW)
        elif c.skill == "pour":
            src, dst = c.args["obj"], c.args["target"]
            self.add_energy(f"pour aligned @{c.step}",
                            pour_aligned(self.kinds[dst], self.kinds[src]),
                            (self.cur[dst], self.cur[src]), CW)
            from gfc.skills.regrasp import GRIPPER_BOXES_E

            for arm, held in self.holding.items():
                grasp = self.grasp.get(arm)
                if held == dst and arm != c.arm and grasp is not None:
                    # the target's grasp leaves the column above its opening free: of Pour
                    # Cup's pours (20 trials) with the target held at its rim from above, 0
                    # of 20 succeeded, the hand over the opening; held by the handle from
                    # the side, 12 of 15. A check of the ranking alone: as a constraint, the
                    # projection bent rim grasps until 33 of 70 picks of the target slipped
                    # or closed on nothing; as a preference while sampling (APART_WEIGHT),
                    # 15 of 100 still did
                    name = f"{dst} open above for the pour ({arm}) @{c.step}"
                    self.graph.spatial.append(SpatialFactor(
                        name, (str(grasp),), GraspClearOf(GRIPPER_BOXES_E,
                                                          open_above(self.kinds[dst]), 0.0),
                        CHECK_WEIGHT))
                    self.checks.append(name)

    def add_energy(self, name: str, energy: Any, nodes: tuple[str, ...], weight: float,
                   goal: bool = False) -> None:
        if all(self.graph.nodes[n].is_observed for n in nodes):
            return  # nothing to sample: the energy is a constant
        (self.graph.goal if goal else self.graph.spatial).append(
            SpatialFactor(name, nodes, energy, weight))

    # ------------------------------------------------------------------ spec constraints
    def ref(self, text: str, path: tuple[Any, ...]) -> str:
        assert self.doc is not None
        r = parse_ref(text, self.doc, path)
        key = f"ee({r.arm})" if r.arm else str(r.obj)
        if r.obj is not None and r.obj not in self.kinds:
            raise self.doc.error(f"unknown object {r.obj!r} in {text!r}", path)
        k = len(self.versions) - 1 if r.step == "end" else int(r.step)
        if k >= len(self.versions):
            raise self.doc.error(f"{text!r} names step {k}, but the skeleton has "
                                 f"{len(self.versions) - 1} steps", path)
        return self.versions[k][key]

    def obj_name(self, obj: str, path: tuple[Any, ...]) -> str:
        if obj not in self.kinds:
            assert self.doc is not None
            raise self.doc.error(f"unknown object {obj!r} (the scene has "
                                 f"{', '.join(self.kinds)})", path)
        return obj

    def at_skill(self, skill: str) -> dict[str, str]:
        """The node versions just before the first ``skill`` call (its pre-condition
        nodes), or the last versions if the skeleton has none."""
        for k, calls in enumerate(self.task.steps):
            if any(c.skill == skill for c in calls):
                return self.versions[k]
        return self.versions[-1]

    def add_spec(self, c: ConstraintSpec, path: tuple[Any, ...], goal: bool) -> None:
        last = self.versions[-1]
        if isinstance(c, ApartSpec):
            self.add_energy(f"apart {c.a} {c.b}", MinDistance(c.distance, planar=False),
                            (self.ref(c.a, (*path, "a")), self.ref(c.b, (*path, "b"))),
                            c.weight, goal)
        elif isinstance(c, InBoxSpec):
            obj, box = self.obj_name(c.object, (*path, "object")), self.obj_name(c.box, path)
            lo, hi = box_region(self.scene, box, self.kinds[obj])
            self.add_energy(f"{obj} in {box}", InRegion(lo, hi), (last[obj],), c.weight, goal)
        elif isinstance(c, StruckSpec):
            h, n, b = (self.obj_name(o, path) for o in (c.hammer, c.nail, c.brick))
            at = self.at_skill("strike")
            self.add_energy("goal: strike aligned", strike_aligned(), (at[n], at[h]),
                            c.weight, goal)
            self.add_energy("goal: nail over brick", nail_over_brick(), (at[b], at[n]),
                            c.weight, goal)
        elif isinstance(c, PouredSpec):
            s, t = self.obj_name(c.source, path), self.obj_name(c.target, path)
            at = self.at_skill("pour")
            self.add_energy("goal: pour aligned", pour_aligned(self.kinds[t], self.kinds[s]),
                            (at[t], at[s]), c.weight, goal)
        elif isinstance(c, YawSpec):
            obj = self.obj_name(c.object, (*path, "object"))
            angle = self.scene.info.get("target_yaw") if c.angle == "scene" else c.angle
            if angle is None:
                assert self.doc is not None
                raise self.doc.error("the scene gives no target_yaw; set angle", path)
            self.add_energy(f"goal: {obj} yaw", YawUpright(float(angle)), (last[obj],),
                            c.weight, goal)


# ---------------------------------------------------------------------- families


def strike_aligned() -> PointOffset:
    """Hammer face 3–10 cm above the nail's top, facing down (nodes: nail, hammer)."""
    return PointOffset(KINDS["nail"].point_O("top"), KINDS["hammer"].point_O("face"),
                       (0.0, 0.0, 0.06), dir_b=KINDS["hammer"].dirs["face"],
                       target_dir=(0.0, 0.0, -1.0), slack=(0.005, 0.005, 0.03))


#: m the nail's tip is held above the brick's top before a strike (± 1 cm). At 1.5 cm, a
#: nail held a little lower in the hand than planned was carried into the brick: the arm kept
#: pressing down, the nail slid up in the fingers, and the hand sank 2.5 cm during the strike
#: while the face stopped 1 cm above the nail's top (a replayed Hammer Nail miss)
NAIL_TIP_ABOVE_BRICK = 0.025


def nail_over_brick() -> PointOffset:
    """The nail upright, its tip just above the brick's top (nodes: brick, nail)."""
    return PointOffset(KINDS["brick"].point_O("top"), KINDS["nail"].point_O("tip"),
                       (0.0, 0.0, NAIL_TIP_ABOVE_BRICK), dir_b=(0.0, 0.0, 1.0),
                       target_dir=(0.0, 0.0, 1.0),
                       slack=(0.02, 0.02, 0.01))


def pour_aligned(kind_dst: str, kind_src: str) -> PointOffset:
    """Pour's admissible family (nodes: target, source): both mugs upright, the source's opening
    10–16 cm above the target's (its base 1–7 cm above the target's rim) and 3–6.5 cm beside
    the target's axis, in any direction. Pour tilts the source so that its lip ends over the
    target's opening (radius 4.5 cm); straight above, the source would sit in the hand that
    holds the target by its rim."""
    return PointOffset(KINDS[kind_dst].point_O("opening"), KINDS[kind_src].point_O("opening"),
                       (0.0, 0.0, POUR_HEIGHT), dir_b=KINDS[kind_src].dirs["axis"],
                       target_dir=(0.0, 0.0, 1.0), slack=(0.0, 0.0, 0.03), ring=POUR_BESIDE,
                       dir_a=KINDS[kind_dst].dirs["axis"])


#: the space between the open fingers in E (inside GRIPPER_BOXES_E's finger boxes), and how
#: far some part of the grasped object reaches into it at least (the separating-axis depth).
#: The grasps that held their object through a collected Move (403-420 per kind) have it
#: 17-18 mm or more in 99% of them (median 20-26 mm); the mugs' thin handles 8 mm (5%: 14 mm):
#: the mugs kept the 10 mm all kinds had before, and are measured between the pads since
#: (GRASP_HOLD_PADS_KIND; the hammer too, since 1a67985). At 10 mm, Hammer Place's projection met a
#: hand-over grasp's hand-above-the-box condition by sliding it 4 cm up the hammer, off the
#: handle (7-9 mm deep), and it closed on nothing
FINGER_GAP_E = ((0.0, 0.0, -0.0195), (0.0145, 0.036, 0.0305))
GRASP_HOLD_DEPTH = 0.015
#: the space between the fingers' pads alone, in E: the Panda finger's collision mesh touches
#: with its last 18 mm (z_E -10.4 to 7.2 mm), 17.5 mm wide (x_E), its inner face recessed
#: further in; the gap box above reaches past the pads' corners and down to the fingers' base
FINGER_PADS_E = ((0.0, 0.0, -0.0016), (0.0088, 0.036, 0.0088))
#: kinds whose hold is measured between the pads, and how deep (m). A mug's 6 mm rim wall,
#: pinched by a hand tilted along it, met the gap box's 10 mm with a pad's corner alone: of
#: 233 Pour Cup pick grasps (12 scenes, every candidate), the 19 that slipped or stayed on
#: the table had the wall under 8 mm into the pads (17 of them under 6 mm), and none of the
#: 183 at 8 mm or more slipped; the handle grasps, none slipping, reach 7.3 mm or more in 95%.
#: The hammer: of 196 grasps executed in Hammer Place scenes 200-207 (every candidate's pick
#: and hand-over; 200-203 planned twice), the picks reaching 12 mm or more into the pads
#: slipped 0 times in 67, those under it 11 in 44; the receiving hand's 2 in 45 and 14 in
#: 40. At 15 mm into the gap, a grasp from above has 11 mm between the pads
GRASP_HOLD_PADS_KIND = {"mug_pink": 0.008, "mug_green": 0.008, "hammer": 0.012}
#: m off the middle between the fingers (along the closing axis) that a grasp may hold the
#: centre line of the part it closes on. Hand-over grasps of Hammer Place were planned a median
#: 2.8 cm across the handle: one finger touched first and the hand closed to 0-1.8 cm on an
#: edge, and the hammer slipped when the giver let go
GRASP_CENTRE_TOL = 0.01
#: |cos| to which a grasp's closing axis lies square across the part it closes on (within
#: 15 degrees; the collected grasps' roll noise is 0.1 rad): GraspClear's square_cos
GRASP_SQUARE_COS = float(np.cos(np.radians(15.0)))
#: kinds whose grasps on a bar also keep their closing axis off its long axis (GraspClear's
#: along_cos, BAR_ALONG_COS): measured on the hammer alone (see BAR_ALONG_COS), so the other
#: kinds' energies stay as they were
GRASP_ALONG_KINDS = ("hammer",)


#: the height (m) of the column above a mug's opening that a pour into it needs free
POUR_SPACE_HEIGHT = 0.20


def open_above(kind: str) -> list[tuple[np.ndarray, float]]:
    """Spheres (centres in O, radii) filling the column above a kind's opening, where a pour's
    lip and tilted body come: 2 cm spheres 3 cm apart on its axis, from 2 cm over the rim to
    POUR_SPACE_HEIGHT. A hand on the rim from above lies across it; one on the handle from
    the side does not (with the column 9 cm wide, some handle grasps whose pours succeeded
    reached into it)."""
    top = np.asarray(KINDS[kind].point_O("opening"), dtype=float)
    return [(top + [0.0, 0.0, z], 0.02) for z in np.arange(0.02, POUR_SPACE_HEIGHT + 1e-9, 0.03)]


def grasp_clear(kind: str) -> GraspClear:
    """The open gripper's boxes (gfc.skills.regrasp.GRIPPER_BOXES_E) clear of a kind's parts,
    its finger gap (for GRASP_HOLD_PADS_KIND, the space between its pads) closing on one of
    them, square across a bar (for GRASP_ALONG_KINDS, also off the bar's long axis)."""
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    hold_E, depth = ((FINGER_PADS_E, GRASP_HOLD_PADS_KIND[kind]) if kind in GRASP_HOLD_PADS_KIND
                     else (FINGER_GAP_E, GRASP_HOLD_DEPTH))
    return GraspClear(GRIPPER_BOXES_E, part_boxes_O(KINDS[kind]), 0.0, hold_E=hold_E,
                      hold_depth=depth,
                      centre_tol=GRASP_CENTRE_TOL, rings_O=part_rings_O(KINDS[kind]),
                      square_cos=GRASP_SQUARE_COS,
                      along_cos=BAR_ALONG_COS if kind in GRASP_ALONG_KINDS else None)


def grasp_clear_of_walls(X_WO: np.ndarray, box: ObjectSpec,
                         boxes_E: Sequence[tuple[Sequence[float], Sequence[float]]] | None = None
                         ) -> GraspClear:
    """The open gripper's boxes (or ``boxes_E``) clear of the walls of ``box``, for a grasp
    X_OG of an object that rests in it at X_WO: the walls in the object's frame (in W for
    X_WO the identity, on a gripper pose X_WE)."""
    from gfc.skills.place import box_walls_O
    from gfc.skills.regrasp import GRIPPER_BOXES_E

    X_OW = gm.inverse(X_WO)
    walls = [(X_OW @ box.X_WO @ X, h) for X, h in box_walls_O(box.kind)]
    return GraspClear(GRIPPER_BOXES_E if boxes_E is None else boxes_E, walls, 0.0)


#: m a footprint placed on the table keeps in from the table's edges
TABLE_EDGE_MARGIN = 0.03


def on_table_top(kind: str) -> FootprintInside:
    """The footprint of an object of ``kind`` inside the table's top, TABLE_EDGE_MARGIN in
    from its edges (node: the object)."""
    from gfc.sim.scene import TABLE_X, TABLE_Y

    centre = ((TABLE_X[0] + TABLE_X[1]) / 2, (TABLE_Y[0] + TABLE_Y[1]) / 2)
    half = ((TABLE_X[1] - TABLE_X[0]) / 2, (TABLE_Y[1] - TABLE_Y[0]) / 2)
    return FootprintInside(*footprint(kind), centre, (1.0, 0.0), half, TABLE_EDGE_MARGIN)


def footprint(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """A kind's footprint: the centre and half extents of its xy bounds in its own frame."""
    lo, hi = KINDS[kind].aabb_O()
    return (lo[:2] + hi[:2]) / 2, (hi[:2] - lo[:2]) / 2


def footprint_in_W(X_WF: np.ndarray, centre_F: tuple[float, float],
                   half_F: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A footprint given in frame F (centre, half extents) as an axis-aligned rectangle in W:
    the bounds of its turned corners (exact for a frame without yaw, else larger)."""
    corners = np.array([[centre_F[0] + sx * half_F[0], centre_F[1] + sy * half_F[1]]
                        for sx in (-1, 1) for sy in (-1, 1)])
    W = corners @ X_WF[:2, :2].T + X_WF[:2, 3]
    lo, hi = W.min(0), W.max(0)
    return (lo + hi) / 2, (hi - lo) / 2


def footprints_apart(kind_a: str, kind_b: str, margin: float) -> FootprintsApart:
    """Two kinds' footprints ``margin`` apart."""
    (ca, ha), (cb, hb) = footprint(kind_a), footprint(kind_b)
    return FootprintsApart(ca, ha, cb, hb, margin)


def box_region(scene: SceneSpec, box: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """World-frame bounds for the COM of an object of ``kind`` resting inside ``box``."""
    box_kind = scene.object(box).kind
    X_WT = support_frame(box_kind, scene.object(box).X_WO)
    ix, iy = BOX_INNER[box_kind]
    lo_O, hi_O = KINDS[kind].aabb_O()
    half = float(max(hi_O[0] - lo_O[0], hi_O[1] - lo_O[1])) / 4  # some margin, any yaw
    corners = np.array([[sx * (ix / 2 - half), sy * (iy / 2 - half), 0.0]
                        for sx in (-1, 1) for sy in (-1, 1)])
    W = corners @ X_WT[:3, :3].T + X_WT[:3, 3]
    z0 = float(X_WT[2, 3] - lo_O[2])
    return (np.array([W[:, 0].min(), W[:, 1].min(), z0 - PLACE_Z[0]]),
            np.array([W[:, 0].max(), W[:, 1].max(), z0 + PLACE_Z[1]]))


#: how far (m) a placed object's footprint keeps in from a box's inner walls, by kind: the
#: fingers that hold it must pass between them. Every collected successful placement of the
#: cube into the small box kept 2.0 cm or more (123; median 3.2 cm); the region box_region
#: gives let its centre lie 5.9 cm off the box's, its side through the wall. The hammer's
#: footprint (the bounds of its T, as the simulator's in-box test takes it) keeps 1 cm in: its
#: collected placements pass the walls in a quarter of cases, by up to 1 cm. With box_region
#: alone, Hammer Place's planned placements lay turned by up to 84 degrees, the 29 cm hammer
#: across the 20 cm box: 10 of the 28 places executed did not leave it at rest in the box.
#: With no slack, the planned footprints touched the walls (turned by 20 degrees) and 8 of
#: 40 places executed still left it tilted on one; with 1 cm, 5 of 40 (20 trials each)
BOX_PLACE_SLACK = {"cube": 0.02, "hammer": 0.01}


def footprint_inside(scene: SceneSpec, box: str, kind: str) -> FootprintInside:
    """The footprint of an object of ``kind`` inside ``box``'s inner walls, BOX_PLACE_SLACK
    in from them."""
    box_kind = scene.object(box).kind
    X_WT = support_frame(box_kind, scene.object(box).X_WO)
    centre, half = footprint(kind)
    u = X_WT[:2, 0] / np.linalg.norm(X_WT[:2, 0])
    return FootprintInside(centre, half, X_WT[:2, 3], u, np.asarray(BOX_INNER[box_kind]) / 2,
                           BOX_PLACE_SLACK[kind])


def compile_task(task: TaskSpec, scene: SceneSpec, library: ModelLibrary) -> CompiledTask:
    b = _Builder(task, scene, library)
    for calls in task.steps:
        b.add_step(calls)
    for kind in ("constraints", "goal"):
        for i, c in enumerate(getattr(task, kind)):
            b.add_spec(c, (kind, i), goal=kind == "goal")
    try:
        b.graph.validate()
    except SpecError as exc:
        raise SpecError(exc.problem, file=b.file, entry=exc.entry) from None
    return CompiledTask(task, scene, b.graph, b.bindings, b.versions, checks=b.checks)
