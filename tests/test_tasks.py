"""Task specs compile to factor graphs; malformed specs get a clear error naming the line;
hand-set plan parameters execute through the same path the planner's samples take."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gfc import geometry as gm
from gfc.compose import sample_plan
from gfc.compose.analytic import GaussianFactor
from gfc.errors import GFCError, SpecError
from gfc.sim import predicates as pr
from gfc.sim.scene import make_task_scene
from gfc.tasks import task_names, task_path
from gfc.tasks.compile import compile_task, skill_spec
from gfc.tasks.spec import load_task


class StubLibrary:
    """Gaussian stand-ins with each skill's declared node dims (structure tests only)."""

    def __init__(self) -> None:
        self.cache: dict[tuple, GaussianFactor] = {}

    def model(self, skill: str, obj: str, target: str | None = None) -> GaussianFactor:
        key = (skill, obj, target)
        if key not in self.cache:
            sp = skill_spec(skill)
            pre, eff = sp.learned_pre, sp.learned_effect
            dims = [9] * len(pre) + [sp.params.dim] + [9] * len(eff)
            roles = ["pre"] * len(pre) + ["action"] + ["effect"] * len(eff)
            self.cache[key] = GaussianFactor(np.zeros(sum(dims)), np.eye(sum(dims)), dims, roles)
        return self.cache[key]


HORIZON = {"hammer_place": 4, "hammer_nail": 11, "pour_cup": 5, "pot_reorient": 4,
           "hammer_nail_v1": 16, "hammer_nail_v2": 18, "hammer_nail_v3": 20}


@pytest.mark.parametrize("name", sorted(HORIZON))
def test_every_task_compiles_and_samples(name: str) -> None:
    assert name in task_names()
    task = load_task(task_path(name))
    assert task.horizon == HORIZON[name]
    ct = compile_task(task, make_task_scene(task.scene, 0), StubLibrary())
    g = ct.graph
    assert g.goal, "every task ranks by a goal"
    assert g.compensated_nodes()
    learned = [c for c in task.calls if skill_spec(c.skill).learned]
    assert len(g.temporal) == len(learned)
    res = sample_plan(g, 4, sampler="sde", steps=10, seed=0)
    assert all(np.isfinite(a).all() for a in res.samples.values())


def test_placing_the_hammer_keeps_its_footprint_inside_the_box() -> None:
    """Hammer Place's place into the box carries the footprint term, 1 cm in from the walls,
    on the placed hammer."""
    from gfc.compose.spatial import FootprintInside

    task = load_task(task_path("hammer_place"))
    g = compile_task(task, make_task_scene(task.scene, 0), StubLibrary()).graph
    (f,) = [f for f in g.spatial if isinstance(f.energy, FootprintInside)]
    place = [t for t in g.temporal if "place" in t.name]
    assert f.name == "hammer clear of box's walls @4" and f.energy.margin == 0.01
    assert f.nodes[0] in place[0].nodes


def test_a_lid_put_back_on_its_box_is_placed_centred_on_it() -> None:
    """Hammer Nail v1's last place, the lid onto box1, constrains its placement (the action,
    in the box's support frame) to the cover pose: met there, violated 7 cm off centre or
    turned 0.167 rad."""
    import torch

    from gfc.sim.predicates import cover_pose_T

    task = load_task(task_path("hammer_nail_v1"))
    ct = compile_task(task, make_task_scene(task.scene, 0), StubLibrary())
    (f,) = [f for f in ct.graph.spatial if f.name == "lid covers box1 @15"]
    (b,) = ct.bindings[14]
    assert str(b.call) == "place(left, lid, box1)" and f.nodes == (b.action,)
    X = cover_pose_T("lid", ct.scene.object("box1").kind)
    off = gm.make((0.07, 0.0, 0.0)) @ X
    e = f.energy.energy(torch.as_tensor(np.stack([gm.pose_to_vec9(X), gm.pose_to_vec9(off)])))
    assert float(e[0]) == 0.0 and float(e[1]) > 1e-3
    # and turned with the box, modulo half a turn: 0.167 rad off (a v1 plan whose lid came
    # to rest beside the cover pose) is violated, 0.04 rad or half a turn is not
    (t,) = [f for f in ct.graph.spatial if f.name == "lid turned with box1 @15"]
    assert t.nodes == (b.action,)
    turned = [X @ gm.make(np.zeros(3), gm.rot_z(a)) for a in (0.0, 0.04, np.pi, 0.167, -0.167)]
    e = t.energy.energy(torch.as_tensor(np.stack([gm.pose_to_vec9(T) for T in turned])))
    assert e[:3].tolist() == [0.0, 0.0, 0.0] and (e[3:] > 1e-4).all()
    # the lid taken off and set on the table is not constrained so
    assert not [f for f in ct.graph.spatial if f.name.startswith("lid covers") and "@2" in f.name]
    assert not [f for f in ct.graph.spatial if f.name.startswith("lid turned") and "@2" in f.name]


def test_hand_over_grasps_keep_each_hand_on_its_own_arms_side() -> None:
    """Hammer Place's hand-over ties the hammer as the giver holds it, the giver's (left) grasp
    and the receiving (right) one: free when the left grasp is 6 cm or more left of the right
    one (towards the left arm's base), costly when they cross; a constraint of the
    projection, not a preference."""
    import torch

    from gfc.compose.spatial import Uncrossed
    from gfc.tasks.compile import CONSTRAINT_WEIGHT, HANDOVER_UNCROSSED

    task = load_task(task_path("hammer_place"))
    scene = make_task_scene(task.scene, 0)
    g = compile_task(task, scene, StubLibrary()).graph
    (f,) = [f for f in g.spatial if isinstance(f.energy, Uncrossed)]
    assert f.nodes == ("hammer^2", "a1.pick(left)", "a3.regrasp(right)")
    assert f.weight == CONSTRAINT_WEIGHT and HANDOVER_UNCROSSED == 0.06
    left_W = scene.arm_bases["left"][:3, 3] - scene.arm_bases["right"][:3, 3]
    left_W /= np.linalg.norm(left_W)
    yaw = 0.5                                   # the hammer turned; grasps along its handle
    X_WO = gm.make((0.45, 0.0, 0.25), gm.rot_z(yaw))

    def cost(lead: float) -> float:
        """The left grasp ``lead`` m further left than the right one, both on the handle."""
        along = lead / float(left_W @ (gm.rot_z(yaw)[:3, 0]))
        X_OL, X_OR = gm.make((along / 2, 0.0, 0.02)), gm.make((-along / 2, 0.0, 0.02))
        x = np.concatenate([gm.pose_to_vec9(X) for X in (X_WO, X_OL, X_OR)])
        return float(f.energy.energy(torch.tensor(x[None]))[0])

    assert cost(0.10) == 0.0 == cost(0.061)
    assert 0.0 < cost(0.03) < cost(-0.10)
    np.testing.assert_allclose(cost(-0.10), ((0.06 + 0.10) / 0.5) ** 2, rtol=1e-6)


def test_strike_keeps_the_striking_hand_on_its_own_arms_side() -> None:
    """Hammer Nail's strike ties the nail-holding (left) gripper and the striking (right) one
    as the carries leave them: free when the left one is 5 cm or more towards the left arm's
    base, the squared shortfall otherwise (the hammer held from the left arm's side came down
    on its elbow)."""
    import torch

    from gfc.compose.spatial import AheadAlong
    from gfc.tasks.compile import CONSTRAINT_WEIGHT, STRIKE_SIDE_MARGIN

    task = load_task(task_path("hammer_nail"))
    scene = make_task_scene(task.scene, 0)
    ct = compile_task(task, scene, StubLibrary())
    (f,) = [f for f in ct.graph.spatial if isinstance(f.energy, AheadAlong)]
    carry = ct.bindings[8]
    ee = {b.call.arm: b.nodes["effect_ee"] for b in carry}
    assert f.name == "strike from its own side (right) @10"
    assert f.nodes == (ee["left"], ee["right"]) and f.weight == CONSTRAINT_WEIGHT
    assert STRIKE_SIDE_MARGIN == 0.05

    def cost(lead: float) -> float:
        """The left gripper ``lead`` m further left (+y, towards its base) than the right."""
        X_L, X_R = gm.make((0.5, -0.2 + lead, 0.2)), gm.make((0.4, -0.2, 0.35))
        x = np.concatenate([gm.pose_to_vec9(X) for X in (X_L, X_R)])
        return float(f.energy.energy(torch.tensor(x[None]))[0])

    assert cost(0.2) == 0.0 == cost(0.051)
    assert 0.0 < cost(0.02) < cost(-0.15)
    np.testing.assert_allclose(cost(-0.15), ((0.05 + 0.15) / 0.5) ** 2, rtol=1e-6)


def test_strike_keeps_the_striking_hand_above_the_table() -> None:
    """Hammer Nail's strike ties the hammer as the carry leaves it and the striking (right)
    hand's grasp: with the face down at its aligned height above the nail, a grasp from
    above the handle is free, one from below — the wrist 26 cm under the handle, which met
    the table on the way down — costs its boxes' shortfall under STRIKE_HAND_ABOVE."""
    import torch

    from gfc.compose.spatial import GripperAbove
    from gfc.tasks.compile import CONSTRAINT_WEIGHT, STRIKE_HAND_ABOVE

    task = load_task(task_path("hammer_nail"))
    ct = compile_task(task, make_task_scene(task.scene, 0), StubLibrary())
    (f,) = [f for f in ct.graph.spatial if f.name.startswith("striking hand above the table")]
    assert f.name == "striking hand above the table (right) @10"
    assert isinstance(f.energy, GripperAbove) and f.weight == CONSTRAINT_WEIGHT
    carry = {b.call.arm: b for b in ct.bindings[8]}
    regrasp = next(b for bs in ct.bindings for b in bs if b.call.skill == "regrasp")
    assert f.nodes == (carry["right"].nodes["effect_obj"], regrasp.action)
    # the hammer with its face down (its -y along world -z), the face 28 cm above the table
    from gfc.sim.objects import KINDS

    R_WO = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    face_O = np.asarray(KINDS["hammer"].point_O("face"))
    X_WO = gm.make(np.array([0.5, 0.0, 0.28]) - R_WO @ face_O, R_WO)
    handle = -0.06                                          # x along the handle, in O
    above = gm.make((handle, 0.0, 0.0), R_WO.T @ gm.rot_x(np.pi))      # E's z down in W
    below = gm.make((handle, 0.0, 0.0), R_WO.T)                         # E's z up in W

    def cost(X_OG: np.ndarray) -> float:
        x = np.concatenate([gm.pose_to_vec9(X) for X in (X_WO, X_OG)])
        return float(f.energy.energy(torch.tensor(x[None]))[0])

    assert cost(above) == 0.0
    assert cost(below) > 0.0
    assert STRIKE_HAND_ABOVE == pytest.approx(0.12)


def test_hammer_nail_graph_matches_the_design_example() -> None:
    task = load_task(task_path("hammer_nail"))
    g = compile_task(task, make_task_scene("hammer_nail", 0), StubLibrary()).graph
    deg = g.temporal_degree()
    # hammer^2 is the effect of move (6) and a pre-condition of regrasp (7) and move (10)
    assert deg["hammer^2"] == 3 and "hammer^2" in g.compensated_nodes()
    names = {f.name for f in g.spatial}
    assert {"hand-over apart @7", "strike aligned @10", "nail over brick @10"} <= names
    # Strike's pre-condition on how the nail is held (the grasp of step 8's pick), and every
    # pick's hand above the table at its grasp
    below = next(f for f in g.spatial if f.name == "nail held below its top (left) @10")
    nail_pick = next(f for f in g.temporal if f.name.startswith("8:pick(left, nail"))
    assert below.nodes == (nail_pick.nodes[2],)
    assert {f"hand above the table (left) @{k}" for k in (1, 3, 5, 8)} <= names
    # every gripper pose, and each pick's pre-grasp, keeps the wrist off the arm's own base
    assert {"ee(left) clear of its base @1", "grasp (left) clear of its base @1",
            "pre-grasp (left) clear of its base @1", "pre-grasp (right) clear of its base @7",
            "ee(right) clear of its base @7"} <= names
    # one model object per skill and object: the two hammer moves share one batched model
    moves = [f for f in g.temporal if ":move(" in f.name and "hammer" in f.name]
    assert len(moves) == 2 and moves[0].model is moves[1].model


def test_pot_carry_is_rigid_and_parallel() -> None:
    task = load_task(task_path("pot_reorient"))
    g = compile_task(task, make_task_scene("pot_reorient", 0), StubLibrary()).graph
    assert any(f.name.startswith("rigid carry pot") and len(f.nodes) == 4 for f in g.spatial)
    assert len(task.steps[0]) == 2 and len(task.steps[1]) == 2


def test_pour_keeps_the_space_above_the_target_free() -> None:
    """The target's grasp leaves the space above its opening free: a rim grasp from above (of
    a Pour Cup plan) violates the factor, the handle grasp of a plan that poured meets it; the
    factor sits on the right arm's pick grasp of the green mug."""
    import numpy as np
    import torch

    from gfc import geometry as gm
    from gfc.compose.spatial import GraspClearOf
    from gfc.eval.planner import CONSTRAINT_TOL

    task = load_task(task_path("pour_cup"))
    ct = compile_task(task, make_task_scene("pour_cup", 0), StubLibrary())
    (f,) = [f for f in ct.graph.spatial if isinstance(f.energy, GraspClearOf)]
    pick = [b for b in ct.bindings[0] if b.call.args["obj"] == "mug_green"][0]
    assert f.nodes == (pick.action,) and pick.call.arm == "right"
    assert f.name == "mug_green open above for the pour (right) @3"

    def energy(X: np.ndarray) -> float:
        return float(f.energy.energy(torch.tensor(gm.pose_to_vec9(X))[None])[0])

    rim = gm.grasp_frame((0.027, -0.045, 0.042), (0.06, -0.08, -1.0), (0.88, 0.47, 0.02))
    handle = gm.grasp_frame((0.054, 0.008, 0.028), (-0.71, -0.27, -0.65), (-0.25, 0.96, -0.14))
    assert energy(handle) <= CONSTRAINT_TOL < 100 * CONSTRAINT_TOL < energy(rim)
    # left out of the sampler and the projection: a check of the ranking
    from gfc.eval.planner import checks_met
    from gfc.tasks.compile import CHECK_WEIGHT, CONSTRAINT_WEIGHT

    assert f.weight == CHECK_WEIGHT < CONSTRAINT_WEIGHT and ct.checks == [f.name]
    layout = ct.graph.compile()
    samples = {n: np.tile(gm.pose_to_vec9(np.eye(4)), (2, 1)) if d == 9 else np.zeros((2, d))
               for n, d in ((n, ct.graph.nodes[n].dim) for n in layout.free_slices())}
    samples[pick.action] = np.stack([gm.pose_to_vec9(rim), gm.pose_to_vec9(handle)])
    assert checks_met(ct, layout, samples).tolist() == [False, True]


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "task.yaml"
    p.write_text(text)
    return p


BASE = """\
name: t
scene: hammer_place
skeleton:
  - pick(left, hammer)
  - move(left, hammer)
  - regrasp(right, hammer)
  - place(right, hammer, box)
goal:
  - {kind: in_box, object: hammer, box: box}
"""


def compile_text(tmp_path: Path, text: str) -> None:
    task = load_task(write(tmp_path, text))
    compile_task(task, make_task_scene(task.scene, 0), StubLibrary())


def test_unknown_skill_names_the_line(tmp_path: Path) -> None:
    text = BASE.replace("move(left, hammer)", "fly(left, hammer)")
    with pytest.raises(SpecError, match=r"task.yaml:5: skeleton: unknown skill 'fly'"):
        compile_text(tmp_path, text)


def test_unknown_object_names_the_line(tmp_path: Path) -> None:
    text = BASE.replace("pick(left, hammer)", "pick(left, spoon)")
    with pytest.raises(SpecError, match=r"task.yaml:4: skeleton step 1: pick\(left, spoon\): "
                                        r"unknown object 'spoon'"):
        compile_text(tmp_path, text)


def test_arm_holding_two_objects(tmp_path: Path) -> None:
    text = BASE.replace("  - move(left, hammer)\n", "  - pick(left, box)\n")
    with pytest.raises(SpecError, match=r"task.yaml:5: .*the left arm already holds 'hammer'"):
        compile_text(tmp_path, text)


def test_constraint_on_a_missing_node(tmp_path: Path) -> None:
    text = BASE + "constraints:\n  - {kind: apart, a: ee(left)@2, b: ee(right)@9, distance: 0.1}\n"
    with pytest.raises(SpecError, match=r"task.yaml:11: .*names step 9, but the skeleton has 4"):
        compile_text(tmp_path, text)
    text = BASE + "constraints:\n  - {kind: apart, a: saw@1, b: ee(right)@3, distance: 0.1}\n"
    with pytest.raises(SpecError, match=r"task.yaml:11: unknown object 'saw'"):
        compile_text(tmp_path, text)


def test_bad_schema_and_unknown_task(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"task.yaml:9: goal\[0\]\.object"):
        compile_text(tmp_path, BASE.replace("object: hammer, ", ""))
    with pytest.raises(GFCError, match="unknown task 'nope'"):
        task_path("nope")


@pytest.mark.slow
def test_hand_set_parameters_execute_hammer_place() -> None:
    """The planner's execution path (action nodes -> executor parameters, frames included)
    carries out the scripted hand-over when its action nodes hold the scripted values."""
    from gfc.eval.execute import execute_plan
    from gfc.skills.scripted import HAMMER_NEAR_HEAD, HAMMER_TAIL, HANDOVER_X_WO

    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, make_task_scene("hammer_place", 0), StubLibrary())
    actions = {b.call.skill: b.action for step in ct.bindings for b in step}
    sample = {n: np.zeros(ct.graph.nodes[n].dim) for n in ct.graph.free_nodes()}
    sample[actions["pick"]] = gm.pose_to_vec9(HAMMER_NEAR_HEAD)
    sample[actions["move"]] = gm.pose_to_vec9(HANDOVER_X_WO @ HAMMER_NEAR_HEAD)  # X_WE, world
    sample[actions["regrasp"]] = gm.pose_to_vec9(HAMMER_TAIL)
    sample[actions["place"]] = gm.pose_to_vec9(gm.make((0.079, 0.0, 0.02)))
    ex = execute_plan(ct, sample)
    assert [s.status for s in ex.steps] == ["success"] * 4, ex.steps
    assert ex.goal_reached and ex.success
    # a grasp far from the hammer is a failure of the pick, and the run stops there
    sample[actions["pick"]] = gm.pose_to_vec9(gm.make((0.0, 0.0, 0.5)) @ HAMMER_NEAR_HEAD)
    ex = execute_plan(ct, sample)
    assert len(ex.steps) == 1 and ex.steps[0].status != "success" and not ex.success


def test_polish_makes_rigid_constraints_exact() -> None:
    """After sampling with the shipped library, the planner's projection satisfies the
    rigid-body factors (the pot carried by both arms keeps the transform of its two grasps)."""
    import torch

    from gfc.compose.field import ComposedField
    from gfc.compose.sampling import polish
    from gfc.data.library import load_library

    task = load_task(task_path("pot_reorient"))
    ct = compile_task(task, make_task_scene("pot_reorient", 0), load_library())
    layout = ct.graph.compile()
    res = sample_plan(layout, 6, sampler="sde", seed=0, denoise=True)

    def energies(samples: dict) -> dict[str, np.ndarray]:
        x = torch.zeros(6, layout.free_dim, dtype=layout.dtype)
        for n, s in layout.free_slices().items():
            x[:, s] = torch.as_tensor(samples[n])
        xf = ComposedField(layout).full(x, 0.0)
        return {t.name: t.energy.energy(xf[:, t.idx]).numpy() for t in layout.spatial}

    from gfc.eval.planner import CONSTRAINT_TOL, CONSTRAINT_WEIGHT, POLISH_READS, POLISH_STEPS

    before = energies(res.samples)
    polished = polish(layout, res.samples, steps=POLISH_STEPS)
    after = energies(polished)
    rigid = [n for n in after if n.startswith(("rigid carry", "held", "same pot"))]
    assert rigid
    for n in rigid:
        assert after[n].max() < 1e-6 < before[n].max(), n
    # as the planner projects (every constraint at one weight), the fingers end out of the
    # pot's walls and on it, within the planner's tolerance, in all but at most one candidate
    planned = energies(polish(layout, res.samples, steps=POLISH_STEPS,
                              min_weight=CONSTRAINT_WEIGHT, equal=True, goals=True,
                              reads=POLISH_READS))
    clear = [n for n in planned if n.startswith("grasp clear of pot")]
    assert len(clear) == 2
    for n in clear:
        assert (planned[n] <= CONSTRAINT_TOL).sum() >= 5, (n, planned[n])
        assert planned[n].sum() <= before[n].sum(), n
    assert sum(planned[n].sum() for n in clear) < sum(before[n].sum() for n in clear)
    # nodes no constraint touches do not move
    touched = {n for t in ct.graph.spatial for n in t.nodes}
    for n, a in polished.items():
        if n not in touched:
            np.testing.assert_array_equal(a, res.samples[n])


def test_handover_clearance_ranks_overlapping_grippers_last() -> None:
    from gfc.eval.planner import handovers_clear

    X_giver = gm.make((0.5, 0.0, 0.3), gm.rot_x(np.pi))
    overlap = X_giver @ gm.make((0.0, 0.05, 0.0))                 # side by side, hands touch
    apart = X_giver @ gm.make((0.0, 0.0, 0.15), gm.rot_x(np.pi))  # facing, 15 cm apart
    X_WO = gm.make((0.5, 0.0, 0.25), gm.rot_z(0.3))               # the object between them

    def free(ct: Any) -> dict[str, np.ndarray]:
        return {n: np.zeros((2, ct.graph.nodes[n].dim)) for n in ct.graph.nodes
                if ct.graph.nodes[n].observed is None}

    # a hand-over: the receiving grasp on the object as the giver holds it
    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, make_task_scene(task.scene, 0), StubLibrary())
    reg = next(b for bs in ct.bindings for b in bs if b.call.skill == "regrasp")
    k = next(i for i, bs in enumerate(ct.bindings) if reg in bs)
    samples = free(ct)
    samples[ct.versions[k]["ee(left)"]][:] = gm.pose_to_vec9(X_giver)
    samples[reg.nodes["pre_obj"]][:] = gm.pose_to_vec9(X_WO)
    samples[str(reg.action)] = gm.pose_to_vec9(gm.inverse(X_WO) @ np.stack([overlap, apart]))
    assert handovers_clear(ct, samples).tolist() == [False, True]
    # a two-handed pick: the two grasps on the (observed) pot
    pot = load_task(task_path("pot_reorient"))
    cp = compile_task(pot, make_task_scene(pot.scene, 0), StubLibrary())
    X_pot = cp.scene.object("pot").X_WO
    acts = [str(b.action) for b in cp.bindings[0]]
    samples = free(cp)
    samples[acts[0]][:] = gm.pose_to_vec9(gm.inverse(X_pot) @ X_giver)
    samples[acts[1]] = gm.pose_to_vec9(gm.inverse(X_pot) @ np.stack([overlap, apart]))
    assert handovers_clear(cp, samples).tolist() == [False, True]


def test_two_handed_grasps_apart_by_the_grippers_geometry() -> None:
    """The two grasps of a two-handed pick keep the hands' boxes apart: zero for the pot's two
    handles, positive for two hands side by side on the rim, however near or far the grasp
    frames are (a distance between them cannot tell)."""
    import torch

    from gfc.skills.scripted import pot_handle_grasp

    pot = load_task(task_path("pot_reorient"))
    cp = compile_task(pot, make_task_scene(pot.scene, 0), StubLibrary())
    (term,) = [f for f in cp.graph.spatial if f.name.startswith("two-handed grasp apart")]

    def e(X_a: np.ndarray, X_b: np.ndarray) -> float:
        x = np.concatenate([gm.pose_to_vec9(X_a), gm.pose_to_vec9(X_b)])
        return float(term.energy.energy(torch.tensor(x)[None])[0])

    handles = pot_handle_grasp("+"), pot_handle_grasp("-")
    assert e(*handles) == 0.0
    # 12 cm apart along the fingers' axis the hands overlap; 20 cm apart along the hand's
    # thin axis they do not (hand and wrist 12 cm thick, covered by spheres, and the margin),
    # where 24 cm between the grasp frames was required before
    assert e(handles[0], handles[0] @ gm.make((0.0, 0.12, 0.0))) > 0.0
    assert e(handles[0], handles[0] @ gm.make((0.20, 0.0, 0.0))) == 0.0
    # each arm on its own side: the left grasp left of the right one in the world (the arm
    # bases are on the table's +y and -y sides), whatever the pot's yaw
    (unc,) = [f for f in cp.graph.spatial if f.name.startswith("two-handed grasps uncrossed")]
    by_arm = {b.call.arm: str(b.action) for b in cp.bindings[0]}
    assert unc.nodes == (cp.bindings[0][0].nodes["pre_obj"], by_arm["left"], by_arm["right"])

    def u(yaw: float, X_L: np.ndarray, X_R: np.ndarray) -> float:
        X_WO = gm.make((0.5, 0.0, 0.1), gm.rot_z(yaw))
        x = np.concatenate([gm.pose_to_vec9(X) for X in (X_WO, X_L, X_R)])
        return float(unc.energy.energy(torch.tensor(x)[None])[0])

    left, right = gm.make((0.0, 0.15, 0.0)), gm.make((0.0, -0.15, 0.0))   # in the pot frame
    assert u(0.0, left, right) == 0.0 < u(0.0, right, left)
    assert u(np.pi, right, left) == 0.0 < u(np.pi, left, right)   # the pot turned half round


@pytest.mark.slow
def test_hand_set_parameters_execute_pot_reorient() -> None:
    """Through the planner's execution path, a two-arm carry reads its move targets with the
    grasps the plan assumed (the pick actions), and reaches the goal yaw."""
    from gfc.eval.execute import execute_plan
    from gfc.skills.scripted import pot_handle_grasp

    task = load_task(task_path("pot_reorient"))
    scene = make_task_scene("pot_reorient", 1)
    ct = compile_task(task, scene, StubLibrary())
    sample = {n: np.zeros(ct.graph.nodes[n].dim) for n in ct.graph.free_nodes()}
    X_OG = {"left": pot_handle_grasp("+"), "right": pot_handle_grasp("-")}
    X_W_pot = next(o.X_WO for o in scene.objects if o.name == "pot")
    X_goal = gm.make(gm.position(X_W_pot) + np.array([0, 0, 0.15]),
                     gm.rot_z(scene.info["target_yaw"]))
    (picks, moves) = ct.bindings
    for b in picks:
        sample[b.action] = gm.pose_to_vec9(X_OG[b.call.arm])
        sample[b.nodes["effect_obj"]] = gm.pose_to_vec9(X_W_pot)
        sample[b.nodes["effect_ee"]] = gm.pose_to_vec9(X_W_pot @ X_OG[b.call.arm])
    for b in moves:
        sample[b.action] = gm.pose_to_vec9(X_goal @ X_OG[b.call.arm])   # X_WE, world
    poses = {}
    ex = execute_plan(ct, sample, on_step=lambda k, w: poses.update({k: w.object_pose("pot")}))
    assert [s.status for s in ex.steps] == ["success"] * 2, ex.steps
    assert ex.goal_reached and ex.success
    assert gm.pose_distance(poses[2], X_goal)[0] < 0.03   # where the plan put it


def _spatial_energies(ct: Any, samples: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    import torch

    from gfc.compose.field import ComposedField

    layout = ct.graph.compile()
    n = next(iter(samples.values())).shape[0]
    x = torch.zeros(n, layout.free_dim, dtype=layout.dtype)
    for name, s in layout.free_slices().items():
        x[:, s] = torch.as_tensor(samples[name])
    xf = ComposedField(layout).full(x, 0.0)
    return {t.name: t.energy.energy(xf[:, t.idx]).numpy() for t in layout.spatial}


def test_place_ties_the_executed_placement_to_its_nodes() -> None:
    """The placed object sits at the action X_TO in the box's support frame, and the releasing
    gripper at the held grasp: zero energy where the nodes are what execution does, positive
    where the predicted effect is 5 cm off (before these ties it could be 10-20 cm off)."""
    from gfc.sim.world import World
    from gfc.skills.place import target_frame
    from gfc.skills.scripted import HAMMER_TAIL

    task = load_task(task_path("hammer_place"))
    scene = make_task_scene("hammer_place", 0)
    ct = compile_task(task, scene, StubLibrary())
    acts = {b.call.skill: b for bs in ct.bindings for b in bs}
    place, reg = acts["place"], acts["regrasp"]
    X_TO = gm.make((0.079, 0.0, 0.02))
    with World(scene) as w:
        X_WO = target_frame(w, "box") @ X_TO
    X_WE = X_WO @ HAMMER_TAIL
    samples = {n: np.zeros((2, ct.graph.nodes[n].dim)) for n in ct.graph.free_nodes()}
    samples[str(reg.action)][:] = gm.pose_to_vec9(HAMMER_TAIL)
    samples[str(place.action)][:] = gm.pose_to_vec9(X_TO)
    samples[place.nodes["effect_obj"]][:] = gm.pose_to_vec9(X_WO)
    samples[place.nodes["effect_ee"]][0] = gm.pose_to_vec9(X_WE)
    samples[place.nodes["effect_ee"]][1] = gm.pose_to_vec9(gm.make((0.05, 0, 0)) @ X_WE)
    e = _spatial_energies(ct, samples)
    placed = next(k for k in e if k.startswith("placed hammer in box"))
    released = next(k for k in e if k.startswith("released hammer"))
    assert e[placed].max() < 1e-12
    assert e[released][0] < 1e-12 < 1e-3 < e[released][1]


def test_placing_gripper_must_clear_the_table() -> None:
    """A top grasp on a hammer lying in the box keeps the fingers above the table; a side grasp
    puts a finger under the handle, into the floor and the table, and fails the check."""
    from gfc.eval.planner import placements_clear
    from gfc.sim.world import World
    from gfc.skills.place import gripper_clears_table, target_frame
    from gfc.skills.scripted import HAMMER_TAIL

    scene = make_task_scene("hammer_place", 0)
    X_TO = gm.make((0.079, 0.0, 0.02))     # the scripted placement, which succeeds
    with World(scene) as w:
        X_WT = target_frame(w, "box")
    side = gm.make(gm.position(HAMMER_TAIL), gm.rot_x(np.pi / 2))   # approach along O's y
    assert gripper_clears_table(X_WT @ X_TO @ HAMMER_TAIL)
    assert not gripper_clears_table(X_WT @ X_TO @ side)
    # the planner's check reads the sampled release pose
    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, scene, StubLibrary())
    place = next(b for bs in ct.bindings for b in bs if b.call.skill == "place")
    samples = {n: np.zeros((2, ct.graph.nodes[n].dim)) for n in ct.graph.free_nodes()}
    samples[place.nodes["effect_ee"]] = gm.pose_to_vec9(
        np.stack([X_WT @ X_TO @ HAMMER_TAIL, X_WT @ X_TO @ side]))
    assert placements_clear(ct, samples).tolist() == [True, False]


def test_placing_gripper_must_clear_the_box_walls_on_its_way_down() -> None:
    """The scripted placement into the hammer's box keeps the hand over the rim; the same
    placement held 1 cm lower on the handle brings the 21 cm hand below the rim, between walls
    20 cm apart: the planner's check flags that candidate."""
    from gfc.eval.planner import placements_clear
    from gfc.sim.world import World
    from gfc.skills.place import gripper_clears_walls, target_frame
    from gfc.skills.scripted import HAMMER_TAIL

    scene = make_task_scene("hammer_place", 0)
    with World(scene) as w:
        X_WT = target_frame(w, "box")
    X_box = scene.object("box").X_WO
    low = gm.make((0.0, 0.0, -0.01)) @ HAMMER_TAIL          # 1 cm lower on the handle
    good = X_WT @ gm.make((0.079, 0.0, 0.02)) @ HAMMER_TAIL
    low_hand = X_WT @ gm.make((0.079, 0.0, 0.02)) @ low
    assert gripper_clears_walls(good, "hammer_box", X_box)
    assert not gripper_clears_walls(low_hand, "hammer_box", X_box)
    # the same low grasp at the box's centre, turned a quarter turn: the hand's 21 cm then
    # lie along the box's 36 cm and fit between the walls (the check is the hand's only)
    turned = X_WT @ gm.make((0.0, 0.17, 0.02), gm.rot_z(np.pi / 2)) @ low
    assert np.linalg.norm(gm.position(turned)[:2] - gm.position(X_WT)[:2]) < 0.01
    assert gripper_clears_walls(turned, "hammer_box", X_box)
    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, scene, StubLibrary())
    place = next(b for bs in ct.bindings for b in bs if b.call.skill == "place")
    samples = {n: np.zeros((2, ct.graph.nodes[n].dim)) for n in ct.graph.free_nodes()}
    samples[place.nodes["effect_ee"]] = gm.pose_to_vec9(np.stack([good, low_hand]))
    assert placements_clear(ct, samples).tolist() == [True, False]


def test_ranking_counts_unmet_constraints() -> None:
    """A candidate the projection left with a violated constraint (weight >= CONSTRAINT_WEIGHT)
    is flagged; lighter factors (preferences) and goals are not constraints."""
    from gfc.compose.analytic import QuadraticEnergy
    from gfc.eval.planner import constraints_met, constraints_unmet
    from gfc.graph.core import FactorGraph, Node, SpatialFactor, TemporalFactor
    from gfc.tasks.compile import CONSTRAINT_WEIGHT

    nodes = {"a": Node("a", 2), "b": Node("b", 2)}
    prior = TemporalFactor("prior", ("a", "b"), GaussianFactor(np.zeros(4), np.eye(4), [2, 2],
                                                              ["action", "effect"]),
                           ("action", "effect"))
    rigid = SpatialFactor("tie", ("a", "b"), QuadraticEnergy(np.zeros(2), 2), CONSTRAINT_WEIGHT)
    pref = SpatialFactor("pref", ("a", "b"), QuadraticEnergy(np.ones(2), 2),
                         CONSTRAINT_WEIGHT / 2)
    layout = FactorGraph(nodes, [prior], [rigid, pref]).compile()
    samples = {"a": np.zeros((3, 2)), "b": np.array([[0.0, 0.0], [0.005, 0.0], [0.1, 0.0]])}
    assert constraints_met(layout, samples).tolist() == [True, True, False]
    # each violated constraint counts: the ranking prefers the candidate that breaks fewer
    other = SpatialFactor("tie2", ("a", "b"), QuadraticEnergy(np.array([0.1, 0.0]), 2),
                          CONSTRAINT_WEIGHT)
    layout = FactorGraph(nodes, [prior], [rigid, other, pref]).compile()
    samples = {"a": np.zeros((3, 2)), "b": np.array([[0.0, 0.0], [0.1, 0.0], [0.05, 0.0]])}
    assert constraints_unmet(layout, samples).tolist() == [1, 1, 2]


def test_projection_can_include_the_goals() -> None:
    """polish(goals=True) brings a candidate to its goal (here b = a + (1, 0)) as it does the
    constraints; without it the goal's nodes stay where the sampler left them."""
    from gfc.compose.analytic import QuadraticEnergy
    from gfc.compose.sampling import polish
    from gfc.graph.core import FactorGraph, Node, SpatialFactor, TemporalFactor

    nodes = {"a": Node("a", 2, observed=np.zeros(2)), "u": Node("u", 1), "b": Node("b", 2)}
    prior = TemporalFactor("prior", ("a", "u", "b"),
                           GaussianFactor(np.zeros(5), np.eye(5), [2, 1, 2],
                                          ["pre", "action", "effect"]),
                           ("pre", "action", "effect"))
    goal = SpatialFactor("goal", ("a", "b"), QuadraticEnergy(np.array([1.0, 0.0]), 2), 500.0)
    layout = FactorGraph(nodes, [prior], [], [goal]).compile()
    samples = {"u": np.zeros((2, 1)), "b": np.array([[0.2, 0.3], [-0.5, 0.1]])}
    np.testing.assert_array_equal(polish(layout, samples, steps=200)["b"], samples["b"])
    np.testing.assert_allclose(polish(layout, samples, steps=400, goals=True)["b"],
                               [[1.0, 0.0], [1.0, 0.0]], atol=1e-4)


def test_projection_moves_read_only_nodes_only_when_asked() -> None:
    """A tie b = u that only reads u, and a constraint b = 1 (here through the observed a = 0):
    with the reads kept (the planner's choice, gfc.eval.planner.POLISH_READS), u stays and
    the two conflict;
    without them, u follows and both are met."""
    from gfc.compose.analytic import QuadraticEnergy
    from gfc.compose.sampling import polish
    from gfc.graph.core import FactorGraph, Node, SpatialFactor, TemporalFactor

    nodes = {"a": Node("a", 1, observed=np.zeros(1)), "u": Node("u", 1), "b": Node("b", 1)}
    prior = TemporalFactor("prior", ("a", "u", "b"),
                           GaussianFactor(np.zeros(3), np.eye(3), [1, 1, 1],
                                          ["pre", "action", "effect"]),
                           ("pre", "action", "effect"))
    tie = SpatialFactor("tie", ("u", "b"), QuadraticEnergy(np.zeros(1), 1), 500.0, reads=("u",))
    at_one = SpatialFactor("at one", ("a", "b"), QuadraticEnergy(np.ones(1), 1), 500.0)
    layout = FactorGraph(nodes, [prior], [tie, at_one]).compile()
    samples = {"u": np.zeros((1, 1)), "b": np.zeros((1, 1))}
    kept = polish(layout, samples, steps=400)
    np.testing.assert_array_equal(kept["u"], samples["u"])
    np.testing.assert_allclose(kept["b"], [[0.5]], atol=1e-3)
    moved = polish(layout, samples, steps=400, reads=False)
    np.testing.assert_allclose(moved["u"], [[1.0]], atol=1e-3)
    np.testing.assert_allclose(moved["b"], [[1.0]], atol=1e-3)


def test_ranking_checks_gripper_poses_against_the_reach_map() -> None:
    """Every gripper pose near its arm's home pose passes; a hand-over grasp that puts the
    receiving gripper 1.4 m from its arm fails, in that candidate only; so does one in a cell
    the map reached but without IK (the map leaves out the roll and is coarse), either as
    sampled or turned half a turn about the approach axis. A Pick's grasp without IK whose
    half turn has IK passes (its executor takes that turn); a hand-over's does not."""
    from gfc.eval.planner import grippers_reachable
    from gfc.sim.arm import HOME_Q
    from gfc.sim.reach import fk_BE, reachable_BE, solvable_BE
    from gfc.skills.motion import APPROACH, HALF_TURN, backed_off

    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, make_task_scene(task.scene, 0), StubLibrary())
    home = {a: np.asarray(X, dtype=float) @ fk_BE(HOME_Q) for a, X in ct.scene.arm_bases.items()}
    samples = {n: np.zeros((5, ct.graph.nodes[n].dim)) for n in ct.graph.nodes
               if ct.graph.nodes[n].observed is None}
    for n in samples:
        if samples[n].shape[1] == 9:
            samples[n][:] = gm.pose_to_vec9(ct.scene.object("hammer").X_WO)
    for bs in ct.bindings:
        for b in bs:
            if not b.action:
                continue
            X_WE = home[b.call.arm]
            if b.call.skill in ("pick", "regrasp"):
                X_WO = ct.node_pose(b.nodes["pre_obj"], samples)
                samples[b.action][:] = gm.pose_to_vec9(gm.inverse(X_WO) @ X_WE)
            elif b.call.skill == "move":
                samples[b.action][:] = gm.pose_to_vec9(X_WE)
            if "effect_ee" in b.nodes and b.nodes["effect_ee"] in samples:
                samples[b.nodes["effect_ee"]][:] = gm.pose_to_vec9(X_WE)
    assert grippers_reachable(ct, samples).tolist() == [True] * 5
    reg = next(b for bs in ct.bindings for b in bs if b.call.skill == "regrasp")
    X_WO = ct.node_pose(reg.nodes["pre_obj"], samples)[1]
    X_B = np.asarray(ct.scene.arm_bases[reg.call.arm], dtype=float)
    far = home[reg.call.arm].copy()                       # same rotation, 1.4 m out in B
    far[:3, 3] = (X_B @ np.array([1.4, 0.0, 0.3, 1.0]))[:3]
    samples[str(reg.action)][1] = gm.pose_to_vec9(gm.inverse(X_WO) @ far)
    # a random pose in front of the arm whose cell the map reached (and its pre-grasp's),
    # without IK
    rng = np.random.default_rng(0)
    tries = [gm.make(rng.uniform((0.2, -0.6, 0.0), (0.8, 0.6, 0.6)),
                     gm.quat_to_matrix(q / np.linalg.norm(q)))
             for q in rng.normal(size=(400, 4))]
    in_map = [X for X in tries if reachable_BE(X) and reachable_BE(backed_off(X, APPROACH))]
    no_ik = next(X for X in in_map if not solvable_BE(X) and not solvable_BE(X @ HALF_TURN))
    samples[str(reg.action)][2] = gm.pose_to_vec9(gm.inverse(X_WO) @ X_B @ no_ik)
    # without IK as sampled; its half turn (and that one's pre-grasp) in the map with IK
    turned = next(X for X in in_map if not solvable_BE(X) and reachable_BE(X @ HALF_TURN)
                  and bool(solvable_BE(X @ HALF_TURN))
                  and reachable_BE(backed_off(X @ HALF_TURN, APPROACH))
                  and bool(solvable_BE(backed_off(X @ HALF_TURN, APPROACH))))
    samples[str(reg.action)][3] = gm.pose_to_vec9(gm.inverse(X_WO) @ X_B @ turned)
    pick = next(b for bs in ct.bindings for b in bs if b.call.skill == "pick")
    X_WO_pick = np.broadcast_to(ct.node_pose(pick.nodes["pre_obj"], samples), (5, 4, 4))[4]
    X_B_pick = np.asarray(ct.scene.arm_bases[pick.call.arm], dtype=float)
    samples[str(pick.action)][4] = gm.pose_to_vec9(gm.inverse(X_WO_pick) @ X_B_pick @ turned)
    assert grippers_reachable(ct, samples).tolist() == [True, False, False, False, True]


def test_reseat_moves_a_placement_out_of_a_box() -> None:
    """A lid placed on the table right on top of the hammer's box (as the projection can leave
    it, pushed back from two sides) is moved by the reseat to where its clearance factors hold
    better, with the placed lid and the releasing gripper following; a placement already clear
    stays."""
    from gfc.eval.planner import _terms_energy, reseat_table_places

    task = load_task(task_path("hammer_nail"))
    scene = make_task_scene(task.scene, 0)
    ct = compile_task(task, scene, StubLibrary())
    layout = ct.graph.compile()
    place = next(b for bs in ct.bindings for b in bs
                 if b.call.skill == "place" and b.call.args["obj"] == "lid")
    res = sample_plan(ct.graph, 2, sampler="sde", steps=10, seed=0)
    samples = {n: a.copy() for n, a in res.samples.items()}
    X_box = scene.object("box1").X_WO
    lid_on_box = gm.make(gm.position(X_box) * np.array([1, 1, 0]) + np.array([0, 0, 0.006]))
    samples[place.action][0] = gm.pose_to_vec9(lid_on_box)
    clear_spot = gm.make((0.28, -0.02, 0.006))     # between the arms, clear of everything
    samples[place.action][1] = gm.pose_to_vec9(clear_spot)
    terms = [t for t in layout.spatial if t.name.startswith("lid clear of ")
             and t.name.endswith(f"@{place.call.step}")]
    from gfc.eval.planner import _full
    before, bad = _terms_energy(terms, _full(layout, samples))
    assert bad.tolist() == [True, False]
    out, rows = reseat_table_places(ct, layout, samples, seed=0)
    after, _ = _terms_energy(terms, _full(layout, out))
    assert rows.tolist() == [0]
    assert float(after[0]) < float(before[0]) / 10
    np.testing.assert_array_equal(out[place.action][1], samples[place.action][1])
    np.testing.assert_allclose(out[place.nodes["effect_obj"]][0], out[place.action][0])
    X_new = gm.vec9_to_pose(out[place.action][0])
    assert abs(X_new[2, 3] - 0.006) < 1e-9 and X_new[2, 2] > 1 - 1e-9   # still flat on the table


def test_a_pick_from_a_box_keeps_the_gripper_clear_of_its_walls() -> None:
    """Hammer Nail's picks from box2 (the cube) and box1 (the hammer) carry a wall term on the
    grasp, and it costs nothing exactly when no gripper box meets a wall of box1 (the
    geometry check the place into a box uses), over grasps drawn around the hammer."""
    import torch

    from gfc.compose.spatial import GraspClear
    from gfc.skills.place import box_walls_O
    from gfc.skills.regrasp import GRIPPER_BOXES_E, gripper_meets

    task = load_task(task_path("hammer_nail"))
    scene = make_task_scene(task.scene, 0)
    g = compile_task(task, scene, StubLibrary()).graph
    walls = {f.name: f for f in g.spatial if "walls" in f.name and "grasp" in f.name}
    # the box each object lies in, and the boxes within NEAR_BOX of it (the lid rests on
    # box1, so its pick has none for box1; test_a_pick_keeps_the_wrist_clear_of_nearby_boxes)
    assert set(walls) == {"grasp (left) clear of box2's walls @3",
                          "grasp (left) clear of box1's walls @5",
                          "grasp (left) clear of box2's walls @1",
                          "grasp (left) clear of box3's walls @1",
                          "grasp (left) clear of box1's walls @3",
                          "grasp (left) clear of box2's walls @5",
                          "grasp (left) clear of box2's walls @8"}
    f = walls["grasp (left) clear of box1's walls @5"]
    assert isinstance(f.energy, GraspClear)
    pick = [t for t in g.temporal if t.name == "5:pick(left, hammer)"][0]
    assert f.nodes == (pick.action,)
    X_WO = scene.object("hammer").X_WO
    box = scene.object("box1")
    walls_W = [(box.X_WO @ X, h) for X, h in box_walls_O(box.kind)]
    rng = np.random.default_rng(0)
    agree = meets = 0
    for _ in range(300):
        p = rng.uniform((-0.15, -0.08, -0.02), (0.15, 0.08, 0.12))
        R = gm.rot_z(rng.uniform(-np.pi, np.pi)) @ gm.rot_x(np.pi + rng.uniform(-0.6, 0.6))
        X_OG = gm.make(p, R)
        hit = gripper_meets(X_WO @ X_OG, GRIPPER_BOXES_E, walls_W, 0.0)
        cost = float(f.energy.energy(torch.as_tensor(gm.pose_to_vec9(X_OG))[None])[0])
        agree += (cost > 1e-9) == hit
        meets += hit
    assert agree == 300
    assert 30 < meets < 270


def test_a_place_on_the_table_keeps_the_footprint_on_its_top() -> None:
    """Hammer Nail's lid placed on the table carries the table-top term: free with the lid in
    the table's middle, costly with it 4 cm from the edge (half of it over), and zero
    exactly when the lid's bounds keep TABLE_EDGE_MARGIN in from every edge."""
    import torch

    from gfc.compose.spatial import FootprintInside
    from gfc.sim.scene import TABLE_X, TABLE_Y
    from gfc.tasks.compile import TABLE_EDGE_MARGIN

    task = load_task(task_path("hammer_nail"))
    g = compile_task(task, make_task_scene(task.scene, 0), StubLibrary()).graph
    (f,) = [f for f in g.spatial if f.name == "lid on the table's top @2"]
    assert isinstance(f.energy, FootprintInside)
    place = [t for t in g.temporal if t.name == "2:place(left, lid, table)"][0]
    assert f.nodes[0] in place.nodes
    rng = np.random.default_rng(0)
    agree = on = 0
    for _ in range(300):
        X = gm.make((rng.uniform(-0.4, 1.05), rng.uniform(-1.1, 1.1), 0.01),
                    gm.rot_z(rng.uniform(-np.pi, np.pi)))
        lo, hi = pr.world_aabb("lid", X)
        m = TABLE_EDGE_MARGIN
        inside = bool(lo[0] >= TABLE_X[0] + m and hi[0] <= TABLE_X[1] - m and
                      lo[1] >= TABLE_Y[0] + m and hi[1] <= TABLE_Y[1] - m)
        cost = float(f.energy.energy(torch.as_tensor(gm.pose_to_vec9(X))[None])[0])
        agree += (cost < 1e-12) == inside
        on += inside
    assert agree == 300
    assert 30 < on < 270
    edge = gm.make((0.46, TABLE_Y[1] - 0.04, 0.01))
    assert float(f.energy.energy(torch.as_tensor(gm.pose_to_vec9(edge))[None])[0]) > 0.0


def test_a_pick_keeps_the_wrist_clear_of_nearby_boxes() -> None:
    """Hammer Nail's nail pick carries a walls term for box2, 28 cm away: a side grasp with the
    wrist towards box2 costs energy, the same grasp turned to face away from it none. The
    lid, resting on box1, gets no term for box1."""
    import torch

    task = load_task(task_path("hammer_nail"))
    scene = make_task_scene("hammer_nail", 0)
    g = compile_task(task, scene, StubLibrary()).graph
    names = [f.name for f in g.spatial]
    assert "grasp (left) clear of box2's walls @8" in names
    assert not any(n.startswith("grasp (left) clear of box1's walls @1") for n in names)
    term = next(f for f in g.spatial if f.name == "grasp (left) clear of box2's walls @8")
    X_WO = scene.object("nail").X_WO
    to_nail = X_WO[:2, 3] - scene.object("box2").X_WO[:2, 3]
    to_nail /= np.linalg.norm(to_nail)

    def side_grasp(approach: np.ndarray) -> np.ndarray:
        z = np.array([approach[0], approach[1], 0.0])        # the hand's approach, horizontal
        y = np.array([-approach[1], approach[0], 0.0])       # fingers close horizontally
        X_WG = np.eye(4)
        X_WG[:3, :3] = np.column_stack([np.cross(y, z), y, z])
        X_WG[:3, 3] = X_WO[:3, 3]
        return gm.inverse(X_WO) @ X_WG

    e = term.energy.energy(torch.tensor(gm.pose_to_vec9(np.stack(
        [side_grasp(to_nail), side_grasp(-to_nail)]))))
    assert float(e[0]) > 0.0 and float(e[1]) == 0.0


def test_a_grasp_rolls_about_the_part_it_closes_on() -> None:
    """rolled_about_part turns a grasp about the long axis of the part it closes on, through
    that part's centre line: a quarter turn of a grasp across the hammer's handle keeps its
    distance from the centre line and its place along the handle, and the closing axis turns
    onto the handle's other side. A cube has no long axis."""
    from gfc.eval.planner import rolled_about_part
    from gfc.sim.objects import KINDS

    k = KINDS["hammer"]
    handle = next(p for p in k.parts if p.name == "handle")
    X_OP = k.part_pose_O(handle)
    X_OG = X_OP @ gm.make((-0.05, 0.0, 0.005), gm.rot_x(np.pi))   # from above, across y
    X = rolled_about_part("hammer", X_OG, np.pi / 2)
    assert X is not None
    X_PG, X_PG2 = gm.inverse(X_OP) @ X_OG, gm.inverse(X_OP) @ X
    assert X_PG2[0, 3] == pytest.approx(X_PG[0, 3])
    assert np.linalg.norm(X_PG2[1:3, 3]) == pytest.approx(np.linalg.norm(X_PG[1:3, 3]))
    assert abs(X_PG[:3, 1] @ [0, 1, 0]) == pytest.approx(1.0)
    assert abs(X_PG2[:3, 1] @ [0, 0, 1]) == pytest.approx(1.0)          # now across z
    assert rolled_about_part("cube", np.eye(4), np.pi / 2) is None
    mug = KINDS["mug_pink"]
    wall = next(p for p in mug.parts if p.name.startswith("wall"))
    at_wall = mug.part_pose_O(wall) @ gm.make((0.0, 0.0, 0.01))
    assert rolled_about_part("mug_pink", at_wall, np.pi / 2) is None   # a ring segment


def test_grasps_left_off_square_are_tried_at_other_sides() -> None:
    """Hammer Place with the hand-over grasp sampled from the side, its fingers closing across
    the handle's height: placed flat in the box the lower finger would go through the floor,
    and the projection rolls the grasp onto the handle's edges (off square). resquare_grasps
    projects the grasp turned to the handle's other sides instead and keeps what leaves fewer
    constraints unmet: every candidate changed leaves fewer, its hand-over grasp square;
    those not changed are as projected."""
    from gfc.compose.sampling import polish
    from gfc.data.library import load_library
    from gfc.eval.planner import POLISH_READS, _terms_unmet, constraints_unmet, resquare_grasps
    from gfc.sim.objects import KINDS
    from gfc.tasks.compile import CONSTRAINT_WEIGHT

    task = load_task(task_path("hammer_place"))
    ct = compile_task(task, make_task_scene(task.scene, 3), load_library())
    layout = ct.graph.compile()
    sampled = sample_plan(layout, 4, steps=50, sampler="sde", seed=3, denoise=True).samples
    (b,) = [b for bs in ct.bindings for b in bs if b.call.skill == "regrasp"]
    k = KINDS["hammer"]
    handle = next(p for p in k.parts if p.name == "handle")
    # approach along the handle's -y, fingers closing along its z (across its height)
    R = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    side = k.part_pose_O(handle) @ gm.make((-0.06, 0.005, 0.0), R)
    sampled[b.action] = np.tile(gm.pose_to_vec9(side), (4, 1))
    projected = polish(layout, sampled, steps=400, min_weight=CONSTRAINT_WEIGHT, equal=True,
                       goals=True, reads=POLISH_READS)
    term = next(t for t in layout.spatial if t.name.startswith("grasp clear of hammer (right)"))

    def off_square(samples: dict[str, np.ndarray]) -> np.ndarray:
        return _terms_unmet(layout, samples, lambda t: t is term, 1e-4)

    assert off_square(projected).sum() > 0, "the projection leaves such a grasp off square"
    out, changed = resquare_grasps(ct, layout, sampled, projected, steps=400)
    assert len(changed) > 0
    before, after = constraints_unmet(layout, projected), constraints_unmet(layout, out)
    assert (after[changed] < before[changed]).all()
    assert (off_square(out)[changed] == 0).all()
    same = np.setdiff1d(np.arange(4), changed)
    for n in out:
        assert np.array_equal(out[n][same], projected[n][same])
