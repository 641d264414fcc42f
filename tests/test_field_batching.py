"""The composed field's batching is the same function as its factor-by-factor definition:
learned models of one network shape run as one stacked forward pass, and pose energies share
one Gram–Schmidt pass with their parameters one row each."""

from __future__ import annotations

import pytest
import torch

from gfc.compose.field import ComposedField, _pose_nodes, annealed_weight, batched_terms
from gfc.data.library import load_library
from gfc.diffusion.factor import StackedFactors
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
    serial, overlapped = ComposedField(layout, overlap=False), ComposedField(layout)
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
    field = ComposedField(hammer_nail)

    def broken(xf: torch.Tensor, sigma: float) -> torch.Tensor:
        raise RuntimeError("model exploded")

    field.temporal_score = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="model exploded"):
        field(torch.zeros(2, hammer_nail.free_dim), 0.1)
