"""The evaluation harness: trials, top-k execution, the per-step table, resuming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gfc import geometry as gm
from gfc.eval.harness import TrialConfig, evaluate, format_table, run_trial
from gfc.eval.planner import Candidate, Plan
from gfc.sim.scene import SceneSpec
from gfc.tasks.compile import compile_task
from gfc.tasks.spec import TaskSpec
from test_tasks import StubLibrary


class ScriptedPlanner:
    """Two hand-written candidates: a bad grasp ranked first, the scripted hand-over second."""

    name = "scripted"

    def plan(self, task: TaskSpec, scene: SceneSpec, seed: int) -> Plan:
        from gfc.skills.scripted import HAMMER_NEAR_HEAD, HAMMER_TAIL, HANDOVER_X_WO

        ct = compile_task(task, scene, StubLibrary())
        actions = {b.call.skill: b.action for step in ct.bindings for b in step}
        good = {n: np.zeros(ct.graph.nodes[n].dim) for n in ct.graph.free_nodes()}
        good[actions["pick"]] = gm.pose_to_vec9(HAMMER_NEAR_HEAD)
        good[actions["move"]] = gm.pose_to_vec9(HANDOVER_X_WO @ HAMMER_NEAR_HEAD)
        good[actions["regrasp"]] = gm.pose_to_vec9(HAMMER_TAIL)
        good[actions["place"]] = gm.pose_to_vec9(gm.make((0.079, 0.0, 0.02)))
        # the hammer in the left hand before the move, as the pick leaves it: a Move reads
        # the plan's grasp from these nodes
        move = next(b for step in ct.bindings for b in step if b.call.skill == "move")
        X_WO = scene.object("hammer").X_WO
        good[move.nodes["pre_obj"]] = gm.pose_to_vec9(X_WO)
        good[move.nodes["pre_ee"]] = gm.pose_to_vec9(X_WO @ HAMMER_NEAR_HEAD)
        bad = dict(good)
        bad[actions["pick"]] = gm.pose_to_vec9(gm.make((0, 0, 0.5)) @ HAMMER_NEAR_HEAD)
        cands = [Candidate(0, 1, 0.5, bad), Candidate(1, 0, 1.0, good)]
        return Plan(self.name, ct, cands, 0.01, 0.02)


@pytest.mark.slow
def test_two_trial_evaluation_end_to_end_and_resume(tmp_path: Path) -> None:
    from gfc.tasks import task_path
    from gfc.tasks.spec import load_task

    task = load_task(task_path("hammer_place"))
    cfg = TrialConfig("hammer_place", "scripted", candidates=2, top=2)
    calls = []

    def run(todo):
        for i, seed in todo:
            calls.append(i)
            yield run_trial(task, ScriptedPlanner(), cfg, seed, i)

    summary = evaluate(cfg, trials=2, seed=0, out=tmp_path, run=run, progress=False)
    assert summary["trials"] == 2 and calls == [0, 1]
    assert summary["success_top1"] == 0.0       # the first-ranked candidate drops the hammer
    assert summary["success_topk"] == 1.0       # the second one succeeds
    rows = summary["steps"]
    assert [r["accumulated_success"] for r in rows] == [2, 2, 2, 2]
    results = json.loads((tmp_path / "results.json").read_text())
    for key in ("task", "planner", "trials", "success_top1", "success_topk",
                "plan_seconds_median", "steps"):
        assert key in results
    assert results["hold"] == "friction"
    assert set(rows[0]) >= {"skill", "type1", "type2", "type3", "accumulated_success"}
    assert (tmp_path / "steps.png").stat().st_size > 0
    assert "hammer_place" in format_table(summary)
    # resume: nothing is run again; one more trial runs only the new one
    calls.clear()
    evaluate(cfg, trials=2, seed=0, out=tmp_path, run=run, progress=False)
    assert calls == []
    summary = evaluate(cfg, trials=3, seed=0, out=tmp_path, run=run, progress=False)
    assert calls == [2] and summary["trials"] == 3
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 3
    # a line cut by an interruption: the next trial's record starts on a line of its own
    with (tmp_path / "trials.jsonl").open("a") as fh:
        fh.write('{"trial": 3, "conf')
    calls.clear()
    summary = evaluate(cfg, trials=4, seed=0, out=tmp_path, run=run, progress=False)
    assert calls == [3] and summary["trials"] == 4
    calls.clear()
    assert evaluate(cfg, trials=4, seed=0, out=tmp_path, run=run, progress=False)["trials"] == 4
    assert calls == []


def test_trial_config_key_separates_the_holds() -> None:
    """Trials of the friction hold keep the key they had before the hold was a setting (so
    they still resume); the firm hold's trials do not match them, and every key rebuilds
    its config."""
    friction = TrialConfig("hammer_nail", "gfc")
    firm = TrialConfig("hammer_nail", "gfc", hold="firm")
    assert "hold" not in friction.key() and firm.key()["hold"] == "firm"
    assert friction.key() != firm.key()
    assert TrialConfig(**friction.key()) == friction and TrialConfig(**firm.key()) == firm


def test_failure_table_counts_the_judged_execution() -> None:
    from gfc.eval.harness import step_table
    from gfc.tasks import task_path
    from gfc.tasks.spec import load_task

    task = load_task(task_path("hammer_place"))

    def trial(statuses: list[str], goal: bool) -> dict:
        steps = [{"step": k + 1, "status": s} for k, s in enumerate(statuses)]
        return {"executions": [{"steps": steps, "goal_reached": goal}], "judged": 0}

    rows = step_table(task, [trial(["success", "type2"], False),
                             trial(["success"] * 4, False),      # goal missed: Type 1 at 4
                             trial(["success"] * 4, True),
                             trial(["type3"], False)])
    assert [r["type1"] for r in rows] == [0, 0, 0, 1]
    assert [r["type2"] for r in rows] == [0, 1, 0, 0]
    assert [r["type3"] for r in rows] == [1, 0, 0, 0]
    assert [r["accumulated_success"] for r in rows] == [3, 2, 2, 1]


def _outcomes(path: Path) -> dict[int, object]:
    """Per trial: what the planner chose and what each executed candidate did (timings out)."""
    out = {}
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        out[rec["trial"]] = (rec["goal_energies"], [
            (e["success"], [(s["step"], s["status"], s["reason"]) for s in e["steps"]])
            for e in rec["executions"]])
    return out


@pytest.mark.slow
def test_trial_records_do_not_depend_on_the_workers(tmp_path: Path) -> None:
    """Every trial runs in a fresh process, so one run on one worker and one on two (which
    hands the trials out in another order) record the same plans and the same executions."""
    cfg = TrialConfig("hammer_place", "gfc", candidates=4, top=2, steps=20)
    evaluate(cfg, trials=2, seed=5, out=tmp_path / "one", workers=1, progress=False)
    evaluate(cfg, trials=2, seed=5, out=tmp_path / "two", workers=2, progress=False)
    one = _outcomes(tmp_path / "one" / "trials.jsonl")
    two = _outcomes(tmp_path / "two" / "trials.jsonl")
    assert set(one) == {0, 1}
    assert one == two
