"""Predicates for pre-conditions and goals.

Pose-level functions take plain poses and kind names (usable planner-side, no simulator); the
``*_w`` wrappers read the live world. Frames: X_WO are COM frames (gfc.sim.objects).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gfc import geometry as gm
from gfc.geometry import Array
from gfc.sim.objects import (
    BOX_HEIGHT,
    HAMMER_BOX_INNER,
    KINDS,
    MUG_RADIUS,
    SMALL_BOX_INNER,
    WALL,
)

if TYPE_CHECKING:
    from gfc.sim.world import World

BOX_INNER = {"box": SMALL_BOX_INNER, "hammer_box": HAMMER_BOX_INNER}


def world_aabb(kind: str, X_WO: Array) -> tuple[Array, Array]:
    lo, hi = KINDS[kind].aabb_O()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    c = corners @ X_WO[:3, :3].T + X_WO[:3, 3]
    return c.min(0), c.max(0)


def support_frame(box_kind: str | None, X_Wbox: Array | None = None) -> Array:
    """X_WT of a place target: the table's frame is W (top at z = 0); a box's is the centre
    of its floor's top face, axes of the box."""
    if box_kind is None:
        return np.eye(4)
    assert X_Wbox is not None
    return X_Wbox @ gm.make((0.0, 0.0, WALL - float(KINDS[box_kind].com[2])))


def in_box(kind: str, X_WO: Array, box_kind: str, X_Wbox: Array, tol: float = 0.01) -> bool:
    """The object's footprint is inside the box's inner walls and it rests below the rim."""
    X_TO = gm.inverse(support_frame(box_kind, X_Wbox)) @ X_WO
    lo, hi = world_aabb(kind, X_TO)  # bounds in the box's floor frame
    ix, iy = BOX_INNER[box_kind]
    inside = (lo[0] > -ix / 2 - tol and hi[0] < ix / 2 + tol and lo[1] > -iy / 2 - tol
              and hi[1] < iy / 2 + tol)
    return bool(inside and lo[2] > -tol and lo[2] < BOX_HEIGHT - WALL)


def cover_pose_T(lid_kind: str, box_kind: str, yaw: float = 0.0) -> Array:
    """X_TO of a lid resting on a box's rim, centred and aligned with it (T: the box's support
    frame, see support_frame)."""
    return gm.make((0.0, 0.0, BOX_HEIGHT - WALL + KINDS[lid_kind].bottom), gm.rot_z(yaw))


def covers(kind: str, X_WO: Array, box_kind: str, X_Wbox: Array, tol: float = 0.015,
           yaw_tol: float = 0.15) -> bool:
    """A lid rests on the box's rim, centred within ``tol`` and aligned (yaw modulo π)."""
    X_TO = gm.inverse(support_frame(box_kind, X_Wbox)) @ X_WO
    ref = cover_pose_T(kind, box_kind)
    dyaw = (gm.yaw_of(X_TO) + np.pi / 2) % np.pi - np.pi / 2
    return bool(np.hypot(*X_TO[:2, 3]) < tol and abs(X_TO[2, 3] - ref[2, 3]) < 0.01
                and abs(dyaw) < yaw_tol and upright(X_TO))


def on_table(kind: str, X_WO: Array, tol: float = 0.01) -> bool:
    """Resting on the table top (its lowest point at z ≈ 0)."""
    lo, _ = world_aabb(kind, X_WO)
    return bool(abs(lo[2]) < tol)


def upright(X_WO: Array, tol: float = np.deg2rad(10)) -> bool:
    """The object's z-axis within ``tol`` of the world's."""
    return bool(np.arccos(np.clip(X_WO[2, 2], -1, 1)) < tol)


def yaw_within(X_WO: Array, target_yaw: float, tol: float) -> bool:
    d = (gm.yaw_of(X_WO) - target_yaw + np.pi) % (2 * np.pi) - np.pi
    return bool(abs(d) < tol)


def feature_point(kind: str, name: str, X_WO: Array) -> Array:
    return X_WO[:3, :3] @ KINDS[kind].point_O(name) + X_WO[:3, 3]


def feature_dir(kind: str, name: str, X_WO: Array) -> Array:
    return X_WO[:3, :3] @ np.asarray(KINDS[kind].dirs[name])


def head_aligned(X_W_hammer: Array, X_W_nail: Array, xy_tol: float = 0.02,
                 height: tuple[float, float] = (0.01, 0.15),
                 angle_tol: float = np.deg2rad(20)) -> tuple[bool, str]:
    """Strike's pre-condition: the hammer's face points down, above the nail's top."""
    face = feature_point("hammer", "face", X_W_hammer)
    normal = feature_dir("hammer", "face", X_W_hammer)
    top = feature_point("nail", "top", X_W_nail)
    dxy = float(np.linalg.norm(face[:2] - top[:2]))
    dz = float(face[2] - top[2])
    ang = float(np.arccos(np.clip(-normal[2], -1, 1)))
    if ang > angle_tol:
        return False, f"hammer face tilted {np.rad2deg(ang):.0f} deg from down"
    if dxy > xy_tol:
        return False, f"hammer face {dxy * 100:.1f} cm off the nail's axis"
    if not height[0] <= dz <= height[1]:
        return False, f"hammer face {dz * 100:.1f} cm above the nail top"
    return True, ""


def nail_over_brick(X_W_nail: Array, X_W_brick: Array, max_gap: float = 0.04) -> bool:
    """The nail stands upright with its tip over the brick's top face, within max_gap."""
    tip = feature_point("nail", "tip", X_W_nail)
    top = feature_point("brick", "top", X_W_brick)
    p = gm.inverse(X_W_brick)[:3, :3] @ (tip - X_W_brick[:3, 3])
    bx, by, _ = KINDS["brick"].parts[0].size
    inside = abs(p[0]) < bx / 2 and abs(p[1]) < by / 2
    return bool(inside and -0.005 < tip[2] - top[2] < max_gap and upright(X_W_nail, 0.35))


def pour_aligned(kind_src: str, X_W_src: Array, kind_dst: str, X_W_dst: Array,
                 xy_tol: float = 0.04, height: tuple[float, float] = (0.03, 0.2)) -> bool:
    """Pour's pre-condition: source upright-ish with its opening above the target's."""
    a = feature_point(kind_src, "opening", X_W_src)
    b = feature_point(kind_dst, "opening", X_W_dst)
    return bool(np.linalg.norm(a[:2] - b[:2]) < xy_tol + 0.06
                and height[0] <= a[2] - b[2] <= height[1] and upright(X_W_dst, 0.3))


def lip_point(kind: str, X_WO: Array, radius: float = MUG_RADIUS) -> Array:
    """The lowest point of a mug's rim (where a tilted mug pours from), in W."""
    axis = feature_dir(kind, "axis", X_WO)
    down = np.array([0.0, 0.0, -1.0])
    lip_dir = down - axis * (down @ axis)
    return feature_point(kind, "opening", X_WO) + radius * lip_dir / max(
        float(np.linalg.norm(lip_dir)), 1e-9)


def poured(kind_src: str, X_W_src: Array, kind_dst: str, X_W_dst: Array,
           radius: float = MUG_RADIUS) -> bool:
    """Source tilted past horizontal with its lip (the opening's lowest rim point) above the
    target's opening, target upright and below it."""
    axis = feature_dir(kind_src, "axis", X_W_src)
    if axis[2] > -0.05:  # not yet tilted past horizontal
        return False
    lip = lip_point(kind_src, X_W_src)
    b = feature_point(kind_dst, "opening", X_W_dst)
    return bool(np.linalg.norm(lip[:2] - b[:2]) < radius and lip[2] > b[2]
                and upright(X_W_dst, 0.3))


# ----------------------------------------------------------------------------- world wrappers
def in_box_w(world: World, obj: str, box: str) -> bool:
    return in_box(world.kinds[obj], world.object_pose(obj), world.kinds[box],
                  world.object_pose(box))


def on_table_w(world: World, obj: str) -> bool:
    return on_table(world.kinds[obj], world.object_pose(obj))


def held_by_w(world: World, obj: str, arm: str) -> bool:
    h = world.held.get(arm)
    if h is None or h.obj != obj:
        return False
    left, right = world.finger_contacts(arm, obj)
    return (left and right) or h.constraint is not None


def upright_w(world: World, obj: str, tol: float = np.deg2rad(10)) -> bool:
    return upright(world.object_pose(obj), tol)


def struck_w(world: World, nail: str = "nail") -> bool:
    """A Strike executed in this world hit the nail with the hammer head over the brick."""
    return any(e.get("event") == "struck" and e.get("nail") == nail for e in world.events)


def poured_w(world: World, src: str, dst: str) -> bool:
    return any(e.get("event") == "poured" and e.get("src") == src and e.get("dst") == dst
               for e in world.events)


def pot_yaw_w(world: World, obj: str, target_yaw: float, tol: float) -> bool:
    return yaw_within(world.object_pose(obj), target_yaw, tol) and upright_w(world, obj, 0.2)
