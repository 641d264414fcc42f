"""Where a Panda's gripper can be: a reachability map of the arm's kinematics (no simulator).

The map counts, over joint configurations drawn uniformly inside the joint limits, the gripper
frames E they put in each cell of the arm's base frame B: a cell is a position voxel
(``CELL`` m) and the direction of E's approach axis (its z), the nearest of ``DIRECTIONS``
unit vectors spread evenly over the sphere. The roll about the approach axis is left out:
joint 7 turns the hand through 332 of its 360 degrees. Self-collisions, the table and every
other body are left out too; they are the collision checks' job. A pose whose cell the
arm never reached has no IK (up to the cell's size); one whose cell it reached usually has.

Forward kinematics is the Panda's modified Denavit-Hartenberg chain (Franka's published
parameters) to the flange, then the fixed flange-to-E transform of pybullet's
``panda.urdf`` (``panda_grasptarget``); :func:`fk_BE` agrees with pybullet's links to 1e-6 m
(tests/test_sim_reach.py).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from gfc.geometry import Array
from gfc.sim.arm import HOME_Q, Q_HIGH, Q_LOW, Q_MARGIN

#: modified DH of joints 1-7 and the flange: (a_{i-1}, d_i, alpha_{i-1})
PANDA_MDH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
)
FLANGE_D = 0.107
#: the flange to panda_grasptarget: the hand turned -45 degrees about z, E 0.105 m out
HAND_YAW = -np.pi / 4
E_OFFSET = 0.105

CELL = 0.05
LOW = np.array([-1.0, -1.0, -0.45])      # B; the arm reaches ~0.86 m from its shoulder
SHAPE = (40, 40, 36)
DIRECTIONS = 64
#: 16 M configurations: on 300 random gripper poses (positions in front of the arm, random
#: rotations; IK with 40 restarts as the judge) the cells reached held 99.5% of the poses with
#: IK, and 88.8% of the poses in reached cells had IK (4 M: 89.4% and 92.2%)
SAMPLES = 16_000_000
SEED = 0
#: the shipped map (``gfc build-reach`` rewrites it): the reached cells as packed bits
MAP_FILE = Path(__file__).resolve().parent.parent / "library" / "reach.npz"


def fk_BE(q: Array) -> Array:
    """X_BE for joint configurations ``q`` (..., 7): (..., 4, 4)."""
    q = np.asarray(q, dtype=float)
    T = np.broadcast_to(np.eye(4), (*q.shape[:-1], 4, 4)).copy()
    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        T = T @ _mdh(a, d, alpha, q[..., i])
    X_7E = _mdh(0.0, FLANGE_D, 0.0, np.zeros(1))[0] @ _rz(HAND_YAW) @ _tz(E_OFFSET)
    return T @ X_7E


def joint_frames_BE(q: Array) -> tuple[Array, Array]:
    """The frames of joints 1-7 in B (..., 7, 4, 4): joint i turns about its frame's z axis,
    through its origin (modified DH); and X_BE (..., 4, 4), as :func:`fk_BE`."""
    q = np.asarray(q, dtype=float)
    T = np.broadcast_to(np.eye(4), (*q.shape[:-1], 4, 4)).copy()
    frames = []
    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        T = T @ _mdh(a, d, alpha, q[..., i])
        frames.append(T)
    X_7E = _mdh(0.0, FLANGE_D, 0.0, np.zeros(1))[0] @ _rz(HAND_YAW) @ _tz(E_OFFSET)
    return np.stack(frames, axis=-3), T @ X_7E


#: the numerical IK of :func:`solvable_BE`: restarts (the first from the executors' home
#: configuration), damped least-squares iterations per restart, the damping, and the
#: tolerances the executors accept (gfc.sim.arm: 1 mm, 0.01 rad)
IK_SEEDS = 24
IK_ITERS = 120
IK_DAMPING = 0.05
IK_POS_TOL = 1e-3
IK_ROT_TOL = 1e-2


def solvable_BE(X_BE: Array, seeds: int = IK_SEEDS, iters: int = IK_ITERS,
                seed: int = 0) -> Array:
    """Whether each gripper pose X_BE (..., 4, 4) has a joint configuration inside the limits
    (less the executors' margin) that reaches it within the executors' tolerances: damped
    least-squares IK on the Panda's kinematics in numpy, from the home configuration and
    ``seeds - 1`` random ones (seeded). Kinematics only: no collisions, no simulator."""
    X_BE = np.asarray(X_BE, dtype=float)
    shape = X_BE.shape[:-2]
    X = X_BE.reshape(-1, 4, 4)
    n = X.shape[0]
    found = np.zeros(n, dtype=bool)
    if n == 0:
        return found.reshape(shape)
    lo, hi = Q_LOW + Q_MARGIN, Q_HIGH - Q_MARGIN
    rng = np.random.default_rng(seed)
    q0 = np.concatenate([np.clip(HOME_Q, lo, hi)[None],
                         rng.uniform(lo, hi, (max(seeds - 1, 0), 7))])
    # every pose starts from every seed at once; a pose leaves the batch once solved
    idx = np.repeat(np.arange(n), len(q0))
    q = np.tile(q0, (n, 1))
    target = X[idx]
    lam2 = IK_DAMPING ** 2

    def errors(q: Array, target: Array) -> tuple[Array, Array, Array, Array]:
        frames, E = joint_frames_BE(q)
        dp = target[:, :3, 3] - E[:, :3, 3]
        dr = Rotation.from_matrix(target[:, :3, :3] @ np.swapaxes(E[:, :3, :3], -1, -2)
                                  ).as_rotvec()
        return frames, E, dp, dr

    def met(dp: Array, dr: Array) -> Array:
        return (np.linalg.norm(dp, axis=-1) < IK_POS_TOL) & \
            (np.linalg.norm(dr, axis=-1) < IK_ROT_TOL)

    for _ in range(iters):
        frames, E, dp, dr = errors(q, target)
        found[idx[met(dp, dr)]] = True
        keep = ~found[idx]
        if not np.any(keep):
            break
        q, target, idx = q[keep], target[keep], idx[keep]
        frames, E, dp, dr = frames[keep], E[keep], dp[keep], dr[keep]
        z = frames[..., :3, 2]                                   # (m, 7, 3) joint axes
        r = E[:, None, :3, 3] - frames[..., :3, 3]               # joint to E
        J = np.concatenate([np.cross(z, r), z], axis=-1).swapaxes(-1, -2)  # (m, 6, 7)
        e = np.concatenate([dp, dr], axis=-1)[..., None]
        JJt = J @ J.swapaxes(-1, -2) + lam2 * np.eye(6)
        dq = (J.swapaxes(-1, -2) @ np.linalg.solve(JJt, e))[..., 0]
        q = np.clip(q + dq, lo, hi)
    else:
        _, _, dp, dr = errors(q, target)
        found[idx[met(dp, dr)]] = True
    return found.reshape(shape)


def _mdh(a: float, d: float, alpha: float, theta: Array) -> Array:
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros((*np.shape(theta), 4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 3] = ct, -st, a
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st * ca, ct * ca, -sa, -sa * d
    T[..., 2, 0], T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = st * sa, ct * sa, ca, ca * d
    T[..., 3, 3] = 1.0
    return T


def _rz(t: float) -> Array:
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tz(z: float) -> Array:
    T = np.eye(4)
    T[2, 3] = z
    return T


def sphere_directions(n: int) -> Array:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r = np.sqrt(1 - z * z)
    phi = np.pi * (3 - np.sqrt(5)) * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def cells(X_BE: Array, directions: Array) -> tuple[Array, Array]:
    """Voxel indices (..., 3) and direction indices (...) of gripper poses; voxels outside the
    map are -1."""
    X_BE = np.asarray(X_BE, dtype=float)
    v = np.floor((X_BE[..., :3, 3] - LOW) / CELL).astype(int)
    inside = np.all((v >= 0) & (v < np.array(SHAPE)), axis=-1)
    v = np.where(inside[..., None], v, -1)
    d = np.argmax(X_BE[..., :3, 2] @ directions.T, axis=-1)
    return v, d


@dataclass(frozen=True)
class ReachMap:
    counts: Array        # SHAPE + (DIRECTIONS,), uint8: samples per cell (saturating)
    directions: Array    # (DIRECTIONS, 3)
    samples: int = 0     # the configurations it was built from, and their seed
    seed: int = 0

    def reachable(self, X_BE: Array) -> Array:
        """Whether the arm reached each pose's cell (bool, one per pose)."""
        v, d = cells(X_BE, self.directions)
        ok = v[..., 0] >= 0
        vi = np.where(ok[..., None], v, 0)
        hit = self.counts[vi[..., 0], vi[..., 1], vi[..., 2], d] > 0
        return ok & hit


def build_reach_map(samples: int | None = None, seed: int | None = None, batch: int = 200_000,
                    progress: bool = False) -> ReachMap:
    """Count the gripper frames of ``samples`` uniform joint configurations per cell. The
    configurations come in batches from one seeded stream, so a smaller build's reached cells
    are a subset of a larger one's. Default: the module's SAMPLES and SEED."""
    from tqdm import tqdm

    samples = SAMPLES if samples is None else samples
    seed = SEED if seed is None else seed
    rng = np.random.default_rng(seed)
    dirs = sphere_directions(DIRECTIONS)
    counts = np.zeros((*SHAPE, DIRECTIONS), dtype=np.int64)
    lo, hi = Q_LOW + Q_MARGIN, Q_HIGH - Q_MARGIN
    for start in tqdm(range(0, samples, batch), desc="reach map", unit="batch",
                      disable=not progress):
        q = rng.uniform(lo, hi, (min(batch, samples - start), 7))
        v, d = cells(fk_BE(q), dirs)
        ok = v[:, 0] >= 0
        flat = np.ravel_multi_index((*v[ok].T, d[ok]), counts.shape)
        counts.ravel()[:] += np.bincount(flat, minlength=counts.size)
    return ReachMap(np.minimum(counts, 255).astype(np.uint8), dirs, samples, seed)


def settings(samples: int | None = None, seed: int | None = None) -> dict[str, object]:
    """What a map depends on (the module's, or a map's own samples and seed)."""
    return {"cell": CELL, "low": LOW.tolist(), "shape": list(SHAPE), "directions": DIRECTIONS,
            "samples": SAMPLES if samples is None else samples,
            "seed": SEED if seed is None else seed}


def save_reach_map(m: ReachMap, path: str | Path = MAP_FILE) -> Path:
    import json

    from gfc.data.store import atomic_write

    path = Path(path)
    buf = io.BytesIO()
    np.savez_compressed(buf, reached=np.packbits(m.counts.ravel() > 0),
                        settings=np.array(json.dumps(settings(m.samples, m.seed), sort_keys=True)))
    atomic_write(path, buf.getvalue())
    return path


def load_reach_map(path: str | Path = MAP_FILE) -> ReachMap:
    """The map stored at ``path``; a file made with other settings, or not a map, is refused
    (GFCError naming the file)."""
    import json

    from gfc.errors import GFCError

    path = Path(path)
    try:
        with np.load(path) as z:
            stored = json.loads(str(z["settings"]))
            bits = z["reached"]
    except (OSError, ValueError, KeyError) as exc:
        raise GFCError(f"{path}: not a reachability map ({exc}); rebuild it with "
                       "`gfc build-reach`") from exc
    if stored != json.loads(json.dumps(settings(), sort_keys=True)):
        raise GFCError(f"{path}: made with other settings ({stored}); rebuild it with "
                       "`gfc build-reach`")
    n = int(np.prod(SHAPE)) * DIRECTIONS
    counts = np.unpackbits(bits, count=n).reshape(*SHAPE, DIRECTIONS).astype(np.uint8)
    return ReachMap(counts, sphere_directions(DIRECTIONS), SAMPLES, SEED)


@lru_cache(maxsize=1)
def reach_map() -> ReachMap:
    """The shipped map, loaded once per process."""
    return load_reach_map()


def reachable_BE(X_BE: Array) -> Array:
    """Whether each gripper pose (in its arm's base frame) lies in a cell the arm reaches."""
    return reach_map().reachable(X_BE)


def ik_reachable_BE(X_BE: Array) -> Array:
    """Whether each gripper pose lies in a reached cell of the map and has IK
    (:func:`solvable_BE`); the map first, which spares the IK its clearly unreachable poses."""
    X_BE = np.asarray(X_BE, dtype=float)
    ok = np.array(reachable_BE(X_BE), dtype=bool)
    ok[ok] = solvable_BE(X_BE[ok])
    return ok
