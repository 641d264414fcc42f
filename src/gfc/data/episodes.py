"""Executing data proposals in the simulator: one *chunk* of a model's collection.

A chunk is a fixed number of proposals of one skill model, run in one freshly built World with
its own seed, so its result depends on (model, chunk index, base seed) only — never on which
worker ran it or what ran before. Within a chunk, scenes are re-randomised by teleporting the
objects (a World build costs ~0.65 s; a layout a few ms), and the arms stay where the last skill
left them, so the gripper's pre-condition pose is as varied as a planner will see it.

Setup steps (the Pick that gives a Move or a Place something to hold, the hook for Push / Pull)
are not data of the chunk's model; they are counted as ``setup`` attempts.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from gfc import geometry as gm
from gfc.data.models import ModelKey
from gfc.geometry import Array
from gfc.sim import predicates as pr
from gfc.sim.arm import ARM_JOINTS, FINGER_JOINTS, FINGER_OPEN, HOME_Q
from gfc.sim.objects import BOX_HEIGHT, KINDS
from gfc.sim.scene import ObjectSpec, SceneSpec, in_box_pose, on_table
from gfc.sim.world import World
from gfc.skills.base import SkillOutcome, Status
from gfc.skills.move import Move
from gfc.skills.pick import Pick, top_grasp
from gfc.skills.place import Place, covering
from gfc.skills.push_pull import Pull, Push
from gfc.skills.regrasp import ReGrasp, grippers_clear

STATUSES = ("success", "type1", "type2", "type3")
SETUP_PICK_TRIES = 12
MOVES_PER_GRASP = 5
#: hand-overs happen over the strip both arms reach (world frame, m; the arms face each other)
HANDOVER_STRIP_W = ((0.35, -0.12, 0.22), (0.6, 0.12, 0.4))
HANDOVER_TRIES = 8
REGRASP_DRAWS = 128
REGRASP_FACING = 0.0
REGRASP_MAX_UP = 0.7
#: kinds handed over face to face: a cube held across two faces leaves one pair of faces
#: free, reached only from the side opposite the giver's palm (the other two sides carry the
#: giver's fingers). So the giver offers it with its approach axis pointing at the receiver
#: (HANDOVER_FACING_* below), and most receiving grasps are drawn opposite the giver's
#: (OPPOSING_SHARE). With the giver's orientation drawn as for any Move (mostly pointing
#: down), the free side was mostly underneath, out of the receiver's reach: 10% of the
#: hand-overs succeeded.
FACING_HANDOVER_KINDS = ("cube",)
#: kinds whose giver faces the receiver too (as FACING_HANDOVER_KINDS), with the receiving
#: grasps drawn as for any hand-over: the nail, held by its tip end (HELD_GRASP_DOMAIN), holds
#: its free head end out beside the giver's fingers, level with them. Offered at a Move's
#: random orientation, the free end pointed anywhere: in 24 regrasp_nail eval-skills trials
#: no sampled grasp had the receiver's wrist within reach in 10, and 11 failed with no IK
#: for the re-grasp pose
FACING_POSE_KINDS = (*FACING_HANDOVER_KINDS, "nail")
#: the giver's approach axis: the horizontal direction from its base to the receiver's,
#: turned about the vertical by up to this much (rad) and tilted down by up to the second
HANDOVER_FACING_YAW = 0.5
HANDOVER_FACING_TILT = 0.6
OPPOSING_SHARE = 0.85
#: kinds whose receiving grasps are mostly drawn from the part's top (TOP_SHARE), and for
#: which a grasp approaching downwards (the approach axis's z below -REGRASP_DOWN) passes
#: whatever its bearing: the hammer goes on into a box or onto a nail from the hand that
#: receives it, held from above. Drawn from either side, most receiving grasps came from the
#: receiver's side and closed vertically across the handle, with a finger under the handle
#: where the box's floor is.
TOP_HANDOVER_KINDS = ("hammer",)
TOP_SHARE = 0.7
REGRASP_DOWN = 0.7
BOX_KINDS = ("box", "hammer_box")


def chunk_seed(base_seed: int, model: str, chunk: int) -> int:
    """The seed of one chunk: a function of (base seed, model name, chunk index) only."""
    ss = np.random.SeedSequence([int(base_seed), zlib.crc32(model.encode()), int(chunk)])
    return int(ss.generate_state(1)[0])


@dataclass
class ChunkResult:
    model: str
    chunk: int
    seed: int
    nodes: dict[str, list[Array]]
    arm: list[int] = field(default_factory=list)
    grasp: list[Array] = field(default_factory=list)  # measured X_OG (vec9), Pick/Move only
    counts: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        """The chunk as plain arrays (the shard format, see gfc.data.store)."""
        out: dict[str, np.ndarray] = {}
        m = len(self.arm)
        for name, rows in self.nodes.items():
            dim = len(rows[0]) if rows else 0
            out[f"node/{name}"] = (np.asarray(rows, dtype=np.float64).reshape(m, -1)
                                   if rows else np.zeros((0, dim)))
        out["arm"] = np.asarray(self.arm, dtype=np.int8)
        if len(self.grasp) == m:
            out["grasp"] = np.asarray(self.grasp, dtype=np.float64).reshape(m, 9)
        return out


# --------------------------------------------------------------------------- world handling
def vec_B(world: World, arm: str, X_W: Array) -> Array:
    """A world pose as the 9-vector of the pose in ``arm``'s base frame."""
    return gm.pose_to_vec9(gm.inverse(world.X_WB[arm]) @ X_W)


def obj_B(world: World, arm: str, name: str) -> Array:
    return vec_B(world, arm, world.object_pose(name))


def ee_B(world: World, arm: str) -> Array:
    return gm.pose_to_vec9(world.X_BE(arm))


def target_B(world: World, arm: str, target: str) -> Array:
    """The place target's node: a box's object pose; the table's frame (W)."""
    X_W = np.eye(4) if target == "table" else world.object_pose(target)
    return vec_B(world, arm, X_W)


def teleport(world: World, poses: dict[str, Array]) -> None:
    for name, X in poses.items():
        p, q = gm.to_pybullet(X)
        body = world.objects[name]
        pb.resetBasePositionAndOrientation(body, p, q, physicsClientId=world.client)
        pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=world.client)


def release_hands(world: World, rng: np.random.Generator, p_home: float = 0.25) -> None:
    """Open both grippers at once, forget what they held; send an arm home with p_home."""
    for arm, body in world.arms.items():
        world.drop(arm)
        for j in FINGER_JOINTS:
            pb.resetJointState(body, j, FINGER_OPEN, physicsClientId=world.client)
        world.finger_targets[arm] = FINGER_OPEN
        if rng.random() < p_home:
            for j, v in zip(ARM_JOINTS, HOME_Q, strict=True):
                pb.resetJointState(body, j, float(v), physicsClientId=world.client)
        world.targets[arm] = world.arm_q(arm)
        world.target_vel[arm] = np.zeros(7)
    world._apply_motors()  # the motor targets must follow the teleported joints


def home_if_colliding(world: World) -> None:
    """Send home every arm whose configuration collides after a re-layout. A Pull ends with
    the gripper over the spot where the hook is laid next: from there every motion planner
    query failed ("start configuration in collision") until a layout happened to reset it."""
    ps = world.sync_planning()
    for arm, body in world.arms.items():
        if ps.free({arm: world.arm_q(arm)}, world.query((arm,))):
            continue
        for j, v in zip(ARM_JOINTS, HOME_Q, strict=True):
            pb.resetJointState(body, j, float(v), physicsClientId=world.client)
        world.targets[arm] = world.arm_q(arm)
        world.target_vel[arm] = np.zeros(7)
    world._apply_motors()


def _radius(kind: str) -> float:
    lo, hi = KINDS[kind].aabb_O()
    return float(np.hypot(*(hi - lo)[:2]) / 2)


def _free_spot(rng: np.random.Generator, kind: str, placed: list[tuple[Array, float]],
               sampler: Callable[[], Array], tries: int = 60) -> Array | None:
    r = _radius(kind)
    for _ in range(tries):
        xy = sampler()
        if all(np.linalg.norm(xy - c) > r + rc + 0.02 for c, rc in placed):
            placed.append((xy, r))
            return xy
    return None


def in_base(world: World, arm: str, lo: tuple[float, float], hi: tuple[float, float],
            rng: np.random.Generator) -> Callable[[], Array]:
    def f() -> Array:
        p = rng.uniform(lo, hi)
        return (world.X_WB[arm] @ np.array([p[0], p[1], 0.0, 1.0]))[:2]
    return f


def on_table_anywhere(rng: np.random.Generator) -> Callable[[], Array]:
    return lambda: rng.uniform((0.2, -0.85), (0.8, 0.85))


# --------------------------------------------------------------------------- scenes
def scene_for(key: ModelKey) -> SceneSpec:
    """The objects of a model's collection scenes (their poses are re-randomised per layout)."""
    if key.skill in ("push", "pull"):
        kinds = [key.tool or "hook", key.obj]
    else:
        kinds = [key.obj] + [k for k in BOX_KINDS if k != key.obj]
    objs = [ObjectSpec(k, k, on_table(k, 0.5 + 0.4 * i, 2.0 + 0.6 * i))
            for i, k in enumerate(kinds)]
    return SceneSpec(f"collect_{key.name}", 0, objs)


def layout(world: World, key: ModelKey, rng: np.random.Generator) -> str:
    """Re-randomise the scene for one proposal (or one held-object episode); returns the arm."""
    release_hands(world, rng)
    arm = str(rng.choice(list(world.arms)))
    poses: dict[str, Array] = {}
    placed: list[tuple[Array, float]] = []
    obj = key.obj
    if key.skill in ("push", "pull"):
        tool = key.tool or "hook"
        xy = _free_spot(rng, tool, placed, in_base(world, arm, (0.3, -0.3), (0.42, 0.3), rng))
        poses[tool] = on_table(tool, *xy, yaw=rng.uniform(-0.5, 0.5))  # type: ignore[misc]
        xy = _free_spot(rng, obj, placed, in_base(world, arm, (0.4, -0.35), (0.7, 0.35), rng))
        poses[obj] = on_table(obj, *(xy if xy is not None else (0.6, 2.0)),
                              yaw=rng.uniform(-np.pi, np.pi))
        teleport(world, poses)
        home_if_colliding(world)
        world.settle(30)
        return arm
    near = in_base(world, arm, (0.3, -0.5), (0.7, 0.5), rng)
    target = key.target if key.skill == "place" else None
    if target in BOX_KINDS:  # the target box within the arm's reach
        xy = _free_spot(rng, target, placed,
                        in_base(world, arm, (0.35, -0.4), (0.65, 0.4), rng))
        poses[target] = on_table(target, *xy, yaw=rng.uniform(-np.pi, np.pi))  # type: ignore
    container = None
    if key.skill == "pick":
        u = rng.random()
        if obj == "hammer" and u < 0.4 or obj == "lid" and u < 0.4:
            container = "hammer_box"
        elif obj == "cube" and u < 0.3:
            container = "box"
    if container is not None:
        xy = _free_spot(rng, container, placed, near)
        X_box = on_table(container, *xy, yaw=rng.uniform(-np.pi, np.pi))  # type: ignore
        poses[container] = X_box
        if obj == "lid":
            lid_z = BOX_HEIGHT - float(KINDS[container].com[2]) + KINDS["lid"].bottom
            poses[obj] = X_box @ gm.make((0, 0, lid_z), gm.rot_z(rng.choice([0.0, np.pi])))
        else:
            poses[obj] = in_box_pose(obj, X_box, rng.uniform(-0.01, 0.01),
                                     rng.uniform(-0.01, 0.01),
                                     yaw=float(rng.choice([0.0, np.pi])) if obj == "hammer"
                                     else rng.uniform(-np.pi, np.pi), box_kind=container)
    else:
        xy = _free_spot(rng, obj, placed, near)
        if xy is None:
            xy = near()
        poses[obj] = on_table(obj, *xy, yaw=rng.uniform(-np.pi, np.pi))
    for k in BOX_KINDS:
        if k in world.objects and k not in poses:
            xy = _free_spot(rng, k, placed, on_table_anywhere(rng))
            poses[k] = on_table(k, *(xy if xy is not None else (0.6, 2.0 + len(poses))),
                                yaw=rng.uniform(-np.pi, np.pi))
    teleport(world, poses)
    world.settle(30)
    return arm


# --------------------------------------------------------------------------- proposals
def propose_place(world: World, arm: str, obj: str, target: str,
                  rng: np.random.Generator) -> Array:
    """X_TO: the held object's current tilt, a new yaw, a spot in the target's support frame.

    Table: anywhere in front of the acting arm (B: x 0.25–0.75 m, |y| ≤ 0.6 m); a box: within
    the inner third, the object's yaw aligned with the box (hammer along the long side); a lid
    on a box: on the rim, near the centre, aligned with the box (either way round).
    """
    kind = world.kinds[obj]
    if target != "table" and covering(kind, world.kinds[target]):
        X_TO = pr.cover_pose_T(kind, world.kinds[target],
                               float(rng.choice([0.0, np.pi])) + rng.normal(0.0, 0.04))
        X_TO[:2, 3] = rng.normal(0.0, 0.006, 2)
        X_TO[2, 3] += rng.uniform(0.003, 0.012)
        return X_TO
    X_WO = world.object_pose(obj)
    R_flat = gm.rot_z(-gm.yaw_of(X_WO)) @ X_WO[:3, :3]
    if target == "table":
        p_B = rng.uniform((0.25, -0.6), (0.75, 0.6))
        xy = (world.X_WB[arm] @ np.array([p_B[0], p_B[1], 0.0, 1.0]))[:2]
        yaw = rng.uniform(-np.pi, np.pi)
    else:
        ix, iy = pr.BOX_INNER[world.kinds[target]]
        xy = rng.uniform((-ix / 6, -iy / 6), (ix / 6, iy / 6))
        turns = (0.0, np.pi) if kind == "hammer" else (0.0, np.pi / 2, np.pi, -np.pi / 2)
        yaw = float(rng.choice(turns)) + rng.normal(0.0, 0.08)
    # in T (z up for every target): a heading ``yaw`` about T's z, then upright (70%; the
    # gripper turns to make up for its grasp's tilt) or the object's current tilt in hand
    R_T = gm.rot_z(yaw) @ (np.eye(3) if rng.random() < 0.7 else R_flat)
    lo, hi = pr.world_aabb(kind, gm.make((0.0, 0.0, 0.0), R_T))
    centre = (lo + hi) / 2  # the object's footprint, not its COM, goes to the chosen spot
    X_TO = gm.make((xy[0] - centre[0], xy[1] - centre[1], -lo[2] + rng.uniform(0.003, 0.012)),
                   R_T)
    return X_TO


MAX_GRASP_WIDTH = 0.075  # the Panda opens 8 cm
BROAD_PICK = 0.15  # share of Pick proposals drawn from Pick.propose (anywhere in the bounds)
#: kinds whose parts are solid, so a grasp may come from below or from the side (a mug's or a
#: pot's walls are grasped at the rim only)
SOLID_KINDS = ("cube", "hammer", "nail", "lid", "hook")
#: extra weight of a part in the choice of where to grasp, on top of its length: a pot is
#: carried by two hands at its handles (two hands on its rim collide over its centre), and
#: by length the handles get one grasp in ten; a mug is held by its handle, which leaves its
#: opening free and holds when it is tilted (at 12, 31% of the proposals and 23% of the
#: successes were on the handle, and the models sampled it about one time in five; at 60,
#: 60% and 52-56%)
PART_WEIGHT = {("pot", "handle"): 6.0, ("mug_pink", "handle"): 60.0,
               ("mug_green", "handle"): 60.0, ("nail", "shaft"): 20.0}
#: how a scene's object is held before a skill that acts on it held (Move, Place: one hand;
#: ReGrasp: the giver), by (skill, kind): keyword limits of propose_grasp. The pot in one hand
#: by the rim, not a handle: across a handle the fingers close along the axis the pot's weight
#: turns it about (13 cm out), and in eval-skills (place_pot_table, 29 trials) 10 of 19
#: handle grasps turned 0.17-0.36 rad in the fingers on the carry, 0 of 10 rim grasps did. A
#: nail handed over is held by its shaft's tip end (the third of it nearest the tip), leaving
#: room for a second hand: in 9 regrasp_nail scenes, a giver holding the shaft within 3 cm
#: of the centre of mass (6 scenes) left 0-6 of 256 receiving proposals clear of its hand
#: (the open grippers' boxes), one 4.4 cm towards the tip 29 and two at the head 63 and 69.
HELD_GRASP_DOMAIN: dict[tuple[str, str], dict[str, Any]] = {
    ("move", "pot"): {"skip_parts": ("handle",), "broad": False},
    ("place", "pot"): {"skip_parts": ("handle",), "broad": False},
    ("regrasp", "nail"): {"skip_parts": ("head",), "bar_span": (0.0, 0.3), "broad": False},
}
#: a part no wider than this across both horizontal sides and taller than wide is a vertical
#: bar (a mug's handle): grasped from outside, fingers closing across it
BAR_WIDTH = 0.02


#: rad a grasp on a bar on the object's axis (the nail's shaft) is pitched down at most: the
#: hand then stays level, so that it can hold the nail near its middle and below its top
#: (Strike's pre-condition). Pitched by up to 45 degrees, as at a mug's handle, the hand
#: stood higher behind the grasp, and the planned nail grasps that kept it below the top sat
#: 2.3 cm above the tip, 5.6 cm under the centre of mass: the nail turned in the fingers in
#: 5 of 12 Hammer Nail carries
ON_AXIS_PITCH = np.pi / 12


def is_bar(part: Any) -> bool:
    return part.shape == "box" and max(part.size[:2]) <= BAR_WIDTH and \
        part.size[2] > max(part.size[:2])


def propose_bar_grasp(kind: str, part: Any, rng: np.random.Generator,
                      span: tuple[float, float] = (0.0, 1.0)) -> Array:
    """X_OG on a vertical bar: the gripper comes from outside the object (along the horizontal
    direction from the object's axis to the bar), level or pitched down by up to 45°, fingers
    closing across the bar, the grasp frame 2-8 mm outside the bar's centre (the fingertips
    reach 1.1 cm past it, and a mug's wall is 1.1 cm behind its handle), anywhere along it.
    Away from the rim, so that the opening stays free, and firm when the object is tilted.
    A bar on the object's own axis (a nail's shaft) is approached from a random side: held
    there, below its head, the nail leaves its top free for a hammer to strike. ``span``: the
    stretch of the bar's usable length grasped, as fractions from its low end (its -z)."""
    k = KINDS[kind]
    X_OP = k.part_pose_O(part)
    c = X_OP[:3, 3]
    on_axis = float(np.linalg.norm(c[:2])) < 1e-6
    if on_axis:                                # a bar on the object's axis (a nail's shaft):
        t = rng.uniform(-np.pi, np.pi)         # from any side
        u = np.array([np.cos(t), np.sin(t)])
    else:
        u = c[:2] / float(np.linalg.norm(c[:2]))                    # outward, horizontal
    half = max(part.size[2] / 2 - 0.012, 0.0)
    p = c + np.array([u[0], u[1], 0.0]) * rng.uniform(0.002, 0.008)
    p[2] += rng.uniform(-half + 2 * half * span[0], -half + 2 * half * span[1])
    a = -np.array([u[0], u[1], 0.0])                                # approach: inward
    y = np.array([-u[1], u[0], 0.0])                                # fingers: across the bar
    R = np.column_stack([np.cross(y, a), y, a])
    pitch = rng.uniform(0.0, ON_AXIS_PITCH if on_axis else np.pi / 4)   # from above-outside
    R = Rotation.from_rotvec(-pitch * y).as_matrix() @ R
    R = R @ gm.rot_z(float(rng.choice([0.0, np.pi])) + rng.normal(0.0, 0.08))
    return gm.make(p, R)


def propose_grasp(kind: str, rng: np.random.Generator, *, sides: bool = False,
                  skip_parts: tuple[str, ...] = (), broad: bool = True,
                  bar_span: tuple[float, float] = (0.0, 1.0)) -> Array:
    """X_OG around the object: a top-down grasp across a graspable part, anywhere along it.

    A part is graspable if one horizontal side fits between the fingers; parts are chosen by
    length (so a hammer's grasps spread over the whole handle, with some on the head) times
    PART_WEIGHT; the
    fingers close across the narrow side (or either side of a small part), at a random point
    along the long side, 6 mm to 2.5 cm inside the face they approach, with a little yaw and
    tilt noise. ``sides`` (an object held mid-air, at a hand-over): either closing direction,
    and for SOLID_KINDS the grasp rolled about the part's long axis, to approach from below or
    from either side. A share
    ``BROAD_PICK`` comes from Pick.propose instead (top-down or sideways, anywhere).
    ``skip_parts`` (part names, their +-xyz suffix dropped): parts not to grasp; ``broad``:
    False, no broad share; ``bar_span``: where along a bar's usable length it is grasped, as
    fractions from its low end (see HELD_GRASP_DOMAIN).
    """
    k = KINDS[kind]
    parts = [p for p in k.parts if p.shape == "box" and min(p.size[:2]) <= MAX_GRASP_WIDTH
             and p.name.rstrip("+-xyz") not in skip_parts]
    if not parts or (broad and rng.random() < BROAD_PICK):
        return Pick.propose(kind, rng)
    w = np.array([max(p.size[:2]) * PART_WEIGHT.get((kind, p.name.rstrip("+-xyz")), 1.0)
                  for p in parts])
    part = parts[int(rng.choice(len(parts), p=w / w.sum()))]
    if is_bar(part):
        return propose_bar_grasp(kind, part, rng, span=bar_span)
    X_OP = k.part_pose_O(part)
    sx, sy, sz = part.size
    axes = [i for i in (0, 1) if part.size[i] <= MAX_GRASP_WIDTH]
    if len(axes) == 2 and rng.random() < 0.7 and not sides:   # sides: the other hand may
        axes = [0 if sx <= sy else 1]                           # hold it across either one
    close = int(rng.choice(axes))
    along = 1 - close
    roll = 0.0
    if sides and kind in SOLID_KINDS:
        rolls = [0.0, np.pi] + ([np.pi / 2, -np.pi / 2] if sz <= MAX_GRASP_WIDTH else [])
        roll = float(rng.choice(rolls)) + rng.normal(0.0, 0.1)
    face = sz if abs(np.sin(roll)) < 0.5 else part.size[close]   # extent along the approach
    p = np.zeros(3)
    half = max(part.size[along] / 2 - 0.012, 0.0)
    p[along] = rng.uniform(-half, half)
    p[close] = rng.normal(0.0, 0.003)
    p[2] = face / 2 - rng.uniform(0.006, max(0.007, min(0.6 * face, 0.025)))
    # fingers travel along E's y: along the part's x -> yaw -90°, along its y -> yaw 0
    yaw = (-np.pi / 2 if close == 0 else 0.0) + float(rng.choice([0.0, np.pi])) \
        + rng.normal(0.0, 0.12)
    R_PE = gm.rot_z(yaw) @ gm.rot_x(np.pi) @ gm.rot_y(rng.normal(0.0, 0.08))
    R_roll = gm.rot_x(roll) if along == 0 else gm.rot_y(roll)   # about the long axis
    return X_OP @ gm.make(np.zeros(3), R_roll) @ gm.make(p, R_PE)


#: where the hook's frame O (its centre of mass, 4.4 cm along the handle from its middle) goes
#: relative to the object, in the radial frame through the object (u outward from the base, n
#: to its left), m: O at c - back u - side n. The hook's bar lies 10.5 cm along u from O and
#: spans n from -2.5 to +9.5 cm; the handle lies along n = -1.4 cm; a cube reaches up to 3.2
#: cm from its centre (turned 45 degrees). Push: the bar's centre 5-7 cm behind the cube's,
#: Pull: 5-7.5 cm beyond it, so that it clears a cube at any yaw by at least 6 mm and still
#: moves it by more than r / 3; the handle passes beside the cube, the cube's centre within
#: the bar's span. (The earlier windows put a third of the Pull proposals into the cube.)
HOOK_BACK = {1.0: (0.155, 0.175), -1.0: (0.03, 0.055)}
HOOK_SIDE = (0.035, 0.06)
HOOK_R = (0.08, 0.22)
HOOK_YAW_NOISE = 0.06
#: a Pull ends with the hook's frame at least this far from the base (m): the handle reaches
#: 20 cm behind it, and longer pulls drove it into the arm's own base
PULL_END_FROM_BASE = 0.3


def propose_hook(cube_B: Array, direction: float, rng: np.random.Generator) -> Array:
    """(x, y, r, θ) near the object: the hook's bar just before (Push) / beyond (Pull) it.

    Every proposal is aimed at the object (see HOOK_BACK): the skill's data is where a push or
    pull works, and a model conditioned on the object's pose has to learn only that relation.
    """
    c = cube_B[:2]
    th = float(np.arctan2(c[1], c[0]))
    u, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    back = rng.uniform(*HOOK_BACK[1.0 if direction > 0 else -1.0])
    p = c - u * back - n * rng.uniform(*HOOK_SIDE)
    r_lo, r_hi = HOOK_R
    if direction < 0:
        r_hi = max(min(r_hi, float(np.linalg.norm(p)) - PULL_END_FROM_BASE), 0.02)
        r_lo = min(r_lo, r_hi)
    return np.array([p[0], p[1], rng.uniform(r_lo, r_hi), th + rng.normal(0.0, HOOK_YAW_NOISE)])


def facing_rotation(world: World, giver: str, rng: np.random.Generator) -> Array:
    """R_WE of a giver offering an object to the other arm: its approach axis (E's z) the
    horizontal direction from its base towards the receiver's, turned about the vertical by
    up to HANDOVER_FACING_YAW and tilted down by up to HANDOVER_FACING_TILT, rolled about
    that axis at random."""
    v = world.X_WB[world.other(giver)][:3, 3] - world.X_WB[giver][:3, 3]
    v[2] = 0.0
    yaw = float(np.arctan2(v[1], v[0])) + rng.uniform(-HANDOVER_FACING_YAW, HANDOVER_FACING_YAW)
    tilt = rng.uniform(0.0, HANDOVER_FACING_TILT)
    z = np.array([np.cos(yaw) * np.cos(tilt), np.sin(yaw) * np.cos(tilt), -np.sin(tilt)])
    a = np.array([0.0, 0.0, 1.0]) - z[2] * z       # a unit vector normal to z, then rolled
    x = a / np.linalg.norm(a)
    x = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi) * z).as_matrix() @ x
    return np.column_stack([x, np.cross(z, x), z])


def propose_opposing_grasp(kind: str, X_OE_giver: Array, rng: np.random.Generator) -> Array:
    """X_OG of a box-shaped object held by another gripper (``X_OE_giver``, in O): facing the
    giver (approach axis opposite its approach), the fingers closing across the giver's
    (along its x, over the faces its fingers leave free), the grasp frame 6 mm to 2 cm inside
    the face it approaches and level with the giver's across its fingers, the approach tilted
    a little towards the receiver's fingers. Drawn in the giver's frame, not snapped to the
    object's faces, and with no turn that swings a finger towards the giver's: the open
    fingers' boxes of the two grippers keep 2 cm apart (grippers_clear) with 1.5 mm to spare."""
    size = np.asarray(KINDS[kind].parts[0].size, dtype=float)
    X_g = np.asarray(X_OE_giver)
    b = int(np.argmax(np.abs(X_g[:3, 2])))             # the object's axis nearest the approach
    x_g, y_g, z_g = X_g[:3, 0], X_g[:3, 1], X_g[:3, 2]
    z = -z_g
    y = x_g * float(rng.choice([-1.0, 1.0]))
    R = np.column_stack([np.cross(y, z), y, z]) @ gm.rot_x(rng.normal(0.0, 0.1))
    p = -z * (size[b] / 2 - rng.uniform(0.006, 0.02)) + y_g * float(y_g @ X_g[:3, 3]) \
        + x_g * rng.normal(0.0, 0.002)
    return gm.make(p, R)


def hook_grasp(rng: np.random.Generator) -> Array:
    return top_grasp(0.0, rng.normal(0.0, 0.15), x=rng.uniform(-0.15, -0.06))


# --------------------------------------------------------------------------- one chunk
class _Chunk:
    def __init__(self, key: ModelKey, chunk: int, seed: int, hold: str = "friction") -> None:
        self.key = key
        self.rng = np.random.default_rng(seed)
        self.res = ChunkResult(key.name, chunk, seed, {n: [] for n in key.node_names})
        self.res.counts = {s: 0 for s in STATUSES} | {"attempts": 0, "setup_attempts": 0,
                                                      "setup_failures": 0}
        self.world = World(scene_for(key), seed=int(self.rng.integers(1 << 31)), hold=hold)

    def count(self, o: SkillOutcome) -> None:
        c = self.res.counts
        c["attempts"] += 1
        c[o.status.value] += 1
        if not o.ok:
            why = f"{o.status.value}: {o.reason.split('(')[0].strip()[:60]}"
            self.res.reasons[why] = self.res.reasons.get(why, 0) + 1

    def record(self, arm: str, values: dict[str, Array], grasp: Array | None = None) -> None:
        for n in self.key.node_names:
            self.res.nodes[n].append(np.asarray(values[n], dtype=float))
        self.res.arm.append(0 if arm == "left" else 1)
        if grasp is not None:
            self.res.grasp.append(grasp)

    def setup_pick(self, arm: str, obj: str, grasp: Callable[[], Array]) -> bool:
        for _ in range(SETUP_PICK_TRIES):
            self.res.counts["setup_attempts"] += 1
            o = Pick.execute(self.world, arm, obj, grasp())
            if o.ok:
                return True
            self.res.counts["setup_failures"] += 1
            why = f"setup {o.status.value}: {o.reason.split('(')[0].strip()[:60]}"
            self.res.reasons[why] = self.res.reasons.get(why, 0) + 1
            if self.world.held[arm] is not None or not pr.on_table_w(self.world, obj) \
                    and not self._in_some_box(obj):
                return False
        return False

    def _in_some_box(self, obj: str) -> bool:
        w = self.world
        return any(pr.in_box_w(w, obj, b) for b in BOX_KINDS if b in w.objects and b != obj)

    def measured_grasp(self, arm: str) -> Array:
        h = self.world.held[arm]
        assert h is not None
        return gm.pose_to_vec9(gm.inverse(h.X_EO))

    def free(self, arm: str) -> bool:
        """Whether the arm (and what it holds) is clear of everything where it stands."""
        w = self.world
        return w.sync_planning().free({arm: w.arm_q(arm)}, w.query((arm,)))

    def holds(self, arm: str, obj: str) -> bool:
        h = self.world.held[arm]
        return h is not None and h.obj == obj and not self.world.grip_check(arm)

    # -- per skill
    def run_pick(self, attempts: int) -> None:
        w, key, obj = self.world, self.key, self.key.obj
        kind = w.kinds[obj]
        for _ in range(attempts):
            arm = layout(w, key, self.rng)
            pre = {"pre_obj": obj_B(w, arm, obj), "pre_ee": ee_B(w, arm)}
            X_OG = propose_grasp(kind, self.rng)
            o = Pick.execute(w, arm, obj, X_OG)
            self.count(o)
            if o.ok:
                self.record(arm, pre | {"action": gm.pose_to_vec9(X_OG),
                                        "effect_obj": obj_B(w, arm, obj),
                                        "effect_ee": ee_B(w, arm)}, self.measured_grasp(arm))

    def _grasp_sampler(self, kind: str) -> Callable[[], Array]:
        """The grasp a scene's object is picked up by before the skill under collection (or
        evaluation) acts on it held: the Pick proposal, within HELD_GRASP_DOMAIN's limits."""
        dom = HELD_GRASP_DOMAIN.get((self.key.skill, kind), {})
        return lambda: propose_grasp(kind, self.rng, **dom)

    def run_move(self, attempts: int) -> None:
        w, key, obj = self.world, self.key, self.key.obj
        arm, moves = "left", 0
        done = 0
        while done < attempts:
            if not self.holds(arm, obj) or moves >= MOVES_PER_GRASP:
                arm = layout(w, key, self.rng)
                moves = 0
                if not self.setup_pick(arm, obj, self._grasp_sampler(w.kinds[obj])):
                    done += 1  # a scene where no grasp worked still uses up the budget
                    continue
            pre = {"pre_obj": obj_B(w, arm, obj), "pre_ee": ee_B(w, arm)}
            X_BE = Move.propose(self.rng)
            o = Move.execute(w, arm, X_BE)
            self.count(o)
            done += 1
            if o.ok:
                moves += 1
                self.record(arm, pre | {"action": gm.pose_to_vec9(X_BE),
                                        "effect_obj": obj_B(w, arm, obj),
                                        "effect_ee": ee_B(w, arm)}, self.measured_grasp(arm))

    def run_place(self, attempts: int) -> None:
        w, key, obj = self.world, self.key, self.key.obj
        target = key.target or "table"
        arm = "left"
        done = 0
        while done < attempts:
            if not self.holds(arm, obj):
                arm = layout(w, key, self.rng)
                if not self.setup_pick(arm, obj, self._grasp_sampler(w.kinds[obj])):
                    done += 1
                    continue
            pre = {"pre_obj": obj_B(w, arm, obj), "pre_ee": ee_B(w, arm),
                   "pre_target": target_B(w, arm, target)}
            X_TO = propose_place(w, arm, obj, target, self.rng)
            o = Place.execute(w, arm, obj, target, X_TO)
            self.count(o)
            done += 1
            if o.ok:
                self.record(arm, pre | {"action": gm.pose_to_vec9(X_TO),
                                        "effect_obj": obj_B(w, arm, obj),
                                        "effect_ee": ee_B(w, arm)})

    def run_hook(self, attempts: int) -> None:
        w, key, obj = self.world, self.key, self.key.obj
        tool = key.tool or "hook"
        skill = Push if key.skill == "push" else Pull
        arm = "left"
        done = 0
        while done < attempts:
            if not self.holds(arm, tool) or not self.free(arm):
                arm = layout(w, key, self.rng)
                if not self.setup_pick(arm, tool, lambda: hook_grasp(self.rng)):
                    done += 1
                    continue
            else:  # a new spot for the object, away from the hook
                hook_xy = gm.position(w.object_pose(tool))[:2]
                placed = [(hook_xy, _radius(tool))]
                xy = _free_spot(self.rng, obj, placed,
                                in_base(w, arm, (0.4, -0.35), (0.7, 0.35), self.rng))
                if xy is not None:
                    teleport(w, {obj: on_table(obj, *xy, yaw=self.rng.uniform(-np.pi, np.pi))})
                    w.settle(30)
            pre = {"pre_tool": obj_B(w, arm, tool), "pre_obj": obj_B(w, arm, obj),
                   "pre_ee": ee_B(w, arm)}
            X_BO = gm.inverse(w.X_WB[arm]) @ w.object_pose(obj)
            params = propose_hook(X_BO[:3, 3], skill.direction, self.rng)
            o = skill.execute(w, arm, tool, obj, params)
            self.count(o)
            done += 1
            if o.ok:
                self.record(arm, pre | {"action": params,
                                        "effect_tool": obj_B(w, arm, tool),
                                        "effect_obj": obj_B(w, arm, obj),
                                        "effect_ee": ee_B(w, arm)})


    def handover_pose(self, giver: str, obj: str) -> bool:
        """The giver moves ``obj`` to a pose over the strip both arms reach (for
        FACING_POSE_KINDS facing the receiver, see facing_rotation)."""
        w = self.world
        facing = w.kinds[obj] in FACING_POSE_KINDS
        for _ in range(HANDOVER_TRIES):
            R = facing_rotation(w, giver, self.rng) if facing else \
                Move.propose(self.rng)[:3, :3]
            X_WE = gm.make(self.rng.uniform(*HANDOVER_STRIP_W), R)
            if Move.execute(w, giver, gm.inverse(w.X_WB[giver]) @ X_WE).ok:
                return True
            if not self.holds(giver, obj):
                return False
        return False

    def propose_regrasp(self, receiver: str, obj: str) -> Array:
        """A grasp proposal whose open gripper keeps clear of the giver's and that the receiver
        can reach: approaching from its own side (the approach axis along the horizontal
        direction from its base to the object by more than REGRASP_FACING) and not steeply
        upwards; for TOP_HANDOVER_KINDS, drawn from the part's top with TOP_SHARE, and
        approaching downwards will do too. The first of REGRASP_DRAWS that does, else the
        first clear one, else the last drawn."""
        w = self.world
        X_WO, X_WE_giver = w.object_pose(obj), w.ee_pose(w.other(receiver))
        u = gm.position(X_WO) - w.X_WB[receiver][:3, 3]
        u[2] = 0.0
        u /= max(float(np.linalg.norm(u)), 1e-9)
        clear = None
        kind = w.kinds[obj]
        from_top = kind in TOP_HANDOVER_KINDS
        for _ in range(REGRASP_DRAWS):
            if kind in FACING_HANDOVER_KINDS and self.rng.random() < OPPOSING_SHARE:
                X_OG = propose_opposing_grasp(kind, gm.inverse(X_WO) @ X_WE_giver, self.rng)
            else:
                top = from_top and self.rng.random() < TOP_SHARE
                X_OG = propose_grasp(kind, self.rng, sides=not top)
            if grippers_clear(X_WO @ X_OG, X_WE_giver):
                a_W = X_WO[:3, :3] @ X_OG[:3, 2]          # the approach axis in W
                down = from_top and a_W[2] < -REGRASP_DOWN
                if (down or float(a_W @ u) > REGRASP_FACING) and a_W[2] < REGRASP_MAX_UP:
                    return X_OG
                clear = X_OG if clear is None else clear
        return clear if clear is not None else X_OG

    def run_regrasp(self, attempts: int) -> None:
        """Real hand-overs: the giver holds the object over the shared strip, the receiver
        grasps it with a proposal clear of the giver's gripper, the giver lets go. A success
        hands the roles over, so the next attempt starts from the object in the other hand."""
        w, key, obj = self.world, self.key, self.key.obj
        giver = "left"
        done = 0
        while done < attempts:
            if not self.holds(giver, obj):
                giver = layout(w, key, self.rng)
                if not self.setup_pick(giver, obj, self._grasp_sampler(w.kinds[obj])):
                    done += 1
                    continue
            if not self.handover_pose(giver, obj):
                done += 1
                continue
            receiver = w.other(giver)
            pre = {"pre_obj": obj_B(w, receiver, obj),
                   "pre_other_ee": vec_B(w, receiver, w.ee_pose(giver))}
            X_OG = self.propose_regrasp(receiver, obj)
            o = ReGrasp.execute(w, receiver, obj, X_OG)
            self.count(o)
            done += 1
            if o.ok:
                self.record(receiver, pre | {"action": gm.pose_to_vec9(X_OG),
                                             "effect_ee": ee_B(w, receiver)},
                            self.measured_grasp(receiver))
                giver = receiver


def run_chunk(key: ModelKey, chunk: int, seed: int, attempts: int) -> ChunkResult:
    """Execute ``attempts`` proposals of ``key``'s skill; keep the successful transitions."""
    t0 = time.perf_counter()
    c = _Chunk(key, chunk, seed)
    try:
        run = {"pick": c.run_pick, "move": c.run_move, "place": c.run_place,
               "push": c.run_hook, "pull": c.run_hook, "regrasp": c.run_regrasp}[key.skill]
        run(attempts)
    finally:
        c.world.close()
    c.res.seconds = time.perf_counter() - t0
    return c.res


def status_names() -> tuple[str, ...]:
    return tuple(s.value for s in Status)
