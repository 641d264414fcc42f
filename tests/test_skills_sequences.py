"""Scripted end-to-end sequences with hand-written parameters (the world can do the tasks)."""

import pytest

from gfc.sim.render import save_animation
from gfc.sim.scene import make_task_scene
from gfc.sim.world import Recorder, World
from gfc.skills import scripted


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hammer_place_with_handover(seed):
    with World(make_task_scene("hammer_place", seed), seed=seed) as w:
        outs = scripted.hammer_place(w)
        assert [o.skill for o in outs] == ["pick", "move", "regrasp", "place"], outs
        assert all(o.ok for o in outs), [str(o) for o in outs]
        assert scripted.hammer_place_done(w)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pot_reorientation_with_both_arms(seed):
    with World(make_task_scene("pot_reorient", seed), seed=seed) as w:
        outs = scripted.pot_reorient(w)
        assert all(o.ok for o in outs), [str(o) for o in outs]
        assert scripted.pot_reorient_done(w)


@pytest.mark.slow
def test_sequence_frames_save_as_gif(tmp_path):
    with World(make_task_scene("pot_reorient", 0)) as w:
        w.recorder = Recorder(every=40, width=160, height=120)
        assert all(o.ok for o in scripted.pot_reorient(w))
        path = save_animation(w.recorder.frames, tmp_path / "pot.gif")
        assert len(w.recorder.frames) > 5 and path.stat().st_size > 1000
