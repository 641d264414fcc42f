import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gfc import geometry as gm
from gfc.errors import GFCError
from gfc.sim.motion import edge_free, plan_joint_path
from gfc.sim.planning import Query
from gfc.sim.render import render_rgb
from gfc.sim.scene import TASKS, ObjectSpec, SceneSpec, make_task_scene, on_table
from gfc.sim.world import World


@pytest.fixture(scope="module")
def hammer_world():
    w = World(make_task_scene("hammer_place", 0))
    yield w
    w.close()


def test_scenes_are_seeded_plain_data():
    a, b = make_task_scene("hammer_nail", 3), make_task_scene("hammer_nail", 3)
    c = make_task_scene("hammer_nail", 4)
    assert a.to_dict() == b.to_dict()
    assert a.to_dict() != c.to_dict()
    assert SceneSpec.from_dict(a.to_dict()).to_dict() == a.to_dict()
    assert {"box1", "box2", "box3", "lid", "cube", "hammer", "nail", "brick"} <= set(a.names)
    with pytest.raises(GFCError):
        make_task_scene("no_such_task", 0)


@pytest.mark.parametrize("task", TASKS)
def test_objects_standing_on_the_table_do_not_overlap(task):
    """No two objects that stand on the table start inside each other (static boxes stay
    so): their footprints, boxes turned by their yaw, are apart over 40 seeds; an object in a
    box lies within its walls."""
    from gfc.sim.objects import KINDS

    def footprint(o: ObjectSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lo, hi = KINDS[o.kind].aabb_O()
        R = o.X_WO[:2, :2]
        return o.X_WO[:2, 3] + R @ ((lo + hi)[:2] / 2), R, (hi - lo)[:2] / 2

    def gap(a: ObjectSpec, b: ObjectSpec) -> float:
        (ca, Ra, ha), (cb, Rb, hb) = footprint(a), footprint(b)
        return max(abs((cb - ca) @ n) - np.sum(ha * np.abs(Ra.T @ n))
                   - np.sum(hb * np.abs(Rb.T @ n)) for n in [*Ra.T, *Rb.T])

    from gfc.sim.objects import WALL

    def inside(o: ObjectSpec, box: ObjectSpec) -> bool:
        """o's footprint corners within the box's inner walls."""
        c, R, h = footprint(o)
        cb, Rb, hb = footprint(box)
        corners = [c + R @ (h * np.array(s)) for s in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
        return all((np.abs(Rb.T @ (k - cb)) <= hb - WALL + 1e-9).all() for k in corners)

    for seed in range(40):
        spec = make_task_scene(task, seed)
        standing = [o for o in spec.objects
                    if abs(o.X_WO[2, 3] - KINDS[o.kind].bottom) < 1e-6]
        for i, a in enumerate(standing):
            for b in standing[i + 1:]:
                assert gap(a, b) > 0.0, (seed, a.name, b.name, gap(a, b))
        # and what lies in a box lies within its walls (a hammer's handle once went through)
        boxes = [o for o in standing if o.kind in ("box", "hammer_box")]
        for o in spec.objects:
            holder = [b for b in boxes if b is not o and
                      np.abs(footprint(b)[1].T @ (footprint(o)[0] - footprint(b)[0])).max()
                      < footprint(b)[2].min() and o.kind != "lid"]
            for b in holder:
                assert inside(o, b), (seed, o.name, b.name)


@pytest.mark.parametrize("task", TASKS)
def test_world_builds_and_objects_rest_where_specified(task):
    spec = make_task_scene(task, 1)
    with World(spec) as w:
        for o in spec.objects:  # object frame = COM frame: no hidden offset
            dp, dr = gm.pose_distance(w.object_pose(o.name), o.X_WO)
            assert dp < 0.005 and dr < 0.05, (o.name, dp, dr)


def test_reach_layout_needs_a_handover(hammer_world):
    w = hammer_world
    w.sync_planning()
    X_WE = w.object_pose("hammer") @ gm.make((-0.05, 0, 0), gm.rot_x(np.pi))
    assert w.ik("left", X_WE) is not None
    assert w.ik("right", X_WE) is None
    box = w.object_pose("box") @ gm.make((0, 0, 0.1), gm.rot_x(np.pi))
    assert w.ik("right", box) is not None
    assert w.ik("left", box) is None


def test_ik_recipe_solves_reachable_poses(hammer_world):
    w = hammer_world
    kin = w.planning.arms["left"]
    rng = np.random.default_rng(0)
    solved = 0
    for _ in range(30):
        q = rng.uniform(kin_low := np.array([-2.5, -1.5, -2.5, -2.8, -2.5, 0.2, -2.5]),
                        -kin_low * np.array([1, 1, 1, 0, 1, 0, 1]) + np.array(
                            [0, 0, 0, -0.2, 0, 3.4, 0]))
        X = kin.fk(q)
        q_sol = kin.ik(X, None, rng)
        if q_sol is not None:
            dp, dr = gm.pose_distance(kin.fk(q_sol), X)
            assert dp < 1e-3 and dr < 1e-2
            solved += 1
    assert solved >= 28


# grasp poses (X_BE, in the arm's base) that executions declared unreachable with 12 random
# restarts: low and close to the base, one of a mug tilted 40 degrees, one of a hand-over
HARD_REACHABLE_X_BE = [
    [[0.7551, -0.0073, 0.6556, 0.3743], [-0.0173, -0.9998, 0.0088, -0.0536],
     [0.6554, -0.018, -0.7551, 0.0468]],
    [[0.0891, 0.1232, 0.9884, 0.3964], [0.9959, -0.0243, -0.0867, -0.169],
     [0.0133, 0.9921, -0.1248, 0.0335]],
]


@pytest.mark.parametrize("rows", HARD_REACHABLE_X_BE)
def test_ik_restarts_solve_low_poses_close_to_the_base(hammer_world, rows):
    kin = hammer_world.planning.arms["left"]
    X_BE = np.vstack([np.asarray(rows), [0.0, 0.0, 0.0, 1.0]])
    X_BE[:3, :3] = Rotation.from_matrix(X_BE[:3, :3]).as_matrix()   # rounded: re-orthonormalise
    X_WE = kin.X_WB @ X_BE
    assert kin.ik(X_WE, None, np.random.default_rng(0), restarts=12) is None
    q = kin.ik(X_WE, None, np.random.default_rng(0))
    assert q is not None
    dp, dr = gm.pose_distance(kin.fk(q), X_WE)
    assert dp < 1e-3 and dr < 1e-2


def test_home_is_collision_free(hammer_world):
    w = hammer_world
    ps = w.sync_planning()
    for arm in ("left", "right"):
        assert ps.free({arm: w.arm_q(arm)}, w.query((arm,)))


def test_one_cm_wall_cannot_be_skipped():
    spec = SceneSpec("wall", 0, [ObjectSpec("wall", "wall", on_table("wall", 0.5, 0.4))])
    with World(spec) as w:
        ps = w.sync_planning()
        kin = ps.arms["left"]
        q0 = kin.ik(gm.make((0.44, 0.4, 0.05), gm.rot_x(np.pi)), None)
        q1 = kin.ik(gm.make((0.56, 0.4, 0.05), gm.rot_x(np.pi)), q0)
        assert q0 is not None and q1 is not None
        query = Query(("left",))
        assert ps.free({"left": q0}, query) and ps.free({"left": q1}, query)
        assert not edge_free(ps, "left", q0, q1, query)
        res = plan_joint_path(ps, "left", q0, q1, query, timeout=5.0)
        assert res.path is not None, res.reason
        for a, b in zip(res.path[:-1], res.path[1:], strict=True):
            assert edge_free(ps, "left", a, b, query)


class _SlabScene:
    """A joint-space obstacle: a slab 5 mrad thick across joint 0 at 0.511 rad, with a hole
    where joint 1 lies in [0.3, 0.6]; the planner's coarse edges step over the slab."""

    def free(self, qs: dict, query: Query) -> bool:
        q = qs["left"]
        return not (0.511 <= q[0] <= 0.516 and not 0.3 <= q[1] <= 0.6)


def test_a_coarse_path_through_a_thin_obstacle_is_planned_again_finely():
    from gfc.sim.motion import COARSE_EDGE_STEP, EDGE_STEP, _edge_ok

    ps = _SlabScene()
    q0, q1 = np.zeros(7), np.r_[1.0, np.zeros(6)]
    query = Query(("left",))

    def free(q: np.ndarray) -> bool:
        return ps.free({"left": q}, query)

    assert _edge_ok(free, q0, q1, COARSE_EDGE_STEP)
    assert not _edge_ok(free, q0, q1, EDGE_STEP)
    res = plan_joint_path(ps, "left", q0, q1, query, timeout=10.0)  # type: ignore[arg-type]
    assert res.path is not None, res.reason
    assert all(_edge_ok(free, a, b, EDGE_STEP)
               for a, b in zip(res.path[:-1], res.path[1:], strict=True))
    crossing = [q for q in res.path if 0.3 <= q[1] <= 0.6]
    assert crossing, "the path goes through the hole"


class _WallScene:
    """A joint-space wall across joint 0 at 0.5 rad with no way through: every query across it
    runs out of its budget. Counts its checks."""

    def __init__(self) -> None:
        self.checks = 0

    def free(self, qs: dict, query: Query) -> bool:
        self.checks += 1
        return not 0.49 <= qs["left"][0] <= 0.51


def test_the_planner_stops_after_a_check_budget_not_a_time():
    from gfc.sim.motion import CHECK_SECONDS

    ps = _WallScene()
    res = plan_joint_path(ps, "left", np.zeros(7), np.r_[1.0, np.zeros(6)], Query(("left",)),
                          timeout=0.4)  # type: ignore[arg-type]
    budget = int(0.4 / CHECK_SECONDS)
    assert res.path is None and f"{budget} collision checks" in res.reason
    # the planner's checks plus the few of the endpoints and the straight edge before it
    assert budget <= ps.checks <= budget + 400


_SLOW_PLAN = """
import os, time, numpy as np
from gfc.sim.motion import plan_joint_path
from gfc.sim.planning import Query
class Slab:
    def free(self, qs, query):
        if os.environ.get("SLOW"):
            time.sleep(2e-4)
        q = qs["left"]
        return not (0.511 <= q[0] <= 0.516 and not 0.3 <= q[1] <= 0.6)
res = plan_joint_path(Slab(), "left", np.zeros(7), np.r_[1.0, np.zeros(6)], Query(("left",)),
                      timeout=10.0)
print(np.round(np.array(res.path), 9).tolist())
"""


def test_a_planned_path_does_not_depend_on_the_machine_speed():
    """The same query in two fresh processes, one with every collision check 0.2 ms slower
    (a busy machine): the same path, simplification included."""
    import os

    runs = []
    for slow in ("", "1"):
        env = {**os.environ, "SLOW": slow}
        r = subprocess.run([sys.executable, "-c", _SLOW_PLAN], capture_output=True, text=True,
                           env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        runs.append(r.stdout.strip().splitlines()[-1])
    assert runs[0] == runs[1]
    assert len(json.loads(runs[0])) >= 3   # a path with a detour, not the straight edge


def test_render_shows_a_scene(hammer_world, tmp_path):
    img = render_rgb(hammer_world, 640, 480)
    assert img.shape == (480, 640, 3)
    assert img.std() > 10


def test_cli_render_writes_png(tmp_path):
    out = tmp_path / "scene.png"
    r = subprocess.run([sys.executable, "-m", "gfc.cli", "render", "pot_reorient", "--seed", "2",
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000
    r = subprocess.run([sys.executable, "-m", "gfc.cli", "render", "bogus", "--out",
                        str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown task" in r.stderr
