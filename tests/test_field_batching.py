"""The composed field's batching is the same function as its factor-by-factor definition:
learned models of one network shape run as one stacked forward pass, and pose energies share
one Gram–Schmidt pass with their parameters one row each."""

from __future__ import annotations

import multiprocessing as mp

import pytest
import torch

from gfc.compose import sample_plan
from gfc.compose.field import (
    ComposedField,
    _pose_nodes,
    annealed_weight,
    batched_terms,
    resolve_overlap,
)
from gfc.data.library import load_library
from gfc.diffusion.factor import StackedFactors
from gfc.errors import GFCError, SamplingError
from gfc.sim.scene import make_task_scene
from gfc.tasks import task_path
from gfc.tasks.compile import compile_task
from gfc.tasks.spec import load_task


@pytest.fixture(scope="module")
def library():  # type: ignore[no-untyped-def]
    return load_library()


def _model(library, name: str):  # type: ignore[no-untyped-def]
    e = library.by_name(name)
    return library.model(e.skill, e.object, e.target)


@pytest.fixture(scope="module")
def hammer_nail(library):  # type: ignore[no-untyped-def]
    task = load_task(task_path("hammer_nail"))
    return compile_task(task, make_task_scene(task.scene, 0), library).graph.compile()


def test_stacked_factors_match_each_model(library) -> None:  # type: ignore[no-untyped-def]
    names = ["pick_lid", "pick_hammer", "pick_hammer", "pick_nail"]   # a model twice, too
    factors = [_model(library, n) for n in names]
    stacked = StackedFactors(factors)
    g = torch.Generator().manual_seed(0)
    for sigma in (0.01, 0.3, 4.0):
        x = torch.randn(len(names), 7, factors[0].dim, generator=g)
        got = stacked.score(x, sigma)
        want = torch.stack([f.score(x[m], sigma) for m, f in enumerate(factors)])
        assert torch.allclose(got, want, rtol=1e-5, atol=1e-5 * float(want.abs().max()))
    # the members are not interchangeable: swapping two changes their rows
    swapped = StackedFactors([factors[1], factors[0], factors[2], factors[3]]).score(x, 0.3)
    assert not torch.allclose(swapped[:2], stacked.score(x, 0.3)[:2], atol=1e-3)


def test_stacked_factors_refuse_networks_of_other_shapes(library) -> None:  # type: ignore
    with pytest.raises(ValueError, match="one shape"):
        StackedFactors([_model(library, "pick_lid"), _model(library, "place_lid_table")])


def test_stacked_temporal_score_matches_model_by_model(hammer_nail) -> None:  # type: ignore
    layout = hammer_nail
    g = torch.Generator().manual_seed(1)
    x = torch.randn(5, layout.free_dim, generator=g) * 0.5
    stacked, alone = ComposedField(layout), ComposedField(layout, stack_models=False)
    for sigma in (0.02, 0.5):
        xf = stacked.full(x, sigma)
        got, want = stacked.temporal_score(xf, sigma), alone.temporal_score(xf, sigma)
        assert torch.allclose(got, want, rtol=1e-5, atol=1e-5 * float(want.abs().max()))
    stacks, rest = stacked._stacks  # type: ignore[misc]
    assert len(stacks) + len(rest) < len(layout.groups), "nothing was stacked"


def _term_by_term(layout, xf: torch.Tensor, sigma: float) -> torch.Tensor:  # type: ignore
    """−Σ w_eff ∇d, one term at a time, read-only coordinates masked: the definition."""
    out = torch.zeros_like(xf)
    for t in layout.spatial:
        xg = xf.detach().requires_grad_(True)
        e = t.energy.energy(xg[:, t.idx]).sum()
        (grad,) = torch.autograd.grad(e, xg)
        grad = grad[:, t.idx]
        if t.moves is not None:
            grad = grad * t.moves
        w = annealed_weight(t.weight, sigma, len(t.energy.node_dims))
        out.index_add_(1, t.idx, -w * grad)
    return out


def test_batched_spatial_score_matches_term_by_term(hammer_nail) -> None:  # type: ignore
    layout = hammer_nail
    pose = [t for t in layout.spatial
            if getattr(t.energy, "grad", None) is None and _pose_nodes(t) is not None]
    # the case worth testing: terms of one class with different parameters share a group,
    # and some terms read nodes they must not move
    assert len(batched_terms(pose, pose_batch=True)) < len(batched_terms(pose))
    assert any(t.moves is not None for t in pose)
    field = ComposedField(layout)
    g = torch.Generator().manual_seed(2)
    for sigma in (0.0, 0.05):
        x = torch.randn(6, layout.free_dim, generator=g) * 0.6
        xf = field.full(x, sigma)
        got, want = field.spatial_score(xf, sigma), _term_by_term(layout, xf, sigma)
        assert torch.allclose(got, want, rtol=1e-4, atol=1e-5 * float(want.abs().max()))


def test_overlapped_field_is_the_serial_one(hammer_nail) -> None:  # type: ignore
    """The temporal score computed in a second thread, beside the spatial score, gives the same
    composed score to the bit, and the thread runs under the caller's grad mode."""
    layout = hammer_nail
    g = torch.Generator().manual_seed(3)
    x = torch.randn(4, layout.free_dim, generator=g) * 0.4
    serial = ComposedField(layout, overlap=False)
    overlapped = ComposedField(layout, overlap="thread")
    with torch.no_grad():
        for sigma in (0.01, 0.7):
            assert torch.equal(overlapped(x, sigma), serial(x, sigma))
    seen = []

    def temporal(xf: torch.Tensor, sigma: float) -> torch.Tensor:
        seen.append(torch.is_grad_enabled())
        return torch.zeros_like(xf)

    overlapped.temporal_score = temporal  # type: ignore[method-assign]
    with torch.no_grad():
        overlapped(x, 0.1)
    assert seen == [False]


def test_an_error_in_the_overlapped_temporal_score_reaches_the_caller(hammer_nail) -> None:  # type: ignore
    field = ComposedField(hammer_nail, overlap="thread")

    def broken(xf: torch.Tensor, sigma: float) -> torch.Tensor:
        raise RuntimeError("model exploded")

    field.temporal_score = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="model exploded"):
        field(torch.zeros(2, hammer_nail.free_dim), 0.1)


@pytest.fixture
def one_thread():  # type: ignore[no-untyped-def]
    """A forked child process needs one intra-op thread (GNU OpenMP does not survive a fork)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_the_temporal_score_in_a_child_process_is_the_serial_one(hammer_nail, one_thread
                                                                 ) -> None:  # type: ignore
    """The forked child computes the same composed score to the bit, at every σ and for a
    second batch size (which starts a new child); close() stops it, and sample_plan leaves no
    child behind and draws the same samples as with the thread or no overlap."""
    layout = hammer_nail
    g = torch.Generator().manual_seed(4)
    serial = ComposedField(layout, overlap="off")
    with ComposedField(layout, overlap="process") as field, torch.no_grad():
        for n, sigma in ((4, 0.01), (4, 0.7), (3, 0.2)):
            x = torch.randn(n, layout.free_dim, generator=g) * 0.4
            assert torch.equal(field(x, sigma), serial(x, sigma))
        worker = field._worker
        assert worker is not None and worker.proc.is_alive()
    assert not worker.proc.is_alive() and field._worker is None
    runs = [sample_plan(layout, 3, steps=4, sampler="sde", seed=1, overlap=m).samples
            for m in ("process", "thread", "off")]
    assert not mp.active_children()
    for other in runs[1:]:
        assert all((other[k] == runs[0][k]).all() for k in runs[0])


def test_an_error_in_the_child_process_reaches_the_caller(hammer_nail, one_thread
                                                          ) -> None:  # type: ignore
    field = ComposedField(hammer_nail, overlap="process")

    def broken(xf: torch.Tensor, sigma: float) -> torch.Tensor:
        raise RuntimeError("model exploded")

    field.temporal_score = broken  # type: ignore[method-assign]   # the child inherits it
    with pytest.raises(SamplingError, match="(?s)temporal score failed.*model exploded"):
        field(torch.zeros(2, hammer_nail.free_dim), 0.1)
    field.close()
    assert not mp.active_children()


def test_a_child_process_whose_parent_end_closes_exits(hammer_nail, one_thread
                                                       ) -> None:  # type: ignore
    field = ComposedField(hammer_nail, overlap="process")
    with torch.no_grad():
        field(torch.zeros(2, hammer_nail.free_dim), 0.1)
    worker = field._worker
    assert worker is not None
    worker.conn.close()                      # as if the parent had died
    worker.proc.join(10.0)
    assert not worker.proc.is_alive()
    field.close()


def test_overlap_modes_are_checked() -> None:
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(GFCError, match="2 intra-op threads"):
            resolve_overlap("process")
        assert resolve_overlap(True) == "thread" and resolve_overlap(False) == "off"
        torch.set_num_threads(1)
        assert resolve_overlap("auto") == "process"
    finally:
        torch.set_num_threads(before)
    with pytest.raises(GFCError, match="unknown overlap mode 'fast'"):
        resolve_overlap("fast")


def test_an_error_beside_the_child_process_stops_it_quietly(hammer_nail, one_thread, capfd
                                                            ) -> None:  # type: ignore
    """The spatial score failing while the child computes: the error reaches the caller, the
    child is stopped, and it prints nothing (its answer to a closed pipe is dropped)."""
    field = ComposedField(hammer_nail, overlap="process")

    def broken(xf: torch.Tensor, sigma: float, **kw: object) -> torch.Tensor:
        raise RuntimeError("spatial exploded")

    field.spatial_score = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="spatial exploded"), torch.no_grad():
        field(torch.zeros(2, hammer_nail.free_dim), 0.1)
    assert field._worker is None and not mp.active_children()
    assert capfd.readouterr().err == ""
