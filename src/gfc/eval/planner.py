"""Planners: plug-ins of the one evaluation harness (DESIGN.md §7).

A planner turns a task and an observed initial scene into ranked candidate plans. GFC samples
the whole plan from its factors alone — no simulator call while sampling or ranking — and ranks
the candidates by their goal energies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from gfc import geometry as gm
from gfc.compose.field import ComposedField
from gfc.compose.sampling import SampleResult, polish, sample_plan
from gfc.errors import GFCError
from gfc.graph.core import Layout
from gfc.sim.scene import SceneSpec, other_arm
from gfc.tasks.compile import CONSTRAINT_WEIGHT, CompiledTask, ModelLibrary, compile_task
from gfc.tasks.spec import TaskSpec


@dataclass
class Candidate:
    rank: int
    index: int                         # position in the sampler's batch
    goal_energy: float
    sample: dict[str, np.ndarray]      # node -> (dim,) values (free nodes)
    checks_failed: int = 0             # geometric checks failed (clearance, constraints)
    denoising_error: float = 0.0       # tie-break: lower is more typical of the skill data


@dataclass
class Plan:
    planner: str
    compiled: CompiledTask
    candidates: list[Candidate]        # best first
    sample_seconds: float              # the sampler's own wall time, models loaded
    plan_seconds: float                # compile + sample + rank
    info: dict[str, Any] = field(default_factory=dict)


class Planner(Protocol):
    name: str

    def plan(self, task: TaskSpec, scene: SceneSpec, seed: int) -> Plan: ...


#: a constraint left above this energy after the projection is violated: (5 mm / POS_SCALE)²
CONSTRAINT_TOL = 1e-4


def _full(layout: Layout, samples: dict[str, np.ndarray]) -> torch.Tensor:
    x = torch.zeros(next(iter(samples.values())).shape[0], layout.free_dim, dtype=layout.dtype)
    for n, s in layout.free_slices().items():
        x[:, s] = torch.as_tensor(samples[n], dtype=layout.dtype)
    return ComposedField(layout).full(x, 0.0)


def goal_energies(layout: Layout, result: SampleResult) -> np.ndarray:
    """Σ w·d over the goal factors for every candidate (N,); lower is better."""
    xf = _full(layout, result.samples)
    total = torch.zeros(xf.shape[0], dtype=layout.dtype)
    for term in layout.spatial:
        if term.goal:
            total = total + term.weight * term.energy.energy(xf[:, term.idx]).detach()
    return total.numpy().astype(np.float64)


def _terms_met(layout: Layout, samples: dict[str, np.ndarray], keep: Any, tol: float
               ) -> np.ndarray:
    """(N,) bool: every spatial term for which ``keep(term)`` holds within ``tol``."""
    return _terms_unmet(layout, samples, keep, tol) == 0


def _terms_unmet(layout: Layout, samples: dict[str, np.ndarray], keep: Any, tol: float
                 ) -> np.ndarray:
    """(N,) int: how many of the spatial terms for which ``keep(term)`` holds are further
    than ``tol`` from satisfied."""
    xf = _full(layout, samples)
    n = torch.zeros(xf.shape[0], dtype=torch.long)
    for term in layout.spatial:
        if keep(term):
            n += (term.energy.energy(xf[:, term.idx]).detach() > tol).long()
    return n.numpy()


def constraints_met(layout: Layout, samples: dict[str, np.ndarray],
                    min_weight: float = CONSTRAINT_WEIGHT, tol: float = CONSTRAINT_TOL
                    ) -> np.ndarray:
    """(N,) bool: every constraint (a non-goal spatial factor of weight >= ``min_weight``)
    within ``tol`` of satisfied. After the projection a violated one is a conflict the plan
    cannot resolve (two grasps too close on the handle for the hand-over distance, say)."""
    return _terms_met(layout, samples, lambda t: not t.goal and t.weight >= min_weight, tol)


def constraints_unmet(layout: Layout, samples: dict[str, np.ndarray],
                      min_weight: float = CONSTRAINT_WEIGHT, tol: float = CONSTRAINT_TOL
                      ) -> np.ndarray:
    """(N,) int: how many constraints (see :func:`constraints_met`) each candidate violates."""
    return _terms_unmet(layout, samples, lambda t: not t.goal and t.weight >= min_weight, tol)


def checks_met(compiled: CompiledTask, layout: Layout, samples: dict[str, np.ndarray],
               tol: float = CONSTRAINT_TOL) -> np.ndarray:
    """(N,) bool: every factor the task lists as a check (``CompiledTask.checks``: factors
    neither the sampler nor the projection acts on, such as the pour's target held clear of
    the column above its opening) within ``tol`` of satisfied."""
    names = set(compiled.checks)
    return _terms_met(layout, samples, lambda t: t.name in names, tol)


#: goal energies (Σ w·d) below this count as the goal met, and tie: 3.5 mm at w = 2000
GOAL_TIE = 0.1
#: noise levels and draws of the denoising error that breaks ties between candidates
TIE_SIGMAS = (0.02, 0.05, 0.1)
TIE_DRAWS = 4


def denoising_errors(layout: Layout, samples: dict[str, np.ndarray], *, seed: int = 0,
                     sigmas: tuple[float, ...] = TIE_SIGMAS, draws: int = TIE_DRAWS
                     ) -> np.ndarray:
    """(N,) how far each candidate lies from the skill models' data: Σ over temporal factors of
    the mean ‖ε̂(x + σε, σ) − ε‖² over the noise levels ``sigmas`` and ``draws`` noise draws,
    the denoising score-matching loss the models were trained on (a bound on each factor's
    negative log-likelihood, up to constants). Lower is more typical of successful skill data;
    no simulator is involved."""
    xf = _full(layout, samples)
    N = xf.shape[0]
    gen = torch.Generator().manual_seed(int(seed))
    total = torch.zeros(N, dtype=layout.dtype)
    with torch.no_grad():
        for g in layout.groups:
            K, D = g.idx.shape
            xs = ComposedField.group_inputs(g, xf)                      # (N, K, D)
            for sigma in sigmas:
                for _ in range(draws):
                    eps = torch.randn(xs.shape, generator=gen, dtype=xs.dtype)
                    s = g.model.score((xs + sigma * eps).reshape(N * K, D), sigma)
                    err = (sigma * s.reshape(N, K, D) + eps).square().sum((-1, -2))
                    total += err / (len(sigmas) * draws)
    return total.numpy().astype(np.float64)


#: a gripper in a plan: (pose node, grasp node or None): X_WE = X(pose) @ X(grasp)
GripperRef = tuple[str, str | None]


def gripper_pairs(compiled: CompiledTask) -> list[tuple[GripperRef, GripperRef]]:
    """The pairs of grippers that meet at one object: at a hand-over the receiving grasp (on
    the object as the giver holds it) and the giving gripper, at a two-handed pick the two
    grasps on the object."""
    pairs: list[tuple[GripperRef, GripperRef]] = []
    for k, bs in enumerate(compiled.bindings):
        for b in bs:
            if b.call.skill == "regrasp" and b.action and "pre_obj" in b.nodes:
                giver = other_arm(b.call.arm)
                pairs.append(((b.nodes["pre_obj"], b.action),
                              (compiled.versions[k][f"ee({giver})"], None)))
        picks = [b for b in bs if b.call.skill == "pick" and b.action and "pre_obj" in b.nodes]
        if len(picks) == 2 and picks[0].call.args["obj"] == picks[1].call.args["obj"]:
            pairs.append(((picks[0].nodes["pre_obj"], picks[0].action),
                          (picks[1].nodes["pre_obj"], picks[1].action)))
    return pairs


def handovers_clear(compiled: CompiledTask, samples: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: wherever two grippers meet at one object (:func:`gripper_pairs`), their open
    grippers keep clear of each other (:func:`gfc.skills.regrasp.grippers_clear`; geometry of
    the sampled nodes only, no simulator)."""
    from gfc.skills.regrasp import grippers_clear

    n = next(iter(samples.values())).shape[0]

    def pose(ref: GripperRef) -> np.ndarray:
        X = np.broadcast_to(compiled.node_pose(ref[0], samples), (n, 4, 4))
        if ref[1] is not None:
            X = X @ gm.vec9_to_pose(np.broadcast_to(samples[ref[1]], (n, 9)))
        return X

    ok = np.ones(n, dtype=bool)
    for a, b in gripper_pairs(compiled):
        X_a, X_b = pose(a), pose(b)
        ok &= [grippers_clear(X_a[i], X_b[i]) for i in range(n)]
    return ok


def placements_clear(compiled: CompiledTask, samples: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: at every Place, the releasing gripper keeps clear of the table
    (:func:`gfc.skills.place.gripper_clears_table`) and, into a box, keeps its hand and wrist
    clear of the box's walls (:func:`gfc.skills.place.gripper_clears_walls`); geometry of the
    sampled nodes only, no simulator."""
    from gfc.sim.predicates import BOX_INNER
    from gfc.skills.place import covering, gripper_clears_table, gripper_clears_walls

    n = next(iter(samples.values())).shape[0]
    ok = np.ones(n, dtype=bool)
    for bs in compiled.bindings:
        for b in bs:
            if b.call.skill == "place" and "effect_ee" in b.nodes:
                X_WE = np.broadcast_to(compiled.node_pose(b.nodes["effect_ee"], samples),
                                       (n, 4, 4))
                ok &= [gripper_clears_table(X_WE[i]) for i in range(n)]
                if b.call.args["target"] == "table":
                    continue
                box = compiled.scene.object(b.call.args["target"])
                if box.kind in BOX_INNER and not covering(
                        compiled.scene.object(b.call.args["obj"]).kind, box.kind):
                    ok &= [gripper_clears_walls(X_WE[i], box.kind, box.X_WO) for i in range(n)]
    return ok


def grippers_reachable(compiled: CompiledTask, samples: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: every gripper pose the executors will ask IK for has IK on its arm's
    kinematics (:func:`gfc.sim.reach.ik_reachable_BE`: a reached cell of the reachability
    map, then numerical IK; no simulator): a Pick's or ReGrasp's grasp on the object node it
    reads and its pre-grasp stand-off (for a Pick, or both turned half a turn about the
    approach axis, as its executor may take them), a Move's target, a Place's release pose
    (its gripper node) and the pre-place pose above it. The map alone leaves out the roll about the
    approach axis and is coarse: about one in seven of 300 random poses in its reached cells
    had no IK."""
    from gfc.sim.reach import ik_reachable_BE
    from gfc.skills.motion import APPROACH, HALF_TURN, backed_off
    from gfc.skills.place import PRE_PLACE

    n = next(iter(samples.values())).shape[0]
    ok = np.ones(n, dtype=bool)
    for bs in compiled.bindings:
        for b in bs:
            skill = b.call.skill
            if skill not in ("pick", "regrasp", "move", "place") or not b.action:
                continue
            X_BW = gm.inverse(np.asarray(compiled.scene.arm_bases[b.call.arm], dtype=float))
            if skill in ("pick", "regrasp"):
                X_WE = np.broadcast_to(compiled.node_pose(b.nodes["pre_obj"], samples),
                                       (n, 4, 4)) @ gm.vec9_to_pose(samples[b.action])
                # a Pick's grasp as sampled, or its half turn, which the executor takes
                # where the sampled one has no solution (motion.solve_target_or_half_turn);
                # a ReGrasp's as sampled (so turned, a receiving hand met the giver more
                # often)
                plain = ok.copy()
                for Y in (X_WE, backed_off(X_WE, APPROACH)):
                    plain[plain] = ik_reachable_BE((X_BW @ Y)[plain])
                turn = ok & ~plain & (skill == "pick")
                for Y in (X_WE @ HALF_TURN, backed_off(X_WE @ HALF_TURN, APPROACH)):
                    turn[turn] = ik_reachable_BE((X_BW @ Y)[turn])
                ok = plain | turn
                continue
            if skill == "move":                      # the action is X_WE
                poses = [gm.vec9_to_pose(samples[b.action])]
            else:
                X_WE = np.array(np.broadcast_to(
                    compiled.node_pose(b.nodes["effect_ee"], samples), (n, 4, 4)))
                pre = X_WE.copy()
                pre[:, 2, 3] += PRE_PLACE
                poses = [X_WE, pre]
            for X in poses:
                ok[ok] = ik_reachable_BE((X_BW @ X)[ok])
    return ok


#: table placements tried, per candidate, for a placement the projection left overlapping
#: another object, and how far from where it was (m, in x and y; any yaw)
RESEAT_TRIES = 256
RESEAT_RANGE = 0.3


def _terms_energy(terms: list[Any], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The summed energy of ``terms`` per row of the full vector x, and whether any of them is
    violated (above CONSTRAINT_TOL)."""
    es = torch.stack([t.energy.energy(x[:, t.idx]).detach() for t in terms])
    return es.sum(0), (es > CONSTRAINT_TOL).any(0)


def reseat_table_places(compiled: CompiledTask, layout: Layout, samples: dict[str, np.ndarray],
                        *, seed: int = 0) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Move placements on the table that the projection left overlapping other objects to the
    free spot nearby that overlaps least. The projection only descends: a lid pressed
    between two boxes is pushed back by both and stays (Hammer Nail: 13 of 30 top-5
    candidates, 6 scenes, kept the lid 1–7 cm inside a box or the nail). For each such
    candidate RESEAT_TRIES placements — the object shifted by up to RESEAT_RANGE in x and y
    and turned about the vertical — are scored by the placement's clearance factors (the other
    objects and the arms' bases, none of which move); the best replaces it if it is better,
    together with the placed object and the releasing gripper at its grasp. Returns the
    samples and the candidates (row indices) that changed; the caller projects those again.
    No simulator."""
    out = {n: a.copy() for n, a in samples.items()}
    xf = _full(layout, out)
    gen = torch.Generator().manual_seed(int(seed))
    moved: set[int] = set()
    by_name = {f.name: f for f in compiled.graph.spatial}
    for bs in compiled.bindings:
        for b in bs:
            c = b.call
            if c.skill != "place" or c.args.get("target") != "table" or not b.action \
                    or b.action not in out:
                continue
            obj, tag = c.args["obj"], f"@{c.step}"
            terms = [t for t in layout.spatial if not t.goal and t.weight >= CONSTRAINT_WEIGHT
                     and t.name.startswith(f"{obj} clear of ") and t.name.endswith(tag)]
            if not terms:
                continue
            reach = [t for t in layout.spatial if t.name == f"ee({c.arm}) within reach {tag}"]
            sl = layout.slices[b.action]
            _, bad = _terms_energy(terms, xf)
            release = by_name.get(f"released {obj} ({c.arm}) {tag}")
            for i in torch.nonzero(bad).flatten().tolist():
                X_OG = None if release is None else compiled.node_pose(
                    release.nodes[2], {n: arr[i] for n, arr in out.items()})
                v = xf[i, sl].clone()                                  # (9,) the action X_WO
                trial = v.repeat(RESEAT_TRIES, 1)
                shift = (torch.rand(RESEAT_TRIES - 1, 2, generator=gen, dtype=v.dtype) * 2 - 1
                         ) * RESEAT_RANGE / gm.POS_SCALE
                trial[1:, :2] += shift
                yaw = (torch.rand(RESEAT_TRIES - 1, generator=gen, dtype=v.dtype) * 2 - 1) * np.pi
                cz, sz = torch.cos(yaw), torch.sin(yaw)
                for k in (3, 6):                                      # both rotation columns
                    cx, cy = trial[1:, k].clone(), trial[1:, k + 1].clone()
                    trial[1:, k], trial[1:, k + 1] = cz * cx - sz * cy, sz * cx + cz * cy
                rows = xf[i].repeat(RESEAT_TRIES, 1)
                rows[:, sl] = trial
                e, _ = _terms_energy(terms, rows)
                ee = b.nodes.get("effect_ee")
                if X_OG is not None and ee in layout.slices and reach:
                    # the releasing gripper there, at its grasp, within the arm's reach too
                    X_WE = gm.vec9_to_pose(trial.numpy()) @ X_OG
                    rows[:, layout.slices[ee]] = torch.as_tensor(gm.pose_to_vec9(X_WE),
                                                                 dtype=rows.dtype)
                    e = e + _terms_energy(reach, rows)[0]
                best = int(torch.argmin(e))
                if best == 0 or not bool(e[best] < e[0]):
                    continue
                moved.add(i)
                new = trial[best].numpy().astype(out[b.action].dtype)
                out[b.action][i] = new
                if b.nodes.get("effect_obj") in out:
                    out[b.nodes["effect_obj"]][i] = new
                if X_OG is not None and b.nodes.get("effect_ee") in out:
                    out[b.nodes["effect_ee"]][i] = gm.pose_to_vec9(gm.vec9_to_pose(new) @ X_OG)
                xf[i, sl] = trial[best]
    return out, np.array(sorted(moved), dtype=int)


#: turns about the long axis of the part a grasp closes on at which a grasp the projection
#: left unsquare is tried again, from where the sampler had it
SQUARE_ROLLS = (np.pi / 2, -np.pi / 2, np.pi)


def rolled_about_part(kind: str, X_OG: np.ndarray, angle: float) -> np.ndarray | None:
    """X_OG turned by ``angle`` about the long axis of the part of ``kind`` nearest the grasp
    frame's origin, through that part's centre line (the fingers then close across another
    pair of its sides); None where that part is no bar (no long axis, GraspClear's
    LONG_AXIS_RATIO, or a segment of a ring wall, which a grasp closes across radially)."""
    from gfc.compose.spatial import long_axis
    from gfc.sim.objects import KINDS

    k = KINDS[kind]
    p = np.asarray(X_OG, dtype=float)[:3, 3]
    best: tuple[float, Any, np.ndarray] | None = None
    for part in k.parts:
        if part.shape != "box":
            continue
        X_OP = k.part_pose_O(part)
        q = gm.inverse(X_OP)[:3, :3] @ p + gm.inverse(X_OP)[:3, 3]
        d = float(np.linalg.norm(np.maximum(np.abs(q) - np.asarray(part.size) / 2, 0.0)))
        if best is None or d < best[0]:
            best = (d, part, X_OP)
    if best is None:
        return None
    _, part, X_OP = best
    k_long = long_axis(part.size)
    if k_long is None or part.ring_centre is not None:
        return None
    a = X_OP[:3, :3][:, k_long]
    c = X_OP[:3, 3]
    on_line = c + a * float((p - c) @ a)
    R = Rotation.from_rotvec(a * angle).as_matrix()
    turn = gm.make(on_line - R @ on_line, R)
    return turn @ np.asarray(X_OG, dtype=float)


def resquare_grasps(compiled: CompiledTask, layout: Layout, sampled: dict[str, np.ndarray],
                    projected: dict[str, np.ndarray], *, steps: int
                    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Candidates whose projection left a grasp off square (its ``grasp clear of`` term
    violated): the projection slides between two modes of a grasp where the constraints of a
    later skill oppose the one the sampler chose (a hand-over grasp from the side, fingers
    closing across the handle's height, then placed flat in a box: projected, it rolled 40
    degrees onto the handle's edges). For each, the sampled grasp turned by each of
    SQUARE_ROLLS about the part's long axis is projected again from the sampled plan, and the
    one that leaves the fewest constraints unmet (then the least constraint energy) replaces
    the candidate if it leaves fewer than the candidate does. Returns the samples and the rows
    that changed. No simulator."""
    out = {n: a.copy() for n, a in projected.items()}
    keep = [t for t in layout.spatial if not t.goal and t.weight >= CONSTRAINT_WEIGHT]

    def judged(xf: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per row: how many constraints are unmet, and their summed energy."""
        es = torch.stack([t.energy.energy(xf[:, t.idx]).detach() for t in keep])
        return (es > CONSTRAINT_TOL).sum(0), es.sum(0)

    xf = _full(layout, out)
    base_n, _ = judged(xf)
    tries: list[tuple[int, dict[str, np.ndarray]]] = []
    by_name = {t.name: t for t in layout.spatial}
    for bs in compiled.bindings:
        for b in bs:
            c = b.call
            if c.skill not in ("pick", "regrasp") or not b.action or b.action not in out:
                continue
            term = by_name.get(f"grasp clear of {c.args['obj']} ({c.arm}) @{c.step}")
            if term is None:
                continue
            kind = compiled.scene.object(c.args["obj"]).kind
            bad = (term.energy.energy(xf[:, term.idx]).detach() > CONSTRAINT_TOL).numpy()
            for i in np.flatnonzero(bad):
                X_OG = gm.vec9_to_pose(np.asarray(sampled[b.action][i], dtype=float))
                for angle in SQUARE_ROLLS:
                    X = rolled_about_part(kind, X_OG, angle)
                    if X is None:
                        break
                    row = {n: a[i].copy() for n, a in sampled.items()}
                    row[b.action] = gm.pose_to_vec9(X).astype(row[b.action].dtype)
                    tries.append((int(i), row))
    if not tries:
        return out, np.zeros(0, dtype=int)
    batch = {n: np.stack([r[n] for _, r in tries]) for n in out}
    batch = polish(layout, batch, steps=steps, min_weight=CONSTRAINT_WEIGHT, equal=True,
                   goals=True, reads=POLISH_READS)
    n_unmet, e = judged(_full(layout, batch))
    changed: list[int] = []
    for i in sorted({i for i, _ in tries}):
        js = [j for j, (r, _) in enumerate(tries) if r == i]
        j = min(js, key=lambda j: (int(n_unmet[j]), float(e[j])))
        if n_unmet[j] < base_n[i]:
            for n in out:
                out[n][i] = batch[n][j]
            changed.append(i)
    return out, np.array(changed, dtype=int)


#: most projection steps per plan (it stops early once every candidate has settled). At 120
#: the Pot carry's rigid ties were still unmet in most candidates: Pot Reorientation, 20
#: trials, 45% / 75% (top-1 / top-5) at 120 steps against 60% / 95% at 400
POLISH_STEPS = 400
#: whether the projection keeps the factors' read-only nodes (the grasps, in the rigid ties
#: that carry objects) read only. Moved by the ties, Pour Cup's broken ties after the
#: projection fell from 7 of 10 candidates to 4, but the moved grasps failed: 24 of 40 picks
#: (8 trials) slipped or closed on nothing, against 5 of 40 with the grasps read only
POLISH_READS = True


class GFCPlanner:
    """Generative Factor Chaining: compose the skill factors, sample N plans, rank by goal."""

    def __init__(self, library: ModelLibrary, *, candidates: int = 10, steps: int = 50,
                 sampler: str = "sde", polish_steps: int = POLISH_STEPS,
                 **sampler_options: Any) -> None:
        if candidates < 1:
            raise GFCError(f"candidates must be >= 1, got {candidates}")
        self.library, self.candidates, self.steps = library, candidates, steps
        self.sampler, self.options = sampler, sampler_options
        self.polish_steps = polish_steps
        self.name = "gfc" if sampler == "sde" and not sampler_options else f"gfc-{sampler}"

    def plan(self, task: TaskSpec, scene: SceneSpec, seed: int) -> Plan:
        t0 = time.perf_counter()
        compiled = compile_task(task, scene, self.library)
        layout = compiled.graph.compile()
        res = sample_plan(layout, self.candidates, steps=self.steps, sampler=self.sampler,
                          seed=seed, denoise=True, **self.options)
        # every candidate projected onto its constraints (no simulator), then ranked
        sampled = res.samples
        res.samples = polish(layout, res.samples, steps=self.polish_steps,
                             min_weight=CONSTRAINT_WEIGHT, equal=True, goals=True,
                             reads=POLISH_READS)
        res.samples, squared = resquare_grasps(compiled, layout, sampled, res.samples,
                                               steps=self.polish_steps)
        res.samples, rows = reseat_table_places(compiled, layout, res.samples, seed=seed)
        if len(rows):                            # the moved candidates projected again
            again = polish(layout, {n: a[rows] for n, a in res.samples.items()},
                           steps=self.polish_steps, min_weight=CONSTRAINT_WEIGHT, equal=True,
                           goals=True, reads=POLISH_READS)
            for n, a in again.items():
                res.samples[n][rows] = a
        reseated = len(rows)
        energy = goal_energies(layout, res)
        clear = handovers_clear(compiled, res.samples)
        placeable = placements_clear(compiled, res.samples)
        unmet = constraints_unmet(layout, res.samples)
        met = unmet == 0
        reach = grippers_reachable(compiled, res.samples)
        checked = checks_met(compiled, layout, res.samples)
        # goal satisfaction first among the candidates that fail fewest of the geometric
        # checks: meeting grippers clear, placing grippers clear of the table, each
        # constraint met (one check each: over 3 Hammer Nail v1 scenes, 18 of the 30
        # candidates left 5-12 constraints unmet, and when all of them counted as one check,
        # one with 7 unmet and its goal unmet (energy 9.1) ranked first), gripper poses in the
        # arms' reach, the task's checks met
        failed = (~clear).astype(int) + (~placeable) + unmet + (~reach) + (~checked)
        # among equally good candidates (goal met, or equal goal energy) the one the skill
        # models find most typical of their data
        typical = denoising_errors(layout, res.samples, seed=seed)
        goal_key = np.where(energy < GOAL_TIE, 0.0, energy)
        order = np.lexsort((typical, goal_key, failed))
        cands = [Candidate(r, int(i), float(energy[i]),
                           {n: a[i] for n, a in res.samples.items()}, int(failed[i]),
                           float(typical[i]))
                 for r, i in enumerate(order)]
        return Plan(self.name, compiled, cands, res.seconds, time.perf_counter() - t0,
                    {"sampler": self.sampler, "steps": self.steps, "polish_steps":
                     self.polish_steps, "handovers_clear": int(clear.sum()),
                     "placements_clear": int(placeable.sum()),
                     "constraints_met": int(met.sum()), "reachable": int(reach.sum()),
                     "checks_met": int(checked.sum()),
                     "reseated": reseated, "resquared": int(len(squared)),
                     **self.options})
