"""Spatial factors over pose nodes (S3): energies d(x) whose score is −w ∇d.

Every pose node is a 9-vector [p / POS_SCALE, r1, r2] (gfc.geometry.pose_to_vec9): positions in
the fixed normalised unit, rotations as the first two columns of R. Energies are smooth and
squared, so the sampler's annealing w / (1 + n w σ²) keeps explicit steps stable.

The FixedTransform family of S3 appears here in the form the tasks need: the distance between
a transform and the *closest* member of a family — "a point of B at an offset from a point of A,
with a direction of B along a given world direction, any rotation about it" — is the Cartesian
distance of the points plus the rotation distance of the directions. Rotation distances are
Frobenius distances between rotation matrices (‖R₁ − R₂‖²_F = 8 (1 − ⟨q₁, q₂⟩²) for unit
quaternions q₁, q₂, the quaternion distance, without its sign ambiguity).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch

from gfc.geometry import POS_SCALE


def vec9_to_pR(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 9) -> positions (N, 3) in metres and rotations (N, 3, 3), by Gram–Schmidt."""
    p = v[:, :3] * POS_SCALE
    a, b = v[:, 3:6], v[:, 6:9]
    b1 = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    b2 = b - (b1 * b).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    b3 = torch.cross(b1, b2, dim=-1)
    return p, torch.stack([b1, b2, b3], dim=-1)


def _t(x: Sequence[float] | float | torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(x, dtype=like.dtype)


def _rotate(R: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """R v for rotations R (N, 3, 3) and a vector v (3,) shared by all rows or one per row
    (N, 3) -> (N, 3)."""
    return R @ v if v.ndim == 1 else (R @ v.unsqueeze(-1)).squeeze(-1)


Poses = Sequence[tuple[torch.Tensor, torch.Tensor]]


def _per_row(values: Sequence[object], rows: int) -> torch.Tensor:
    """Members' values (numbers or equal-length tuples), each repeated for ``rows`` rows: the
    member-major order of a stacked batch."""
    return torch.tensor(values, dtype=torch.float64).repeat_interleave(rows, dim=0)


def _stack_padded(rows: Sequence[torch.Tensor], fill: torch.Tensor, repeat: int
                  ) -> torch.Tensor:
    """Members' sets (each (S_i, ...)) stacked to (M, S, ...), padded to the largest S with
    ``fill`` (one element's value), each member's set repeated for ``repeat`` rows."""
    S = max(int(r.shape[0]) for r in rows)
    fill = fill.to(torch.float64)
    out = torch.stack([torch.cat([r.to(torch.float64),
                                  fill.expand(S - int(r.shape[0]), *fill.shape)]) for r in rows])
    return out.repeat_interleave(repeat, dim=0)


class _PoseEnergy:
    """Base: ``n`` pose nodes of 9 dims each; ``energy`` receives (N, 9n), ``energy_poses``
    the nodes' (positions (N, 3) in metres, rotations (N, 3, 3)).

    ``row_params`` names the numeric parameters (floats or float tuples) that may differ
    between terms evaluated in one batch: :meth:`stacked` turns them into one row each, so
    that the sampler evaluates, e.g., every reach limit of a plan, left and right shoulder
    alike, in one call.
    """

    n_nodes = 1
    row_params: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.node_dims = (9,) * self.n_nodes

    def poses(self, x: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return [vec9_to_pR(x[:, 9 * i: 9 * i + 9]) for i in range(self.n_nodes)]

    def energy(self, x: torch.Tensor) -> torch.Tensor:
        return self.energy_poses(self.poses(x))

    def energy_poses(self, poses: Poses) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def stacked(self, members: Sequence[_PoseEnergy], rows: int) -> _PoseEnergy:
        """This energy with each row parameter replaced by a tensor holding ``members[i]``'s
        value in rows [i·rows, (i+1)·rows) — the member-major order of a batch of ``rows``
        candidates per member. Members must differ from this energy in row parameters only."""
        out = copy.copy(self)
        for name in self.row_params:
            setattr(out, name, _per_row([getattr(m, name) for m in members], rows))
        return out


def _unit_sq(p: torch.Tensor) -> torch.Tensor:
    """Squared norm of a metric displacement, in the normalised position unit."""
    return ((p / POS_SCALE) ** 2).sum(-1)


class PointOffset(_PoseEnergy):
    """Point ``point_b`` of B at ``offset`` (world frame) from point ``point_a`` of A, and
    optionally B's direction ``dir_b`` along world ``target_dir`` (any rotation about it).

    Strike's Aligned family (the hammer face above the nail's top, pointing down) and Pour's
    admissible family (the source opening above the target's) are of this form.
    """

    n_nodes = 2

    def __init__(self, point_a: Sequence[float], point_b: Sequence[float],
                 offset: Sequence[float], *, dir_b: Sequence[float] | None = None,
                 target_dir: Sequence[float] | None = None, rot_weight: float = 1.0,
                 slack: Sequence[float] = (0.0, 0.0, 0.0),
                 ring: tuple[float, float] | None = None,
                 dir_a: Sequence[float] | None = None) -> None:
        super().__init__()
        self.dir_a = dir_a   # A's direction along world +z too (the target mug upright)
        self.point_a, self.point_b, self.offset = point_a, point_b, offset
        self.dir_b, self.target_dir, self.rot_weight = dir_b, target_dir, rot_weight
        self.slack = slack   # per-axis dead zone (m): members of the family within it cost 0
        #: (lo, hi) m: the horizontal offset may point anywhere, its length within [lo, hi]
        #: (then ``offset`` and ``slack`` act on the height only)
        self.ring = ring

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa, Ra), (pb, Rb) = poses
        x = pa
        fa = pa + Ra @ _t(self.point_a, x)
        fb = pb + Rb @ _t(self.point_b, x)
        delta = fb - fa - _t(self.offset, x)
        slack = _t(self.slack, x)
        delta = torch.sign(delta) * (delta.abs() - slack).clamp_min(0.0)
        if self.ring is not None:
            rho = ((fb - fa)[:, :2].square().sum(-1) + 1e-12).sqrt()
            lo, hi = self.ring
            out = (lo - rho).clamp_min(0.0) + (rho - hi).clamp_min(0.0)
            delta = torch.stack([out, torch.zeros_like(out), delta[:, 2]], dim=-1)
        e = _unit_sq(delta)
        if self.dir_b is not None and self.target_dir is not None:
            d = Rb @ _t(self.dir_b, x)
            e = e + self.rot_weight * ((d - _t(self.target_dir, x)) ** 2).sum(-1)
        if self.dir_a is not None:
            d = Ra @ _t(self.dir_a, x)
            e = e + self.rot_weight * ((d - _t((0.0, 0.0, 1.0), x)) ** 2).sum(-1)
        return e


class SameRelativePose(_PoseEnergy):
    """T(A₁, B₁) = T(A₂, B₂): e.g. the transform between two grippers holding one rigid pot is
    the same before and after it is moved. Nodes: (A₁, B₁, A₂, B₂)."""

    n_nodes = 4

    def __init__(self, rot_weight: float = 1.0) -> None:
        super().__init__()
        self.rot_weight = rot_weight

    @staticmethod
    def _rel(pa: torch.Tensor, Ra: torch.Tensor, pb: torch.Tensor, Rb: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
        RaT = Ra.transpose(-1, -2)
        return (RaT @ (pb - pa).unsqueeze(-1)).squeeze(-1), RaT @ Rb

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa1, Ra1), (pb1, Rb1), (pa2, Ra2), (pb2, Rb2) = poses
        p1, R1 = self._rel(pa1, Ra1, pb1, Rb1)
        p2, R2 = self._rel(pa2, Ra2, pb2, Rb2)
        return _unit_sq(p1 - p2) + self.rot_weight * ((R1 - R2) ** 2).sum((-1, -2)) / 8.0


class RelativeIs(_PoseEnergy):
    """T(A, B) = G for a third pose node G: e.g. a held object and the gripper's target keep
    the grasp X_OG the pick chose (nodes: object, gripper, grasp). ``offset_A``: G is relative
    to a frame A' displaced by that much along A's axes (a box's support frame, the centre of
    its floor's top face, is the box's frame so displaced)."""

    n_nodes = 3
    row_params = ("rot_weight", "offset_A")

    def __init__(self, rot_weight: float = 1.0,
                 offset_A: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__()
        self.rot_weight = rot_weight
        self.offset_A = tuple(float(v) for v in offset_A)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa, Ra), (pb, Rb), (pg, Rg) = poses
        if isinstance(self.offset_A, torch.Tensor) or any(self.offset_A):
            pa = pa + _rotate(Ra, _t(self.offset_A, pa))
        p, R = SameRelativePose._rel(pa, Ra, pb, Rb)
        return _unit_sq(p - pg) + self.rot_weight * ((R - Rg) ** 2).sum((-1, -2)) / 8.0


class InRegion(_PoseEnergy):
    """The object's position inside an axis-aligned box [lo, hi] (world frame, metres):
    squared distance to the region, zero inside."""

    row_params = ("lo", "hi")

    def __init__(self, lo: Sequence[float], hi: Sequence[float]) -> None:
        super().__init__()
        self.lo, self.hi = tuple(map(float, lo)), tuple(map(float, hi))

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, _),) = poses
        lo, hi = _t(self.lo, p), _t(self.hi, p)
        out = (lo - p).clamp_min(0.0) + (p - hi).clamp_min(0.0)
        return _unit_sq(out)


class YawWithin(_PoseEnergy):
    """The object's yaw (the heading of its x axis about world z) within ``tol`` radians of a
    multiple of ``period``: the squared excess, as an arc of ``lever`` m. A lid covers its box
    at yaw 0 modulo half a turn (gfc.sim.predicates.covers allows 0.15 rad)."""

    def __init__(self, period: float, tol: float, lever: float) -> None:
        super().__init__()
        self.period, self.tol, self.lever = float(period), float(tol), float(lever)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((_, R),) = poses
        yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
        d = yaw - self.period * torch.round(yaw / self.period)
        return (((d.abs() - self.tol).clamp_min(0.0) * self.lever) / POS_SCALE) ** 2


class MinDistance(_PoseEnergy):
    """Two positions at least ``distance`` apart in the xy-plane (or in 3-D): grippers apart on
    a handle at a hand-over, a placement clear of another object."""

    n_nodes = 2

    def __init__(self, distance: float, *, planar: bool = True,
                 point_a: Sequence[float] = (0, 0, 0), point_b: Sequence[float] = (0, 0, 0)
                 ) -> None:
        super().__init__()
        self.distance, self.planar = distance, planar
        self.point_a, self.point_b = point_a, point_b

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa, Ra), (pb, Rb) = poses
        d = (pb + Rb @ _t(self.point_b, pa)) - (pa + Ra @ _t(self.point_a, pa))
        if self.planar:
            d = d[:, :2]
        dist = d.norm(dim=-1).clamp_min(1e-9)
        return ((self.distance - dist).clamp_min(0.0) / POS_SCALE) ** 2


class WithinReach(_PoseEnergy):
    """A point of the node (``point``, in its own frame: e.g. a gripper's wrist, behind its
    grasp frame) within ``radius`` of a fixed point (an arm's shoulder, world frame), and at
    least ``inner`` from it: the squared distance outside that shell, zero inside. The arm's
    reach, which a skill model knows only as far as its data goes."""

    row_params = ("centre", "radius", "point", "inner")

    def __init__(self, centre: Sequence[float], radius: float,
                 point: Sequence[float] = (0.0, 0.0, 0.0), inner: float = 0.0) -> None:
        super().__init__()
        self.centre = tuple(float(v) for v in centre)
        self.radius = float(radius)
        self.point = tuple(float(v) for v in point)
        self.inner = float(inner)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, R),) = poses
        if isinstance(self.point, torch.Tensor) or any(self.point):
            p = p + _rotate(R, _t(self.point, p))
        dist = ((p - _t(self.centre, p)).square().sum(-1) + 1e-12).sqrt()
        out = (dist - _t(self.radius, p)).clamp_min(0.0) + (_t(self.inner, p) - dist
                                                            ).clamp_min(0.0)
        return (out / POS_SCALE) ** 2


class ClearOfColumn(_PoseEnergy):
    """A point of the node (``point`` in its own frame: a gripper's wrist) at least ``radius``
    from a vertical segment — ``axis`` (x, y, world frame) from the table up to ``top`` — the
    squared shortfall. An arm's base and shoulder column: a wrist folded down beside them puts
    the arm into itself, which the reach shell around the shoulder does not see."""

    row_params = ("axis", "top", "radius", "point")

    def __init__(self, axis: Sequence[float], top: float, radius: float,
                 point: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        super().__init__()
        self.axis = tuple(float(v) for v in axis)
        self.top = float(top)
        self.radius = float(radius)
        self.point = tuple(float(v) for v in point)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, R),) = poses
        return self._energy(p, R)

    def _energy(self, p: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        p = p + _rotate(R, _t(self.point, p))
        axis = _t(self.axis, p)
        radial = (p[:, :2] - (axis if axis.ndim == 2 else axis[None])).square().sum(-1)
        above = (p[:, 2] - _t(self.top, p)).clamp_min(0.0)
        dist = (radial + above.square() + 1e-12).sqrt()
        return ((_t(self.radius, p) - dist).clamp_min(0.0) / POS_SCALE) ** 2


class GraspClearOfColumn(ClearOfColumn):
    """ClearOfColumn for the gripper of a grasp: nodes (the object X_WO, the grasp X_OG), the
    gripper at X_WE = X_WO X_OG. A pick's gripper pose follows its grasp, which the ties only
    read: a factor on the gripper node alone could not move the grasp."""

    n_nodes = 2

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (po, Ro), (pg, Rg) = poses
        return self._energy(po + _rotate(Ro, pg), Ro @ Rg)


class YawUpright(_PoseEnergy):
    """The object upright with its yaw at ``yaw`` (radians): the distance of R to Rz(yaw)."""

    def __init__(self, yaw: float) -> None:
        super().__init__()
        self.yaw = float(yaw)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((_, R),) = poses
        c, s = torch.cos(torch.tensor(self.yaw)), torch.sin(torch.tensor(self.yaw))
        target = torch.stack([torch.stack([c, -s, c * 0]), torch.stack([s, c, c * 0]),
                              torch.stack([c * 0, c * 0, c * 0 + 1])]).to(R.dtype)
        return ((R - target) ** 2).sum((-1, -2)) / 8.0


class FootprintsApart(_PoseEnergy):
    """Two objects' footprints on the table — rectangles (centre and half extents in each
    object's frame, turned by its yaw) — at least ``margin`` apart: the squared penetration
    depth of the separating-axis test (the least overlap over the four edge normals), zero
    once some axis separates them. Tighter than circles around each footprint, which kept a
    lid 0.47 m from a box's centre. Nodes: (A, B)."""

    n_nodes = 2
    row_params = ("centre_a", "half_a", "centre_b", "half_b", "margin")

    def __init__(self, centre_a: Sequence[float], half_a: Sequence[float],
                 centre_b: Sequence[float], half_b: Sequence[float], margin: float) -> None:
        super().__init__()
        self.centre_a, self.half_a = tuple(map(float, centre_a)), tuple(map(float, half_a))
        self.centre_b, self.half_b = tuple(map(float, centre_b)), tuple(map(float, half_b))
        self.margin = float(margin)

    @staticmethod
    def _rect(p: torch.Tensor, R: torch.Tensor, centre: torch.Tensor
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        # centre: (2,) or one per row (N, 2)
        u = R[:, :2, 0]
        u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-6)            # the yaw direction
        v = torch.stack([-u[:, 1], u[:, 0]], dim=-1)
        c = p[:, :2] + centre[..., 0:1] * u + centre[..., 1:2] * v
        return c, u, v

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa, Ra), (pb, Rb) = poses
        ca, ua, va = self._rect(pa, Ra, _t(self.centre_a, pa))
        cb, ub, vb = self._rect(pb, Rb, _t(self.centre_b, pa))
        half_a, half_b = _t(self.half_a, pa), _t(self.half_b, pa)
        hax, hay, hbx, hby = half_a[..., 0], half_a[..., 1], half_b[..., 0], half_b[..., 1]
        margin = _t(self.margin, pa)
        d = cb - ca
        overlaps = []
        for n in (ua, va, ub, vb):
            ra = hax * (ua * n).sum(-1).abs() + hay * (va * n).sum(-1).abs()
            rb = hbx * (ub * n).sum(-1).abs() + hby * (vb * n).sum(-1).abs()
            overlaps.append(ra + rb + margin - (d * n).sum(-1).abs())
        depth = torch.stack(overlaps, dim=-1).min(dim=-1).values.clamp_min(0.0)
        return (depth / POS_SCALE) ** 2


class FootprintInside(_PoseEnergy):
    """An object's footprint — a rectangle (centre and half extents in its frame, turned by
    its yaw) — inside a fixed rectangle of the table plane (a box's inner walls: centre, unit
    axis ``axis_u`` and half extents, world frame), ``margin`` in from each wall: the squared
    excess of the footprint's reach along each of the rectangle's axes. Node: (the object,)."""

    row_params = ("centre", "half", "region_centre", "axis_u", "region_half", "margin")

    def __init__(self, centre: Sequence[float], half: Sequence[float],
                 region_centre: Sequence[float], axis_u: Sequence[float],
                 region_half: Sequence[float], margin: float) -> None:
        super().__init__()
        self.centre, self.half = tuple(map(float, centre)), tuple(map(float, half))
        self.region_centre = tuple(map(float, region_centre))
        self.axis_u, self.region_half = tuple(map(float, axis_u)), tuple(map(float, region_half))
        self.margin = float(margin)

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, R),) = poses
        c, u, v = FootprintsApart._rect(p, R, _t(self.centre, p))
        half, H = _t(self.half, p), _t(self.region_half, p)
        bu = _t(self.axis_u, p).expand_as(u)
        bv = torch.stack([-bu[..., 1], bu[..., 0]], dim=-1)
        d = c - _t(self.region_centre, p)
        excess = []
        for i, n in enumerate((bu, bv)):
            reach = half[..., 0] * (u * n).sum(-1).abs() + half[..., 1] * (v * n).sum(-1).abs()
            excess.append((d * n).sum(-1).abs() + reach + _t(self.margin, p) - H[..., i])
        out = torch.stack(excess, dim=-1).clamp_min(0.0)
        return ((out / POS_SCALE) ** 2).sum(-1)


class RestsFlat(_PoseEnergy):
    """A placed object resting as it can rest: its design "up" axis along world +z, the
    squared distance ‖R e_z − e_z‖² (0.1 rad of tilt costs 0.01); or, ``any_face``, any of
    its axes vertical (a cube on any face): Σᵢ cᵢ² (1 − cᵢ²) over the world-z components
    cᵢ of R's columns, zero exactly when one axis is vertical."""

    def __init__(self, any_face: bool = False) -> None:
        super().__init__()
        self.any_face = any_face

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((_, R),) = poses
        if self.any_face:
            c2 = R[:, 2, :].square()
            return (c2 * (1.0 - c2)).sum(-1)
        return (R[:, :, 2] - _t((0.0, 0.0, 1.0), R)).square().sum(-1)


class GripperClear(_PoseEnergy):
    """An open gripper (node A: its grasp-frame pose E) keeps ``margin`` from an object (node
    B) it does not hold: the squared depth by which any of the object's spheres (centres in
    the object frame, radii) reaches into any of the gripper's boxes (centres and half extents
    in E), through the boxes' signed distance, so that a sphere deep inside a box is still
    pushed out. Nodes: (gripper, object)."""

    n_nodes = 2

    def __init__(self, boxes_E: Sequence[tuple[Sequence[float], Sequence[float]]],
                 spheres_O: Sequence[tuple[Sequence[float], float]], margin: float = 0.01
                 ) -> None:
        super().__init__()
        f64 = torch.float64
        self.box_c = torch.tensor([list(c) for c, _ in boxes_E], dtype=f64)       # (K, 3)
        self.box_h = torch.tensor([list(h) for _, h in boxes_E], dtype=f64)       # (K, 3)
        self.sphere_c = torch.tensor([list(c) for c, _ in spheres_O], dtype=f64)  # (S, 3)
        self.sphere_r = torch.tensor([float(r) for _, r in spheres_O], dtype=f64)  # (S,)
        self.margin = margin

    #: the object's spheres may differ between terms of one batch (see :meth:`stacked`)
    row_params = ("sphere_c", "sphere_r")

    def stacked(self, members: Sequence[_PoseEnergy], rows: int) -> _PoseEnergy:
        """Every member's spheres, one set per row, padded to the largest set with spheres of
        radius −1 m (they never reach a box, so they add nothing)."""
        out = copy.copy(self)
        ms = [m for m in members if isinstance(m, GripperClear)]
        assert len(ms) == len(members)
        out.sphere_c = _stack_padded([m.sphere_c for m in ms], torch.zeros(3), rows)
        out.sphere_r = _stack_padded([m.sphere_r for m in ms], torch.tensor(-1.0), rows)
        return out

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pe, Re), (po, Ro) = poses
        x = pe
        c_O, r = self.sphere_c.to(x.dtype), self.sphere_r.to(x.dtype)
        spec = "nij,sj->nsi" if c_O.ndim == 2 else "nij,nsj->nsi"    # shared or one set per row
        centres_W = po[:, None, :] + torch.einsum(spec, Ro, c_O)
        q_E = torch.einsum("nji,nsj->nsi", Re, centres_W - pe[:, None, :])  # (N, S, 3) in E
        bc, bh = self.box_c.to(x.dtype), self.box_h.to(x.dtype)
        d = (q_E[:, :, None, :] - bc).abs() - bh                         # (N, S, K, 3)
        outside = (d.clamp_min(0.0).square().sum(-1) + 1e-12).sqrt()
        inside = d.max(dim=-1).values.clamp_max(0.0)
        sdf = outside + inside                                           # (N, S, K)
        r = r[None, :, None] if r.ndim == 1 else r[:, :, None]
        depth = (r + self.margin - sdf).clamp_min(0.0)
        return ((depth / POS_SCALE) ** 2).sum((-1, -2))


class GraspClearOf(GripperClear):
    """GripperClear of a grasp and a fixed region of its object: the node is the grasp X_OG,
    the spheres are in the object's frame O (a region the grasp must leave free, such as the
    space above a mug's opening that a pour needs). Nodes: (grasp,)."""

    n_nodes = 1

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((pg, Rg),) = poses
        eye = torch.eye(3, dtype=pg.dtype).expand(pg.shape[0], 3, 3)
        return super().energy_poses([(pg, Rg), (torch.zeros_like(pg), eye)])


class GraspClear(_PoseEnergy):
    """A grasp X_OG (the node: the gripper's grasp frame in the object's frame) whose open
    hand and fingers keep ``margin`` from the object's own parts, and (``hold_E``) close on
    one of them: the squared penetration
    depth of the separating-axis test (the least overlap over the 15 candidate axes) summed
    over every (gripper box, part box) pair, zero once some axis separates each pair. The part
    between the fingers is free, so a grasp that closes on a pot's wall costs nothing while
    one that puts a finger in it does. Boxes exactly, where spheres around them are too coarse
    for a 8 mm wall (they flagged 21% of the collected pot grasps)."""

    def __init__(self, boxes_E: Sequence[tuple[Sequence[float], Sequence[float]]],
                 boxes_O: Sequence[tuple[object, Sequence[float]]], margin: float = 0.0,
                 hold_E: tuple[Sequence[float], Sequence[float]] | None = None,
                 hold_depth: float = 0.0, centre_tol: float | None = None,
                 rings_O: Sequence[Sequence[float] | None] | None = None,
                 squeeze_cos: float = 0.85, square_cos: float | None = None,
                 along_cos: float | None = None) -> None:
        """``boxes_E``: (centre, half extents) axis-aligned in E; ``boxes_O``: (pose 4x4 in
        O, half extents). ``hold_E``: a box in E (the space between the fingers) that some
        part must reach into by at least ``hold_depth`` — the squared shortfall is added — so
        that a grasp kept clear of the object still closes on it. ``centre_tol`` (with
        ``hold_E``): the part that reaches deepest into the gap also lies centred between the
        fingers: its centre line (the segment along its longest axis) passes within
        ``centre_tol`` of E's origin along the closing axis y — the squared excess is added.
        ``rings_O`` (with ``hold_E``): per part, the centre (in O) of the ring wall it is a
        segment of (the ring's axis along O's z), or None: a grasp on such a part closes along
        the ring's radius through E's origin, to ``squeeze_cos`` (|cos|) — the shortfall over
        a finger's length (SQUEEZE_LEVER), squared, is added. The radius through the grasp,
        not the segment's own axis, so the term does not jump between segments.
        ``square_cos`` (with ``hold_E``): a grasp on a bar (a part at least LONG_AXIS_RATIO
        times longer than its next side, no ring segment) closes square across it: the
        closing axis, seen along the bar's long axis, lies along one of its other axes to
        ``square_cos`` (|cos|) — the shortfall over SQUEEZE_LEVER, squared, is added — and
        with ``along_cos`` (|cos|, e.g. BAR_ALONG_COS), at most that along the long axis
        itself (the excess likewise). A
        part without a long axis (a cube) is free of it: a cube in a box is grasped along its
        diagonal, where the open fingers miss the walls. Fingers rolled about a bar's long
        axis pinch two of its edges, and the bar turns out of them once nothing else holds it
        (in 6 Hammer Place scenes, 9 of the 12 receiving grasps rolled 34-39 degrees let the
        hammer fall once the giver opened; none of the 8 within 8 degrees of square did)."""
        super().__init__()
        self.centre_tol = None if centre_tol is None else float(centre_tol)
        f64 = torch.float64
        boxes = list(boxes_E) + ([hold_E] if hold_E is not None else [])
        self.n_clear = len(boxes_E)
        self.hold = hold_E is not None
        self.hold_depth = float(hold_depth)
        self.ca = torch.tensor([list(c) for c, _ in boxes], dtype=f64)              # (A, 3)
        self.ha = torch.tensor([list(h) for _, h in boxes], dtype=f64)              # (A, 3)
        X = torch.stack([torch.as_tensor(x, dtype=f64) for x, _ in boxes_O])       # (B, 4, 4)
        self.cb, self.Rb = X[:, :3, 3], X[:, :3, :3]
        self.hb = torch.tensor([list(h) for _, h in boxes_O], dtype=f64)            # (B, 3)
        self.margin = float(margin)
        rings = list(rings_O) if rings_O is not None else [None] * len(boxes_O)
        if len(rings) != len(boxes_O):
            raise ValueError(f"rings_O has {len(rings)} entries for {len(boxes_O)} parts")
        # (B, 4): a ring's centre and 1, or 0 for a part that is no ring segment
        self.sq = torch.tensor([[*map(float, c), 1.0] if c is not None else [0.0] * 4
                                for c in rings], dtype=f64)
        self.squeeze_cos = float(squeeze_cos)
        self.square_cos = None if square_cos is None else float(square_cos)
        self.along_cos = None if along_cos is None else float(along_cos)
        if self.along_cos is not None and self.square_cos is None:
            raise ValueError("along_cos needs square_cos (both are the bar terms)")
        # (B, 3): each part's long axis, one-hot in the part's frame (zeros where none)
        self.lax = torch.zeros(len(self.hb), 3, dtype=f64)
        for i, h in enumerate(self.hb.tolist()):
            k = long_axis(h)
            if k is not None:
                self.lax[i, k] = 1.0

    #: the object's parts, the gripper's boxes and whether (and how) the grasp must close on
    #: a part may differ between terms of one batch (see :meth:`stacked`)
    row_params = ("cb", "Rb", "hb", "sq", "lax", "ca", "ha", "hold", "hold_depth",
                  "centre_tol", "square_cos", "along_cos")
    #: per row, 1 where the grasp must close on a part (a stacked batch whose members differ
    #: in ``hold``), or None: every row as ``hold`` says
    hold_mask: torch.Tensor | None = None

    def stacked(self, members: Sequence[_PoseEnergy], rows: int) -> _PoseEnergy:
        """Every member's part boxes, one set per row, padded to the largest set with empty
        boxes 100 m away (no overlap, no gradient). Members that need not close on a part
        join those that must: their rows get a finger-gap box 100 m away and a ``hold_mask``
        of 0, which drops every term of the closing (the shortfall, centring, squeeze and
        square terms); a member without ``centre_tol``, ``square_cos`` or ``along_cos``
        gets a tolerance of 1 km or a cosine of -1 (2 for ``along_cos``), which no grasp
        exceeds or falls short of."""
        out = copy.copy(self)
        ms = [m for m in members if isinstance(m, GraspClear)]
        assert len(ms) == len(members)
        assert len({m.n_clear for m in ms}) == 1, "members differ in their gripper boxes"
        far = torch.tensor([0.0, 0.0, 100.0])
        out.cb = _stack_padded([m.cb for m in ms], torch.full((3,), 100.0), rows)
        out.Rb = _stack_padded([m.Rb for m in ms], torch.eye(3), rows)
        out.hb = _stack_padded([m.hb for m in ms], torch.zeros(3), rows)
        out.sq = _stack_padded([m.sq for m in ms], torch.zeros(4), rows)
        out.lax = _stack_padded([m.lax for m in ms], torch.zeros(3), rows)
        out.ca = _stack_padded([m.ca for m in ms], far, rows)
        out.ha = _stack_padded([m.ha for m in ms], torch.zeros(3), rows)
        out.hold = any(m.hold for m in ms)
        out.hold_mask = None if all(m.hold for m in ms) or not out.hold else _per_row(
            [float(m.hold) for m in ms], rows)
        out.hold_depth = _per_row([m.hold_depth for m in ms], rows)
        out.centre_tol = None if all(m.centre_tol is None for m in ms) else _per_row(
            [1e3 if m.centre_tol is None else m.centre_tol for m in ms], rows)
        out.square_cos = None if all(m.square_cos is None for m in ms) else _per_row(
            [-1.0 if m.square_cos is None else m.square_cos for m in ms], rows)
        out.along_cos = None if all(m.along_cos is None for m in ms) else _per_row(
            [2.0 if m.along_cos is None else m.along_cos for m in ms], rows)
        return out

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, R),) = poses                                   # E in O: (N, 3), (N, 3, 3)
        dt = p.dtype
        cb, Rb, hb = self.cb.to(dt), self.Rb.to(dt), self.hb.to(dt)
        if cb.ndim == 2:                                    # one set of parts for every row
            cb, Rb, hb = cb[None], Rb[None], hb[None]       # (1, B, ...)
        ha, ca = self.ha.to(dt), self.ca.to(dt)     # (A, 3), or (N, A, 3): one set per row
        per_row = ca.ndim == 3
        ha = ha + self.margin * (torch.arange(ha.shape[-2]) < self.n_clear
                                 ).to(dt)[:, None]           # axis-aligned in E
        ha_ = ha[:, None] if per_row else ha[None, None]     # (·, 1, A, 3)
        a = "na" if per_row else "a"
        # the separating-axis test in E, where the gripper's boxes are axis-aligned (the
        # usual form for two oriented boxes): M's columns are the parts' axes, t the offsets
        # of the parts' centres from the boxes' centres
        Rt = R.transpose(-1, -2)
        M = Rt[:, None] @ Rb                                              # (N, B, 3, 3)
        t = torch.einsum("nij,nbj->nbi", Rt, cb - p[:, None])[:, :, None] - (
            ca[:, None] if per_row else ca[None, None])                   # (N, B, A, 3)
        absM = M.abs()
        hb_ = hb[:, :, None]                                              # (·, B, 1, 3)
        # E's axes e_i: the box reaches h_i, the part Σ_j |M_ij| hb_j
        over_E = ha_ + (absM * hb_).sum(-1)[:, :, None] - t.abs()         # (N, B, A, 3)
        # the parts' axes m_j: the box reaches Σ_i |M_ij| h_i, the part hb_j
        over_P = (torch.einsum(f"nbij,{a}i->nbaj", absM, ha) + hb_
                  - torch.einsum("nbij,nbai->nbaj", M, t).abs())          # (N, B, A, 3)
        # e_i x m_j, unit where it is no null vector (parallel axes)
        # (e_i x m_j)_k = ±M_lj for the third index l (0 for k = i): (N, B, 3, 3, 3)
        cross = (M[:, :, _CROSS_ROW] * _CROSS_SIGN.to(dt)[..., None]).transpose(-1, -2)
        norm = (cross.square().sum(-1) + 1e-24).sqrt()     # no infinite gradient at 0
        L = cross / norm.clamp_min(1e-6)[..., None]
        r_part = (torch.einsum("nbijk,nbkl->nbijl", L, M).abs()
                  * hb[:, :, None, None]).sum(-1)                          # (N, B, 3, 3)
        over_C = (torch.einsum(f"nbijk,{a}k->nbaij", L.abs(), ha) + r_part[:, :, None]
                  - torch.einsum("nbijk,nbak->nbaij", L, t).abs())        # (N, B, A, 3, 3)
        over_C = torch.where((norm > 1e-6)[:, :, None], over_C, torch.full_like(over_C, 1e3))
        over = torch.cat([over_E, over_P, over_C.flatten(-2)], dim=-1)    # (N, B, A, 15)
        # (N, A, B): < 0, the separation of a pair
        signed = over.min(dim=-1).values.transpose(1, 2)
        depth = signed[:, : self.n_clear].clamp_min(0.0)
        e = ((depth / POS_SCALE) ** 2).sum((-1, -2))
        if self.hold:
            # signed, so that a gap clear of every part is still drawn to the nearest one
            # (clamped, a grasp off the object had a constant shortfall and no gradient)
            held, which = signed[:, self.n_clear].max(dim=-1)          # (N,), part index
            short = (_t(self.hold_depth, p) - held).clamp_min(0.0)
            closing = (short / POS_SCALE) ** 2
            if self.centre_tol is not None:
                closing = closing + self._off_centre(p, R, cb, Rb, hb, which)
            closing = closing + self._off_radius(p, R, which)
            if self.square_cos is not None:
                closing = closing + self._off_square(R, Rb, which)
            if self.hold_mask is not None:
                closing = closing * self.hold_mask.to(dt)
            e = e + closing
        return e

    def _off_square(self, R: torch.Tensor, Rb: torch.Tensor, which: torch.Tensor
                    ) -> torch.Tensor:
        """The squared shortfall, over SQUEEZE_LEVER, of the closing axis's |cos| to the
        nearest axis of the held part ``which`` across its long axis (see ``square_cos``),
        plus the excess of its |cos| to the long axis over ``along_cos`` (if set), for bars
        that are no ring segments."""
        N, dt = R.shape[0], R.dtype
        rows = torch.arange(N)
        sq, lax = self.sq.to(dt), self.lax.to(dt)
        ring = sq[rows, which, 3] if sq.ndim == 3 else sq[which, 3]           # (N,)
        onehot = lax[rows, which] if lax.ndim == 3 else lax[which]            # (N, 3)
        Rp = Rb[rows, which] if Rb.shape[0] == N else Rb[0, which]           # (N, 3, 3)
        y = R[:, :, 1]
        a = (Rp * onehot[:, None, :]).sum(-1)               # the long axis in O
        perp = y - a * (y * a).sum(-1, keepdim=True)
        cos = (perp[:, :, None] * Rp).sum(1).abs() * (1.0 - onehot)        # (N, 3)
        cos = cos.max(dim=-1).values / perp.norm(dim=-1).clamp_min(1e-6)
        bar = onehot.sum(-1) * (1.0 - ring)
        short = (_t(self.square_cos, R) - cos).clamp_min(0.0) * bar
        e = short ** 2
        if self.along_cos is not None:
            # and not along the long axis, where the projection above loses its meaning
            # (its length goes to zero and its direction is free)
            over = ((y * a).sum(-1).abs() - _t(self.along_cos, R)).clamp_min(0.0) * bar
            e = e + over ** 2
        return e * (SQUEEZE_LEVER / POS_SCALE) ** 2

    def _off_radius(self, p: torch.Tensor, R: torch.Tensor, which: torch.Tensor
                    ) -> torch.Tensor:
        """The squared shortfall, over SQUEEZE_LEVER, of |cos| between the closing axis (E's y)
        and the horizontal radius through E's origin of the ring that the part ``which`` of
        each row is a segment of (nothing for other parts)."""
        sq = self.sq.to(p.dtype)
        N = p.shape[0]
        ring = sq[torch.arange(N), which] if sq.ndim == 3 else sq[which]       # (N, 4)
        if not bool(ring[:, 3].any()):
            return torch.zeros(N, dtype=p.dtype)
        radius = (p - ring[:, :3])[:, :2]
        radius = radius / (radius.norm(dim=-1, keepdim=True) + 1e-9)
        cos = (R[:, :2, 1] * radius).sum(-1).abs()
        short = (self.squeeze_cos - cos).clamp_min(0.0) * ring[:, 3]
        return (short * SQUEEZE_LEVER / POS_SCALE) ** 2

    def _off_centre(self, p: torch.Tensor, R: torch.Tensor, cb: torch.Tensor, Rb: torch.Tensor,
                    hb: torch.Tensor, which: torch.Tensor) -> torch.Tensor:
        """The squared excess over ``centre_tol`` of the held part's centre line's offset from E's
        origin along the closing axis (the part ``which`` of each row)."""
        N = p.shape[0]
        rows = torch.arange(N)
        pick = (rows, which) if cb.shape[0] == N else (torch.zeros_like(which), which)
        c, Rp, h = cb[pick], Rb[pick], hb[pick]                 # (N, 3), (N, 3, 3), (N, 3)
        k = h.argmax(dim=-1)                                    # the part's longest axis
        a = Rp[rows, :, k]                                      # (N, 3) in O
        hl = h[rows, k]
        t = torch.maximum(torch.minimum(((p - c) * a).sum(-1), hl), -hl)
        v = c + a * t[:, None] - p                              # E's origin to the centre line
        # along E's y (closing), in O. On a bar the closing axis is taken as it stands: what
        # moves to centre the part is the grasp's position. Through the axis the term was met
        # by rolling the fingers off square (Hammer Place's projection rolled side grasps of
        # the handle, planned 2 cm off its centre line, by 40-50 degrees: they pinched its
        # edges). On a ring wall the axis turns too, towards the radius the squeeze term
        # wants: held fixed there, Pour Cup's first candidate failed in 8 of 9 trials against
        # 2 of 9 (fcb694a against 07577db)
        sq = self.sq.to(p.dtype)
        ring = (sq[rows, which, 3] if sq.ndim == 3 else sq[which, 3])[:, None]
        y = R[:, :, 1]
        off = (v * (ring * y + (1.0 - ring) * y.detach())).sum(-1).abs()
        return ((off - _t(self.centre_tol, p)).clamp_min(0.0) / POS_SCALE) ** 2


#: E's axes crossed with a vector v: (e_i x v)_k = _CROSS_SIGN[i, k] v[_CROSS_ROW[i, k]]
_CROSS_ROW = torch.tensor([[0, 2, 1], [2, 1, 0], [1, 0, 2]])
_CROSS_SIGN = torch.tensor([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]],
                           dtype=torch.float64)

#: m: the lever that turns a grasp's angular shortfall from a ring's radius into a distance
#: (about a finger's length)
SQUEEZE_LEVER = 0.05
#: a part's longest side at least this many times its next is its long axis, and the part a
#: bar (GraspClear's square_cos: a hammer's handle and head, a nail's shaft, a lid's knob; a
#: cube is none)
LONG_AXIS_RATIO = 1.5
#: |cos| between a grasp's closing axis and the long axis of the bar it closes on, at most
#: (45 degrees: nearer across the bar than along it; GraspClear's along_cos). Fingers that
#: close along a bar meet its end and its edges: of 63 hammer grasps executed in 4 Hammer
#: Place scenes, the 6 with the closing axis 55-79 degrees from square all slipped, the
#: projected square term blind to them; the picks turned up to 49 degrees from square held
BAR_ALONG_COS = math.cos(math.radians(45.0))


def long_axis(size: Sequence[float]) -> int | None:
    """The index of a box's long axis (its sides or half sides ``size``), or None where its
    longest side is under LONG_AXIS_RATIO times its next (no bar)."""
    srt = sorted(float(x) for x in size)
    longest = max(range(len(size)), key=lambda i: float(size[i]))
    return longest if srt[2] >= LONG_AXIS_RATIO * srt[1] else None


def part_rings_O(kind: object) -> list[tuple[float, float, float] | None]:
    """Per part of an object kind (as in :func:`part_boxes_O`), the centre in O of the ring
    wall it is a segment of (``Part.ring_centre``), or None."""
    out: list[tuple[float, float, float] | None] = []
    for part in kind.parts:  # type: ignore[attr-defined]
        c = kind.ring_centre_O(part)  # type: ignore[attr-defined]
        out.append(None if c is None else (float(c[0]), float(c[1]), float(c[2])))
    return out


def part_boxes_O(kind: object) -> list[tuple[object, tuple[float, float, float]]]:
    """An object kind's parts as oriented boxes in its frame (pose, half extents); a cylinder
    as its bounding box, a sphere as its cube."""
    out = []
    for part in kind.parts:  # type: ignore[attr-defined]
        if part.shape == "box":
            h = tuple(float(v) / 2 for v in part.size)
        elif part.shape == "cylinder":
            r = float(part.size[0])
            h = (r, r, float(part.size[1]) / 2)
        else:
            r = float(part.size[0])
            h = (r, r, r)
        out.append((kind.part_pose_O(part), h))  # type: ignore[attr-defined]
    return out


class _AheadAlong(_PoseEnergy):
    """What AheadAlong and Uncrossed share: a world displacement A - B that must reach
    ``margin`` along the world direction ``axis``, and its squared shortfall."""

    row_params = ("axis", "margin")

    def __init__(self, axis: Sequence[float], margin: float) -> None:
        super().__init__()
        self.axis = tuple(float(v) for v in axis)
        self.margin = float(margin)

    def shortfall(self, d_W: torch.Tensor) -> torch.Tensor:
        """The squared shortfall of world displacements A - B (N, 3) along the axis."""
        along = (_t(self.axis, d_W) * d_W).sum(-1)
        return ((_t(self.margin, d_W) - along).clamp_min(0.0) / POS_SCALE) ** 2


class Uncrossed(_AheadAlong):
    """Two grasps on one object (nodes: the object X_WO, grasp A, grasp B, both X_OG) in the
    order of the arms holding them: A's grasp frame at least ``margin`` further than B's
    along the world direction ``axis`` (from B's arm to A's): the squared shortfall. Two
    arms that reach across each other to grasp a pot collide at the elbows."""

    n_nodes = 3

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (_, R), (pa, _), (pb, _) = poses
        return self.shortfall(_rotate(R, pa - pb))                    # in the world frame


class AheadAlong(_AheadAlong):
    """Two poses in W (nodes A, B): A's position at least ``margin`` further than B's along
    the world direction ``axis``: the squared shortfall. Two grippers, each on its own arm's
    side: a hammer held from the far side of the nail that the other arm holds comes down on
    that arm's forearm."""

    n_nodes = 2

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (pa, _), (pb, _) = poses
        return self.shortfall(pa - pb)


class _GripperBoxesHeight(_PoseEnergy):
    """The gripper's boxes (centre, half extents axis-aligned in E) against a height and a
    margin: what GripperAbove and GraspBelow share."""

    def __init__(self, boxes_E: Sequence[tuple[Sequence[float], Sequence[float]]],
                 height: float, margin: float = 0.0) -> None:
        super().__init__()
        f64 = torch.float64
        self.box_c = torch.tensor([list(c) for c, _ in boxes_E], dtype=f64)       # (K, 3)
        self.box_h = torch.tensor([list(h) for _, h in boxes_E], dtype=f64)       # (K, 3)
        self.height = float(height)
        self.margin = float(margin)


class GripperAbove(_GripperBoxesHeight):
    """A gripper holding an object at a grasp keeps its boxes above a horizontal surface:
    nodes (the object X_WO, the grasp X_OG); the gripper is at X_WE = X_WO X_OG, and each box
    (centre, half extents axis-aligned in E) has its lowest point at least ``height`` +
    ``margin`` (world z): the squared shortfall summed over the boxes. A place's
    pre-condition on the grasp: a hammer taken from below at a hand-over cannot be set down
    in a box, the hand would be under its floor."""

    n_nodes = 2
    row_params = ("height", "margin")

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        (po, Ro), (pg, Rg) = poses
        dt = po.dtype
        up = Ro[:, 2, :]                                                 # world z in O (N, 3)
        z_E = (up[:, None, :] @ Rg).squeeze(1)                           # row z of R_WE
        z = po[:, 2] + (up * pg).sum(-1)                                 # height of E
        centre = z[:, None] + z_E @ self.box_c.to(dt).T                  # (N, K) box centres
        lowest = centre - z_E.abs() @ self.box_h.to(dt).T                # minus half heights
        floor = _t(self.height, po) + _t(self.margin, po)                # () or one per row
        floor = floor[:, None] if floor.ndim == 1 else floor
        return (((floor - lowest).clamp_min(0.0) / POS_SCALE) ** 2).sum(-1)


class GraspBelow(_GripperBoxesHeight):
    """A grasp X_OG (the node) whose gripper keeps every box (centre, half extents axis-aligned
    in E) below ``height`` − ``margin`` along the object's own z: the squared excess of each
    box's highest point, summed. Strike's pre-condition on how the struck object is held: a
    hand at the nail's top, where the hammer's face comes down, leaves the strike no room."""

    def energy_poses(self, poses: Poses) -> torch.Tensor:
        ((p, R),) = poses                                   # E in O: (N, 3), (N, 3, 3)
        dt = p.dtype
        z_E = R[:, 2, :]                                    # O's z in E (row z of R_OE)
        centre = p[:, 2:3] + z_E @ self.box_c.to(dt).T      # (N, K) box centres along O's z
        highest = centre + z_E.abs() @ self.box_h.to(dt).T
        return (((highest - (self.height - self.margin)).clamp_min(0.0) / POS_SCALE) ** 2
                ).sum(-1)
