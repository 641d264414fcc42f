"""``gfc eval-skills``: each skill model's own samples, executed from fresh scenes.

For every model of the library and every trial: a fresh random scene (the collection's scene
generator, with seeds no collection chunk uses) and the skill's setup (what the skill needs to
hold: a Pick for Move / Place, the hook for Push / Pull, the other arm holding the object at a
hand-over pose for ReGrasp); then the model's pre-condition nodes are fixed to the observed
values and its action (and effects) sampled by the GFC sampler on a one-factor graph; the
action is executed in the simulator and its outcome recorded. Trials whose setup fails are
counted apart (``setup_failed``) and not as trials of the model.

Pick, Place, Move, Push and Pull sample ``CANDIDATES`` per trial and execute the first that
keeps clear of what the model does not see, by geometry alone, as the planner's factors
judge it, and that the arm reaches (the wrist's reach and the reachability map;
:func:`pick_clear`, :func:`place_clear`, :func:`move_clear`, :func:`hook_clear`,
:func:`choose_candidate`). The object a Move, Place or ReGrasp acts on is held by the
collection's own set-up grasp (``HELD_GRASP_DOMAIN`` in :mod:`gfc.data.episodes`).

ReGrasp's model sees the giving gripper (pre node ``other_ee``); as the planner's checks do,
the first of ``REGRASP_CANDIDATES`` candidates whose gripper boxes are clear of the giving
gripper's (:func:`gfc.skills.regrasp.grippers_clear`), whose wrist the receiver reaches
(:func:`gfc.tasks.compile.wrist_within_reach`) and whose grasp lies in the receiver's
reachability map (:mod:`gfc.sim.reach`) is executed, one that closes on the object as a
Pick's (``grasp_clear``) first (no simulator call; see :func:`choose_regrasp`). A Pick's own
trial closes on its grasp or the grasp's half turn, as a plan's executor does
(``Pick.execute(symmetric=True)``); set-ups close on the grasp as drawn, as the collector does.
"""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gfc import geometry as gm
from gfc.data.episodes import _Chunk, hook_grasp, layout, on_table, teleport
from gfc.data.library import LibraryEntry, SkillLibrary
from gfc.data.models import ModelKey
from gfc.geometry import Array
from gfc.skills.base import SkillOutcome
from gfc.skills.move import Move
from gfc.skills.pick import Pick
from gfc.skills.place import Place
from gfc.skills.push_pull import Pull, Push
from gfc.skills.regrasp import ReGrasp

REGRASP_CANDIDATES = 16
#: candidates sampled per Pick, Place, Move, Push and Pull trial; the first clear by geometry
#: is executed (:func:`choose_candidate`)
CANDIDATES = 8
EVAL_SEED_OFFSET = 1_000_003


@dataclass
class ModelResult:
    name: str
    skill: str
    object: str
    target: str | None
    trials: int = 0
    success: int = 0
    type1: int = 0
    type2: int = 0
    type3: int = 0
    setup_failed: int = 0
    arms: dict[str, int] = field(default_factory=lambda: {"left": 0, "right": 0})
    reasons: dict[str, int] = field(default_factory=dict)
    sample_seconds: float = 0.0

    def add(self, arm: str, o: SkillOutcome) -> None:
        self.trials += 1
        self.arms[arm] += 1
        setattr(self, o.status.value, getattr(self, o.status.value) + 1)
        if not o.ok:
            why = f"{o.status.value}: {o.reason.split('(')[0].strip()[:60]}"
            self.reasons[why] = self.reasons.get(why, 0) + 1

    def row(self) -> dict[str, Any]:
        arm = "both" if all(self.arms.values()) else max(self.arms, key=self.arms.__getitem__)
        return {"skill": self.skill, "object": self.object, "target": self.target,
                "model": self.name, "arm": arm, "arms": self.arms, "trials": self.trials,
                "success": self.success / self.trials if self.trials else 0.0,
                "successes": self.success, "type1": self.type1, "type2": self.type2,
                "type3": self.type3, "setup_failed": self.setup_failed,
                "reasons": dict(sorted(self.reasons.items(), key=lambda kv: -kv[1])),
                "sample_seconds": round(self.sample_seconds, 3)}


def condition_and_sample(model: Any, entry: LibraryEntry, observed: dict[str, Array], n: int,
                         *, sampler: str, steps: int, seed: int,
                         options: dict[str, Any]) -> dict[str, np.ndarray]:
    """Sample a model's free nodes given its observed pre-condition nodes (one-factor graph)."""
    from gfc.compose import sample_plan
    from gfc.graph import FactorGraph, Node, TemporalFactor

    names, dims = entry.node_names, entry.node_dims
    roles = tuple(nd["role"] for nd in entry.signature["nodes"])
    nodes = {nm: Node(nm, d, observed=np.asarray(observed[nm], dtype=float)
                      if nm in observed else None) for nm, d in zip(names, dims, strict=True)}
    graph = FactorGraph(nodes, [TemporalFactor(entry.name, names, model, roles)])
    # denoised to σ = 0, as the planner executes its samples
    res = sample_plan(graph, n, steps=steps, sampler=sampler, seed=seed, denoise=True,
                      **options)
    return {k: np.asarray(v) for k, v in res.samples.items()}


def choose_regrasp(X_WB: Array, X_WO: Array, X_WE_giver: Array, actions: np.ndarray,
                   kind: str) -> int:
    """The candidate grasp a hand-over executes, by geometry alone (as the planner's checks
    judge it): the first whose open gripper keeps clear of the giver's, whose wrist the
    receiver reaches, whose grasp and pre-grasp have IK for the receiver
    (:func:`gfc.sim.reach.ik_reachable_BE`) and which closes on the object (``grasp_clear``,
    as at a Pick); failing that, the first such one that may not close on it; then the same
    two with IK only for the grasp turned half a turn about the approach axis (as the
    executor turns it); the first clear one within the wrist's reach, the first clear one,
    the first."""
    from gfc.sim.reach import ik_reachable_BE
    from gfc.skills.motion import APPROACH, HALF_TURN, backed_off
    from gfc.skills.regrasp import grippers_clear
    from gfc.tasks.compile import energy_met, grasp_clear, wrist_within_reach

    G = gm.vec9_to_pose(actions)
    X_WE = X_WO @ G                                            # every candidate at once
    clear = [i for i in range(len(actions)) if grippers_clear(X_WE[i], X_WE_giver)]
    X_BW = gm.inverse(X_WB)
    reach = [i for i in clear if wrist_within_reach(X_BW @ X_WE[i])]
    X_BE = X_BW @ X_WE
    mapped = ik_reachable_BE(X_BE) & ik_reachable_BE(backed_off(X_BE, APPROACH))
    # the executor turns the hand half a turn where the grasp as sampled has no solution
    # (gfc.skills.motion.solve_target_or_half_turn): such a candidate only after those
    # reached as sampled (so turned, the receiving hand met the giver more often)
    X_flip = X_BE @ HALF_TURN
    flip = ~mapped & ik_reachable_BE(X_flip) & ik_reachable_BE(backed_off(X_flip, APPROACH))
    holds = grasp_clear(kind)
    tiers = []
    for ok in (mapped, flip):
        in_map = [i for i in reach if ok[i]]
        tiers += [[i for i in in_map if energy_met(holds, G[i])], in_map]
    return next((t for t in (*tiers, reach, clear) if t), [0])[0]


def in_reach(X_WB: Array, *X_WE: Array) -> bool:
    """Whether the arm reaches each of these gripper poses: the wrist within reach (the
    planner's WithinReach, :func:`gfc.tasks.compile.wrist_within_reach`), the pose in the
    arm's reachability map and with IK there (:func:`gfc.sim.reach.ik_reachable_BE`, as
    the planner's ranking checks it)."""
    from gfc.sim.reach import ik_reachable_BE
    from gfc.tasks.compile import wrist_within_reach

    X_BE = gm.inverse(X_WB) @ np.stack(X_WE)
    return all(wrist_within_reach(X) for X in X_BE) and bool(np.all(ik_reachable_BE(X_BE)))


def pick_clear(world: Any, arm: str, obj: str, X_OG: Array) -> tuple[bool, bool]:
    """(clear, reached) of one Pick candidate, by geometry alone, as the planner's Pick
    factors judge it (:meth:`gfc.tasks.compile._Builder.skill_constraints`): the open gripper
    clear of the object's own parts with a part between its fingers (``grasp_clear``), above
    the table top by PICK_ABOVE_MARGIN, clear of the walls of the box it lies in and of the
    boxes near it, the wrist at the grasp and the pre-grasp clear of the arm's base column;
    ``reached``: the grasp and the pre-grasp in reach (:func:`in_reach`)."""
    from gfc.compose.spatial import GraspClearOfColumn, GripperAbove
    from gfc.sim.scene import ObjectSpec
    from gfc.skills.motion import APPROACH, backed_off
    from gfc.skills.regrasp import GRIPPER_BOXES_E
    from gfc.tasks.compile import (
        COLUMN_RADIUS,
        COLUMN_TOP,
        PICK_ABOVE_MARGIN,
        WRIST_E,
        box_holding,
        boxes_near,
        energy_met,
        grasp_clear,
        grasp_clear_of_walls,
    )

    kind = world.kinds[obj]
    X_WO = world.object_pose(obj)
    X_WE = X_WO @ np.asarray(X_OG, dtype=float)
    reached = in_reach(world.X_WB[arm], X_WE, backed_off(X_WE, APPROACH))
    if not (energy_met(grasp_clear(kind), X_OG)
            and energy_met(GripperAbove(GRIPPER_BOXES_E, 0.0, PICK_ABOVE_MARGIN), X_WO, X_OG)):
        return False, reached
    axis = world.X_WB[arm][:2, 3]
    for point in (WRIST_E, (0.0, 0.0, WRIST_E[2] - APPROACH)):
        if not energy_met(GraspClearOfColumn(axis, COLUMN_TOP, COLUMN_RADIUS, point), X_WO, X_OG):
            return False, reached
    scene = [ObjectSpec(o, k, world.object_pose(o)) for o, k in world.kinds.items() if o != obj]
    box = box_holding(scene, kind, X_WO)
    for b in ([box] if box is not None else []) + boxes_near(scene, X_WO, exclude=box):
        if not energy_met(grasp_clear_of_walls(X_WO, b), X_OG):
            return False, reached
    return reached, reached


def _bounds_overlap(a: tuple[Array, Array], b: tuple[Array, Array]) -> bool:
    """Whether two axis-aligned bounds (lo, hi) in W overlap (oriented boxes:
    :func:`gfc.geometry.boxes_overlap`)."""
    return bool(np.all(a[0] < b[1]) and np.all(b[0] < a[1]))


def place_clear(world: Any, arm: str, obj: str, target: str, X_TO: Array) -> tuple[bool, bool]:
    """(clear, reached) of one Place candidate, by geometry alone, as the planner's factors
    judge a placement on the table: its footprint PLACE_CLEARANCE from every other object's
    and from both arms' bases, on the table's top, the open gripper clear of the table at the
    release; into a box: the hand clear of the box's walls. ``reached``: the gripper in reach
    at the release (:func:`in_reach`), aimed as Place aims it, by the object's pose in the
    fingers now."""
    from gfc.skills.place import (
        gripper_clears_table,
        gripper_clears_walls,
        in_hand,
        target_frame,
    )
    from gfc.tasks.compile import (
        BASE_FOOTPRINT,
        PLACE_CLEARANCE,
        FootprintsApart,
        energy_met,
        footprint,
        footprint_in_W,
        footprints_apart,
        on_table_top,
    )

    X_WO = target_frame(world, target) @ X_TO
    X_WE = X_WO @ gm.inverse(in_hand(world, arm, obj))     # as Place.execute aims
    reached = in_reach(world.X_WB[arm], X_WE)
    kind = world.kinds[obj]
    if target != "table":
        return reached and gripper_clears_walls(X_WE, world.kinds[target],
                                                world.object_pose(target)), reached
    if not (gripper_clears_table(X_WE) and energy_met(on_table_top(kind), X_WO)):
        return False, reached
    for other, k in world.kinds.items():
        if other != obj and not energy_met(footprints_apart(kind, k, PLACE_CLEARANCE), X_WO,
                                             world.object_pose(other)):
            return False, reached
    ca, ha = footprint(kind)
    for X_WB in world.X_WB.values():
        cb, hb = footprint_in_W(X_WB, *BASE_FOOTPRINT)
        if not energy_met(FootprintsApart(ca, ha, cb, hb, PLACE_CLEARANCE), X_WO, np.eye(4)):
            return False, reached
    return reached, reached


def move_clear(world: Any, arm: str, X_BE: Array) -> tuple[bool, bool]:
    """(clear, reached) of one Move candidate, by geometry alone: the held object's bounds
    above the table's top and apart from every other object's; ``reached``: the gripper in
    reach (:func:`in_reach`)."""
    from gfc.sim import predicates as pr

    reached = in_reach(world.X_WB[arm], world.X_WB[arm] @ X_BE)
    held = world.held[arm]
    if held is None:
        return reached, reached
    X_WO = world.X_WB[arm] @ X_BE @ held.X_EO
    box = pr.world_aabb(world.kinds[held.obj], X_WO)
    if box[0][2] < 0.0:
        return False, reached
    for other, k in world.kinds.items():
        if other != held.obj and _bounds_overlap(box, pr.world_aabb(k, world.object_pose(other))):
            return False, reached
    return reached, reached


def hook_clear(world: Any, arm: str, tool: str, obj: str, params: Array) -> tuple[bool, bool]:
    """(clear, reached) of one Push / Pull candidate, by geometry alone: the tool set down at
    the parameters (:func:`gfc.skills.push_pull.hook_down_pose`) keeps its parts (oriented
    boxes) off the object's; ``reached``: the gripper in reach there (:func:`in_reach`)."""
    from gfc.compose.spatial import part_boxes_O
    from gfc.sim.objects import KINDS
    from gfc.skills.push_pull import hook_down_pose

    X_WT = hook_down_pose(world, arm, tool, params)
    X_WE = X_WT @ gm.inverse(world.held[arm].X_EO)
    reached = in_reach(world.X_WB[arm], X_WE)
    X_WO = world.object_pose(obj)
    meets = any(gm.boxes_overlap(X_WT @ np.asarray(Xa), ha, X_WO @ np.asarray(Xb), hb, 0.0)
                for Xa, ha in part_boxes_O(KINDS[world.kinds[tool]])
                for Xb, hb in part_boxes_O(KINDS[world.kinds[obj]]))
    return reached and not meets, reached


def choose_candidate(checks: list[tuple[bool, bool]]) -> int:
    """The first candidate that is clear and reached; failing that the first reached one,
    the first."""
    return next((i for i, (c, r) in enumerate(checks) if c and r),
                next((i for i, (_, r) in enumerate(checks) if r), 0))


def evaluate_model(lib: SkillLibrary, entry: LibraryEntry, trials: int, seed: int, *,
                   sampler: str = "sde", steps: int = 50,
                   options: dict[str, Any] | None = None, bar: tqdm | None = None,
                   hold: str = "friction") -> ModelResult:
    """Sample ``entry``'s model in ``trials`` fresh scenes and execute each sample in a world
    whose grasps hold by ``hold`` (gfc.sim.world.HOLDS)."""
    key: ModelKey = entry.key
    model = lib.model(entry.skill, entry.object, entry.target)
    out = ModelResult(entry.name, entry.skill, entry.object, entry.target)
    base = seed * 7919 + EVAL_SEED_OFFSET + zlib.crc32(entry.name.encode())
    c = _Chunk(key, -1, base, hold=hold)
    w, obj = c.world, key.obj
    try:
        for t in range(trials):
            c.rng = np.random.default_rng([base, t])
            arm = layout(w, key, c.rng)
            observed: dict[str, Array] = {}
            ok = True
            if key.skill in ("move", "place"):
                ok = c.setup_pick(arm, obj, c._grasp_sampler(w.kinds[obj]))
            elif key.skill in ("push", "pull"):
                tool = key.tool or "hook"
                ok = c.setup_pick(arm, tool, lambda: hook_grasp(c.rng))
                if ok:
                    from gfc.data.episodes import _free_spot, _radius, in_base

                    placed = [(gm.position(w.object_pose(tool))[:2], _radius(tool))]
                    xy = _free_spot(c.rng, obj, placed,
                                    in_base(w, arm, (0.4, -0.35), (0.7, 0.35), c.rng))
                    if xy is not None:
                        teleport(w, {obj: on_table(obj, *xy, yaw=c.rng.uniform(-np.pi, np.pi))})
                        w.settle(30)
            elif key.skill == "regrasp":
                giver = arm
                ok = c.setup_pick(giver, obj, c._grasp_sampler(w.kinds[obj])) and \
                    c.handover_pose(giver, obj)
                arm = w.other(giver)
            if not ok:
                out.setup_failed += 1
                if bar is not None:
                    bar.update(1)
                continue
            from gfc.data.episodes import ee_B, obj_B, target_B, vec_B

            for nm in entry.node_names:
                if not nm.startswith("pre_"):
                    continue
                role = nm[4:]
                if role == "obj":
                    observed[nm] = obj_B(w, arm, obj)
                elif role == "ee":
                    observed[nm] = ee_B(w, arm)
                elif role == "other_ee":
                    observed[nm] = vec_B(w, arm, w.ee_pose(w.other(arm)))
                elif role == "tool":
                    observed[nm] = obj_B(w, arm, key.tool or "hook")
                elif role == "target":
                    observed[nm] = target_B(w, arm, key.target or "table")
            n = {"regrasp": REGRASP_CANDIDATES, "pick": CANDIDATES, "place": CANDIDATES,
                 "move": CANDIDATES, "push": CANDIDATES, "pull": CANDIDATES}.get(key.skill, 1)
            t0 = time.perf_counter()
            smp = condition_and_sample(model, entry, observed, n, sampler=sampler, steps=steps,
                                       seed=int(base + t), options=options or {})
            out.sample_seconds += time.perf_counter() - t0
            a = smp["action"]
            pick_i = 0
            if key.skill == "regrasp":
                pick_i = choose_regrasp(w.X_WB[arm], w.object_pose(obj),
                                        w.ee_pose(w.other(arm)), a, w.kinds[obj])
            elif key.skill == "pick":
                pick_i = choose_candidate([pick_clear(w, arm, obj, gm.vec9_to_pose(v))
                                           for v in a])
            elif key.skill == "place":
                pick_i = choose_candidate([place_clear(w, arm, obj, key.target or "table",
                                                       gm.vec9_to_pose(v)) for v in a])
            elif key.skill == "move":
                pick_i = choose_candidate([move_clear(w, arm, gm.vec9_to_pose(v)) for v in a])
            elif key.skill in ("push", "pull"):
                pick_i = choose_candidate([hook_clear(w, arm, key.tool or "hook", obj, v)
                                           for v in a])
            act = a[pick_i]
            if key.skill == "pick":
                o = Pick.execute(w, arm, obj, gm.vec9_to_pose(act), symmetric=True)
            elif key.skill == "move":
                o = Move.execute(w, arm, gm.vec9_to_pose(act))
            elif key.skill == "place":
                o = Place.execute(w, arm, obj, key.target or "table", gm.vec9_to_pose(act))
            elif key.skill == "regrasp":
                o = ReGrasp.execute(w, arm, obj, gm.vec9_to_pose(act))
            else:
                skill = Push if key.skill == "push" else Pull
                o = skill.execute(w, arm, key.tool or "hook", obj, np.asarray(act, dtype=float))
            out.add(arm, o)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{entry.name} {out.success}/{out.trials}")
    finally:
        w.close()
    return out


def _settings_key(lib: SkillLibrary, trials: int, seed: int, sampler: str, steps: int,
                  options: dict[str, Any], hold: str = "friction") -> str:
    """What a finished model row depends on: a row logged under another key is run again
    (rows logged before the hold was a setting were of the friction hold)."""
    settings = {"library": str(lib.root), "trials": trials, "seed": seed,
                "sampler": sampler, "steps": steps, "options": options}
    if hold != "friction":
        settings["hold"] = hold
    return json.dumps(settings, sort_keys=True)


def _evaluate_in_worker(root: str, name: str, trials: int, seed: int, sampler: str, steps: int,
                        options: dict[str, Any], hold: str) -> dict[str, Any]:
    from gfc.data.library import load_library

    lib = load_library(root)
    entry = next(e for e in lib.entries if e.name == name)
    return evaluate_model(lib, entry, trials, seed, sampler=sampler, steps=steps,
                          options=options, hold=hold).row()


def _read_rows(path: Path, key: str) -> dict[str, dict[str, Any]]:
    from gfc.data.store import read_jsonl

    rows: dict[str, dict[str, Any]] = {}
    for rec in read_jsonl(path):
        row = rec.get("row")
        if isinstance(row, dict) and rec.get("settings") == key and "model" in row:
            rows[row["model"]] = row
    return rows


def eval_skills(lib: SkillLibrary, trials: int, seed: int, out_dir: str | Path, *,
                models: list[str] | None = None, sampler: str = "sde", steps: int = 50,
                options: dict[str, Any] | None = None, progress: bool = True,
                workers: int = 1, hold: str = "friction") -> dict[str, Any]:
    """Evaluate the library's models (or ``models``) and write ``out_dir/skills.json``.

    Each finished model's row is appended to ``out_dir/skills.jsonl`` as it completes, so an
    interrupted run, started again with the same settings, evaluates only the models it had
    not finished. With ``workers`` > 1 the models run in that many processes (one model per
    process at a time); a model's trials and seeds do not depend on which process runs it.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    opts = options or {}
    entries = [e for e in lib.entries if models is None or e.name in models]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "skills.jsonl"
    key = _settings_key(lib, trials, seed, sampler, steps, opts, hold)
    done = _read_rows(log, key)
    todo = [e for e in entries if e.name not in done]
    bar = tqdm(total=trials * len(entries), initial=trials * (len(entries) - len(todo)),
               desc="eval-skills", unit="trial", disable=not progress, dynamic_ncols=True)
    t0 = time.perf_counter()

    def record(row: dict[str, Any], fh: Any) -> None:
        fh.write(json.dumps({"settings": key, "row": row}) + "\n")
        fh.flush()
        done[row["model"]] = row

    try:
        from gfc.data.store import open_jsonl_append

        with open_jsonl_append(log) as fh:
            if workers == 1 or len(todo) <= 1:
                for e in todo:
                    record(evaluate_model(lib, e, trials, seed, sampler=sampler, steps=steps,
                                          options=opts, bar=bar, hold=hold).row(), fh)
            else:
                from concurrent.futures import ProcessPoolExecutor, as_completed
                from multiprocessing import get_context

                from gfc.data.collect import _init_worker  # one thread each, OMPL quiet

                # a fresh process per model: the motion planner's random numbers come from
                # one sequence per process (gfc.sim.motion), so a model evaluated after others
                # in one process would execute differently
                with ProcessPoolExecutor(max_workers=min(workers, len(todo)),
                                         mp_context=get_context("spawn"),
                                         initializer=_init_worker,
                                         max_tasks_per_child=1) as pool:
                    futs = [pool.submit(_evaluate_in_worker, str(lib.root), e.name, trials,
                                        seed, sampler, steps, opts, hold) for e in todo]
                    failed: list[BaseException] = []
                    for f in as_completed(futs):
                        exc = f.exception()
                        if exc is not None:     # the other models' rows are still kept
                            failed.append(exc)
                            continue
                        row = f.result()
                        record(row, fh)
                        bar.update(trials)
                        bar.set_postfix_str(f"{row['model']} {row['successes']}/{row['trials']}")
                    if failed:
                        raise failed[0]
    finally:
        bar.close()
    rows = [done[e.name] for e in entries]
    succ = [r["success"] for r in rows]
    report = {"trials": trials, "seed": seed, "sampler": sampler, "steps": steps,
              "sampler_options": opts, "hold": hold, "library": str(lib.root),
              "workers": workers,
              "mean_success": float(np.mean(succ)) if succ else 0.0,
              "min_success": float(np.min(succ)) if succ else 0.0,
              "seconds": round(time.perf_counter() - t0, 1), "skills": rows}
    from gfc.data.store import atomic_write

    atomic_write(out / "skills.json", (json.dumps(report, indent=1) + "\n").encode())
    return report
