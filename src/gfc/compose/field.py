"""The composed score of a whole plan (Algorithm 1 lines 15–19, Eq. S4).

``ComposedField(layout)(x, σ)`` maps the sampled coordinates x (N, F) to the composed score (N, F):
every temporal factor scores its slice (all instances of a model and all candidates in one call),
the scores are scatter-added into one vector, nodes shared by n ≥ 2 temporal factors get the
average of their n scores, and the annealed spatial and goal scores are added. Observed nodes are
held at their values, noised to the current σ (a fixed noise draw per candidate).
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import os
import signal
import sys
import threading
import traceback
import weakref
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, Literal, get_args

import torch

from gfc.compose.spatial import _PoseEnergy, vec9_to_pR
from gfc.diffusion.factor import StackedFactors, stack_key
from gfc.errors import GFCError, SamplingError
from gfc.graph.core import Layout, ModelGroup, SpatialTerm

#: where the temporal score runs beside the spatial one: ``process`` a forked child process (a
#: second core, no shared interpreter lock), ``thread`` a second thread, ``off`` one after the
#: other; ``auto`` is ``process`` where :func:`process_overlap_unavailable` finds nothing
#: against it, else ``thread``. All give the same composed score to the bit.
Overlap = Literal["auto", "process", "thread", "off"]
OVERLAP_MODES: tuple[str, ...] = get_args(Overlap)


def annealed_weight(weight: float, sigma: float, n_nodes: int) -> float:
    """The weight of a spatial factor at noise level σ: w / (1 + n w σ²).

    A spatial energy is not noise-conditioned. For a quadratic factor over n nodes this is
    exactly the precision of its residual once each node carries noise σ², so it is full weight
    as σ → 0 and bounded by 1/(nσ²) at large σ — an explicit Euler step never explodes.
    """
    return weight / (1.0 + n_nodes * weight * sigma**2)


def _energy_key(term: SpatialTerm, *, pose_batch: bool = False) -> tuple[object, ...]:
    """Terms whose energies are equal (same class and parameters, same slice length) share one
    batched evaluation: the energies are row-wise, so their slices stack along the batch.
    ``pose_batch`` (the pose path of :class:`ComposedField`, which makes each parameter an
    energy lists in ``row_params`` one row each, and reads nodes without gradient node by
    node): those parameters and the read-only mask may differ."""
    e = term.energy
    params = []
    skip = set(getattr(e, "row_params", ())) if pose_batch else set()
    for k, v in sorted(vars(e).items()):
        if k in skip:
            continue
        if isinstance(v, torch.Tensor):
            v = (tuple(v.shape), tuple(v.detach().reshape(-1).tolist()))
        params.append((k, repr(v)))
    moves = None if term.moves is None or pose_batch else tuple(term.moves.tolist())
    return (type(e), tuple(params), int(term.idx.numel()), moves)


def batched_terms(terms: list[SpatialTerm], *, pose_batch: bool = False
                  ) -> list[tuple[SpatialTerm, list[int]]]:
    """Group terms by :func:`_energy_key`: (representative term, member positions in
    ``terms``) per group, in first-seen order."""
    groups: dict[tuple[object, ...], list[int]] = {}
    for i, t in enumerate(terms):
        groups.setdefault(_energy_key(t, pose_batch=pose_batch), []).append(i)
    return [(terms[m[0]], m) for m in groups.values()]


def _pose_nodes(term: SpatialTerm) -> list[tuple[int, bool]] | None:
    """(start in the full vector, moved) of each 9-D pose node of a pose energy's slice, or None
    where the term is not of that form (then it takes the generic path)."""
    e = term.energy
    if not isinstance(e, _PoseEnergy) or term.idx.numel() != 9 * e.n_nodes:
        return None
    out = []
    for i in range(e.n_nodes):
        block = term.idx[9 * i: 9 * i + 9]
        start = int(block[0])
        if not torch.equal(block, torch.arange(start, start + 9)):
            return None
        moved = True
        if term.moves is not None:
            m = term.moves[9 * i: 9 * i + 9]
            if bool((m == 0).all()):
                moved = False
            elif not bool((m == 1).all()):
                return None
        out.append((start, moved))
    return out


@dataclass
class _PoseBatch:
    """Pose terms evaluated together: every pose node they touch is turned into (p, R) once,
    then each group of equal energies (up to row parameters) evaluates its members' rows."""

    starts: torch.Tensor                       # (U * 9,) coordinates of the U pose nodes
    n_nodes: int                               # U
    any_read: bool                             # some term only reads some node
    # per group: energy stacked over its members, member positions, node rows (T, n) into
    # the table [U moved | U read-only]
    groups: list[tuple[_PoseEnergy, list[int], torch.Tensor]]


def _cast(energy: _PoseEnergy, dtype: torch.dtype) -> _PoseEnergy:
    """A copy of ``energy`` with its floating-point tensor parameters in ``dtype``: the energies
    keep theirs in float64 and convert on every call, some 200 copies per sampling step."""
    out = copy.copy(energy)
    for k, v in vars(energy).items():
        if isinstance(v, torch.Tensor) and v.is_floating_point():
            setattr(out, k, v.to(dtype))
    return out


def _pose_batch(terms: list[SpatialTerm], nodes: list[list[tuple[int, bool]]], n: int,
                dtype: torch.dtype) -> _PoseBatch:
    starts = sorted({s for ns in nodes for s, _ in ns})
    row = {s: i for i, s in enumerate(starts)}
    U = len(starts)
    groups = []
    for rep, members in batched_terms(terms, pose_batch=True):
        e = rep.energy
        assert isinstance(e, _PoseEnergy)
        stacked = e.stacked([terms[i].energy for i in members], n) if e.row_params else e
        pos = torch.tensor([[row[s] + (0 if moved else U) for s, moved in nodes[i]]
                            for i in members], dtype=torch.long)
        groups.append((_cast(stacked, dtype), members, pos))
    idx = (torch.tensor(starts, dtype=torch.long)[:, None] + torch.arange(9)).reshape(-1)
    return _PoseBatch(idx, U, any(not m for ns in nodes for _, m in ns), groups)


@dataclass
class _ModelStack:
    """Instances of learned models with networks of one shape, run as ONE stacked forward
    pass (:class:`StackedFactors`): the members are (model group, instance) pairs."""

    stacked: StackedFactors
    idx: torch.Tensor                # (M, D) positions in the full vector, one row per member
    Q: torch.Tensor | None           # (M, D, D) frame maps, or None when all are identity
    t: torch.Tensor | None           # (M, D)


def model_stacks(groups: list[ModelGroup]) -> tuple[list[_ModelStack], list[ModelGroup]]:
    """Split a layout's model groups into stacks of learned models of one network shape (two or
    more instances each) and the groups left to run alone."""
    by_key: dict[tuple[object, ...], list[ModelGroup]] = {}
    alone = []
    for g in groups:
        key = stack_key(g.model)
        if key is None:
            alone.append(g)
        else:
            by_key.setdefault(key, []).append(g)
    stacks = []
    for gs in by_key.values():
        if sum(g.idx.shape[0] for g in gs) < 2:
            alone.extend(gs)
            continue
        models = [g.model for g in gs for _ in range(g.idx.shape[0])]
        idx = torch.cat([g.idx for g in gs])
        Q = t = None
        if any(g.Q is not None for g in gs):
            K_D = [(g.idx.shape[0], g.idx.shape[1]) for g in gs]
            dt = next(g.Q.dtype for g in gs if g.Q is not None)
            Q = torch.cat([g.Q if g.Q is not None else torch.eye(D, dtype=dt).expand(K, D, D)
                           for g, (K, D) in zip(gs, K_D, strict=True)])
            t = torch.cat([g.t if g.t is not None else torch.zeros(K, D, dtype=dt)
                           for g, (K, D) in zip(gs, K_D, strict=True)])
        stacks.append(_ModelStack(StackedFactors(models), idx, Q, t))
    return stacks, alone


def process_overlap_unavailable() -> str | None:
    """Why the temporal score cannot run in a forked child process here, or None if it can.

    Fork only (the child inherits the loaded models; nothing is pickled), so Linux only; not
    from a daemonic process (a worker of a multiprocessing pool may have no children); and only
    with one intra-op thread, because GNU OpenMP's thread pool does not survive a fork."""
    if not sys.platform.startswith("linux") or "fork" not in mp.get_all_start_methods():
        return f"forking a process is not supported on {sys.platform}"
    if mp.current_process().daemon:
        return "this is a daemonic process (a pool worker), which may not start children"
    if torch.get_num_threads() != 1:
        return (f"torch runs {torch.get_num_threads()} intra-op threads; a forked child is "
                "safe with 1 (torch.set_num_threads(1), or GFC_THREADS=1 for the gfc command)")
    return None


def resolve_overlap(overlap: bool | str) -> str:
    """``overlap`` (a mode of :data:`OVERLAP_MODES`, or True for ``auto``, False for ``off``)
    -> the mode that will run: ``process``, ``thread`` or ``off``. Asking for ``process``
    where it is unavailable is an error that says why."""
    mode = ("auto" if overlap else "off") if isinstance(overlap, bool) else overlap
    if mode not in OVERLAP_MODES:
        raise GFCError(f"unknown overlap mode {overlap!r} (choose from "
                       f"{', '.join(OVERLAP_MODES)})")
    if mode in ("auto", "process"):
        why = process_overlap_unavailable()
        if why is None:
            return "process"
        if mode == "process":
            raise GFCError(f"the temporal score cannot run in a child process: {why}")
        return "thread"
    return mode


class ComposedField:
    """``stack_models``: learned models whose networks have one shape run as one stacked
    forward pass per step (the same function; False runs each model's own forward pass).
    ``overlap`` (:data:`Overlap`): where the temporal score runs while this thread computes
    the spatial score (the same values: the two are independent and summed in one order).
    Both are mostly small tensor ops whose Python side holds the interpreter lock, so a
    second thread overlaps them only in part; a forked child process runs them on the second
    core. A field that started a child process stops it in :meth:`close` (or as a context
    manager, or when the field is garbage-collected)."""

    def __init__(self, layout: Layout, *, obs_noise: torch.Tensor | None = None,
                 stack_models: bool = True, overlap: bool | Overlap = True) -> None:
        self.layout = layout
        self.obs_noise = obs_noise   # (N, O) fixed standard-normal draw, or None for clean values
        self.evaluations = 0
        self.stack_models = stack_models
        self.overlap = resolve_overlap(overlap)
        self._worker: _TemporalProcess | None = None
        self._stacks: tuple[list[_ModelStack], list[ModelGroup]] | None = None
        # per set of autograd terms: (representative, member positions, stacked index (T, D))
        self._groups: dict[tuple[int, ...],
                           list[tuple[SpatialTerm, list[int], torch.Tensor]]] = {}
        self._pose_batches: dict[tuple[object, ...], _PoseBatch] = {}
        # per set of autograd terms: positions of the pose terms, of the others, and the pose
        # terms' nodes (_pose_nodes)
        self._split: dict[tuple[int, ...],
                          tuple[list[int], list[int], list[list[tuple[int, bool]]]]] = {}

    def _batched(self, terms: list[SpatialTerm]
                 ) -> list[tuple[SpatialTerm, list[int], torch.Tensor]]:
        key = tuple(id(t) for t in terms)
        if key not in self._groups:   # depends on the terms only, not on σ or x
            self._groups[key] = [(rep, m, torch.stack([terms[i].idx for i in m]))
                                 for rep, m in batched_terms(terms)]
        return self._groups[key]

    def full(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        """Free coordinates (N, F) -> the full vector (N, dim), observed nodes filled in."""
        L = self.layout
        xf = x.new_empty(x.shape[0], L.dim)
        xf[:, L.free_idx] = x
        if L.obs_idx.numel():
            obs = L.obs_values.to(x.dtype).expand(x.shape[0], -1)
            if self.obs_noise is not None:
                obs = obs + sigma * self.obs_noise
            xf[:, L.obs_idx] = obs
        return xf

    @staticmethod
    def group_inputs(g: ModelGroup | _ModelStack, xf: torch.Tensor) -> torch.Tensor:
        """The slices of one model's K instances (or a stack's members), each in its factor's
        frame: (N, K, D)."""
        K, D = g.idx.shape
        xs = xf[:, g.idx.reshape(-1)].reshape(xf.shape[0], K, D)
        if g.Q is not None:
            xs = torch.einsum("kij,nkj->nki", g.Q, xs) + g.t            # into each factor's frame
        return xs

    def temporal_score(self, xf: torch.Tensor, sigma: float) -> torch.Tensor:
        """Sum of all temporal factor scores, scattered into the full vector (N, dim)."""
        N = xf.shape[0]
        out = torch.zeros_like(xf)
        groups = self.layout.groups
        if self.stack_models:
            if self._stacks is None:
                self._stacks = model_stacks(groups)
            stacks, groups = self._stacks
            for st in stacks:
                M, D = st.idx.shape
                xs = self.group_inputs(st, xf)                              # (N, M, D)
                s = st.stacked.score(xs.transpose(0, 1), sigma).transpose(0, 1)  # (N, M, D)
                if st.Q is not None:
                    s = torch.einsum("mij,nmi->nmj", st.Q, s)               # back by Qᵀ
                out.index_add_(1, st.idx.reshape(-1), s.reshape(N, M * D))
        for g in groups:
            K, D = g.idx.shape
            xs = self.group_inputs(g, xf)                               # (N, K, D)
            s = g.model.score(xs.reshape(N * K, D), sigma).reshape(N, K, D)
            if g.Q is not None:
                s = torch.einsum("kij,nki->nkj", g.Q, s)                # back by Qᵀ
            out.index_add_(1, g.idx.reshape(-1), s.reshape(N, K * D))
        return out

    def spatial_score(self, xf: torch.Tensor, sigma: float, *, goals: bool = True,
                      terms: list[SpatialTerm] | None = None) -> torch.Tensor:
        """Σ −w_eff ∇d over spatial (and goal) terms — all of the layout's, or ``terms`` —:
        closed-form gradients where an energy has them, ONE autograd pass for the others."""
        out = torch.zeros_like(xf)
        auto = []
        for term in self.layout.spatial if terms is None else terms:
            if (term.goal and not goals) or term.weight == 0.0:
                continue             # weight 0: a ranking check only (CompiledTask.checks)
            w = annealed_weight(term.weight, sigma, len(term.energy.node_dims))
            grad = getattr(term.energy, "grad", None)
            if grad is not None:
                g = grad(xf[:, term.idx])
                if term.moves is not None:
                    g = g * term.moves.to(g.dtype)
                out.index_add_(1, term.idx, -w * g)
            else:
                auto.append((term, w))
        if auto:
            N = xf.shape[0]
            key = tuple(id(t) for t, _ in auto)
            if key not in self._split:   # depends on the terms only, not on σ or x
                ns = [_pose_nodes(t) for t, _ in auto]
                self._split[key] = ([i for i, n in enumerate(ns) if n is not None],
                                    [i for i, n in enumerate(ns) if n is None],
                                    [n for n in ns if n is not None])
            pose_at, rest_at, nodes = self._split[key]
            pose, rest = [auto[i] for i in pose_at], [auto[i] for i in rest_at]
            with torch.enable_grad():
                xg = xf.detach().requires_grad_(True)
                total = xg.new_zeros(())
                if pose:
                    total = total + self._pose_energy(xg, pose, nodes)
                ws = [w for _, w in rest]
                for rep, members, idx in self._batched([t for t, _ in rest]):
                    T, D = idx.shape
                    xs = xg.index_select(1, idx.reshape(-1)).reshape(N, T, D).transpose(0, 1)
                    if rep.moves is not None:   # read-only coordinates: no gradient
                        m = rep.moves.to(xs.dtype)
                        xs = m * xs + (1 - m) * xs.detach()
                    e = rep.energy.energy(xs.reshape(T * N, D)).reshape(T, N)
                    w = torch.tensor([ws[i] for i in members], dtype=xg.dtype)
                    total = total + (w[:, None] * e).sum()
                (g,) = torch.autograd.grad(total, xg)
            out = out - g
        return out

    def _pose_energy(self, xg: torch.Tensor, auto: list[tuple[SpatialTerm, float]],
                     nodes: list[list[tuple[int, bool]]]) -> torch.Tensor:
        """Σ w d over pose terms: one Gram–Schmidt pass over every pose node they touch, then
        one evaluation per group of equal energies (row parameters one row each)."""
        N = xg.shape[0]
        terms = [t for t, _ in auto]
        key = (N, xg.dtype, *(id(t) for t in terms))
        batch = self._pose_batches.get(key)
        if batch is None:   # depends on the terms and N only, not on σ or x
            batch = self._pose_batches[key] = _pose_batch(terms, nodes, N, xg.dtype)
        U = batch.n_nodes
        # index_select, not indexing: its gradient is an index_add_, not an accumulating
        # index_put_
        p, R = vec9_to_pR(xg.index_select(1, batch.starts).reshape(N * U, 9))
        p, R = p.reshape(N, U, 3), R.reshape(N, U, 3, 3)
        if batch.any_read:   # read-only nodes: the same poses, without gradient
            p, R = torch.cat([p, p.detach()], 1), torch.cat([R, R.detach()], 1)
        total = xg.new_zeros(())
        for energy, members, pos in batch.groups:
            T, n = pos.shape
            flat = pos.reshape(-1)
            pg = p.index_select(1, flat).reshape(N, T, n, 3).transpose(0, 1).reshape(T * N, n, 3)
            Rg = R.index_select(1, flat).reshape(N, T, n, 3, 3).transpose(0, 1).reshape(
                T * N, n, 3, 3)
            e = energy.energy_poses([(pg[:, i], Rg[:, i]) for i in range(n)]).reshape(T, N)
            w = torch.tensor([auto[i][1] for i in members], dtype=xg.dtype)
            total = total + (w[:, None] * e).sum()
        return total

    def __call__(self, x: torch.Tensor, sigma: float) -> torch.Tensor:
        self.evaluations += 1
        L = self.layout
        xf = self.full(x, sigma)
        if self.overlap != "off" and L.spatial and L.groups:
            if self.overlap == "process":
                temporal = self._in_process(xf, sigma)
            else:
                temporal = _in_thread(self.temporal_score, xf, sigma)
            try:
                spatial = self.spatial_score(xf, sigma)
            except BaseException:
                self.close()       # the child's pending answer is dropped with it
                raise
            score = temporal() * L.comp_weight.to(x.dtype) + spatial  # Eq. S4 compensation
        else:
            score = self.temporal_score(xf, sigma) * L.comp_weight.to(x.dtype)   # Eq. S4
            if L.spatial:
                score = score + self.spatial_score(xf, sigma)
        return score[:, L.free_idx]

    def _in_process(self, xf: torch.Tensor, sigma: float) -> Any:
        """Send (xf, σ) to the child process (started on the first call, or again when xf's
        shape or dtype changes); returns a function that waits for its temporal score."""
        w = self._worker
        if w is None or w.x.shape != xf.shape or w.x.dtype != xf.dtype:
            self.close()
            w = self._worker = _TemporalProcess(self, xf.shape, xf.dtype)
        w.submit(xf, sigma)
        return w.result

    def close(self) -> None:
        """Stop the child process, if one runs (the field starts another when called again)."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def __enter__(self) -> ComposedField:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _TemporalProcess:
    """A forked child process that computes ``field.temporal_score`` on request. Its inputs and
    outputs live in shared memory (``x`` and ``out``, fixed shape), so a request is the σ sent
    through a pipe and the answer one short message back. The child ends when told to, when
    the pipe closes, or when its parent is gone."""

    def __init__(self, field: ComposedField, shape: torch.Size, dtype: torch.dtype) -> None:
        self.x = torch.zeros(shape, dtype=dtype).share_memory_()
        self.out = torch.zeros(shape, dtype=dtype).share_memory_()
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        # a weak reference: the process object keeps its arguments, and a strong one would keep
        # the field (which holds this object) alive; in the child the fork's copy stays alive
        self.proc = ctx.Process(target=_serve_temporal, name="gfc-temporal-score", daemon=True,
                                args=(weakref.ref(field), child, self.conn, self.x, self.out,
                                      os.getpid()))
        self.proc.start()
        child.close()
        self._stop = weakref.finalize(self, _stop_process, self.proc, self.conn)

    def submit(self, xf: torch.Tensor, sigma: float) -> None:
        self.x.copy_(xf)
        self.conn.send(float(sigma))

    def result(self) -> torch.Tensor:
        try:
            err = self.conn.recv()
        except (EOFError, OSError) as exc:
            self.proc.join(1.0)
            raise SamplingError(f"the temporal-score process ended unexpectedly (exit code "
                                f"{self.proc.exitcode})") from exc
        if err is not None:
            raise SamplingError(f"the temporal score failed in its process:\n{err}")
        return self.out.clone()

    def close(self) -> None:
        self._stop()


def _stop_process(proc: Any, conn: Connection) -> None:
    try:
        conn.send(None)
    except (OSError, ValueError):
        pass
    conn.close()
    proc.join(2.0)
    if proc.is_alive():
        proc.terminate()
        proc.join(2.0)


def _serve_temporal(field_ref: weakref.ref[ComposedField], conn: Connection,
                    parent_end: Connection, x: torch.Tensor, out: torch.Tensor, parent: int
                    ) -> None:
    """The child's loop: σ in, ``field.temporal_score(x, σ)`` into ``out``, None (or the
    error's traceback) back; None in (or the pipe closed, or the parent gone) ends it."""
    field = field_ref()
    assert field is not None
    parent_end.close()                      # so that the parent's exit closes the pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the parent's to handle
    torch.set_num_threads(1)
    while True:
        if not conn.poll(1.0):
            if os.getppid() != parent:
                return
            continue
        try:
            sigma = conn.recv()
        except (EOFError, OSError):
            return
        if sigma is None:
            return
        try:
            with torch.no_grad():
                out.copy_(field.temporal_score(x, sigma))
            answer = None
        except Exception:
            answer = traceback.format_exc()
        try:
            conn.send(answer)
        except OSError:                     # the parent stopped listening (closed the field)
            return


def _in_thread(fn: Any, *args: Any) -> Any:
    """Start ``fn(*args)`` in a new thread, under the caller's grad mode; returns a function
    that waits for it and returns its result or raises its exception. A thread per call, not
    a pool: nothing is left running (a later fork of this process copies no live thread)."""
    grad = torch.is_grad_enabled()
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            with torch.set_grad_enabled(grad):
                box["value"] = fn(*args)
        except BaseException as exc:  # re-raised in the caller's thread
            box["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()

    def result() -> Any:
        t.join()
        if "error" in box:
            raise box["error"]
        return box["value"]

    return result
