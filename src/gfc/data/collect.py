"""Parallel, resumable collection of skill data (chunks executed by worker processes).

``collect(keys, root, ...)`` runs chunks of every model until each reaches its target number of
successful transitions. Chunks run in worker processes (spawn; each process runs ONE chunk and
exits, so the motion planner's process-wide random generator is seeded once per chunk and a
chunk's result depends on its seed alone). Finished chunks are written as shards at once
(gfc.data.store); a run that is killed — a worker or the whole process — resumes from the
shards on disk, losing at most the chunks that were in flight and duplicating none.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from gfc.data.episodes import ChunkResult, chunk_seed, run_chunk
from gfc.data.models import ModelKey, model_by_name
from gfc.data.store import ModelStore

#: successes per model (at least 100 per Pick and 300 per Move). Data alone did not keep a Move
#: model's samples in reach: 14% of move_lid's put the wrist beyond 0.80 m with GFC-XS on 165
#: and on 417 successes alike; GFC-S on 417 gave 9% (1% of the collected poses lie there)
DEFAULT_TARGETS = {"pick": 100, "move": 400, "place": 60, "push": 60, "pull": 60,
                   "regrasp": 150}
#: models collected beyond their skill's default: denser data where the shipped model's own
#: samples failed most (a mug's rim is a ring of grasps; the pot's two handles and rim; a
#: Push / Pull's hook position must follow the cube's to within 1-2 cm)
MODEL_TARGETS = {"pick_hammer": 500, "pick_pot": 500, "pick_mug_pink": 400,
                 "pick_mug_green": 400, "push_cube": 400, "pull_cube": 400,
                 "regrasp_cube": 200, "pick_nail": 200,
                 # Place models whose own samples succeeded least (0.50-0.70) on 50-56
                 # (the hammer into its box, trained on 123, fell from 0.72 to 0.52)
                 "place_nail_table": 120, "place_pot_table": 120, "place_cube_box": 120,
                 "place_mug_pink_table": 120, "place_hammer_table": 120}
#: proposals per chunk (a chunk builds one World, ~0.65 s, and runs these in it)
ATTEMPTS = {"pick": 30, "move": 30, "place": 12, "push": 16, "pull": 16, "regrasp": 16}
MAX_CHUNKS = 400

#: a test hook: "MODEL:CHUNK:MARKER" makes the worker running that chunk die once (marker file)
CRASH_ENV = "GFC_COLLECT_CRASH"


def _init_worker() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass
    try:
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_NONE)
    except ImportError:  # pragma: no cover
        pass


def _work(name: str, chunk: int, seed: int, attempts: int) -> ChunkResult:
    spec = os.environ.get(CRASH_ENV, "")
    if spec:
        model, c, marker = spec.split(":", 2)
        if model == name and int(c) == chunk and not Path(marker).exists():
            Path(marker).write_text("crashed\n")
            os._exit(13)
    return run_chunk(model_by_name(name), chunk, seed, attempts)


@dataclass
class Plan:
    key: ModelKey
    store: ModelStore
    target: int
    attempts: int

    def needed(self, in_flight: set[int]) -> int | None:
        """The next chunk index to run, or None if the done + in-flight chunks suffice."""
        total, i = 0, 0
        mean = self._mean_yield()
        while True:
            if total >= self.target:
                return None
            if i >= MAX_CHUNKS:
                return None
            if i in self.store.chunks:
                total += self.store.chunks[i]["successes"]
            elif i in in_flight:
                total += mean
            else:
                return i
            i += 1

    def _mean_yield(self) -> float:
        done = [c["successes"] for c in self.store.chunks.values()]
        return float(np.mean(done)) if done else max(1.0, 0.3 * self.attempts)


def collect(keys: list[ModelKey], root: str | Path, *, seed: int = 0, workers: int = 2,
            targets: dict[str, int] | None = None, target: int | None = None,
            attempts: int | None = None, progress: bool = True,
            on_shard: Callable[[ChunkResult], None] | None = None) -> dict[str, dict[str, Any]]:
    """Collect until every model has its target successes; returns each store's summary."""
    targets = {**DEFAULT_TARGETS, **(targets or {})}
    plans: list[Plan] = []
    for k in keys:
        st = ModelStore.open(root, k.name)
        n_att = attempts or int(st.settings.get("attempts_per_chunk") or ATTEMPTS[k.skill])
        tgt = target if target is not None else \
            (targets.get(k.name) or MODEL_TARGETS.get(k.name) or targets[k.skill])
        st.check_settings({"base_seed": seed, "attempts_per_chunk": n_att, "target_successes": tgt,
                           "skill": k.skill, **k.to_dict()})
        st.write_manifest()
        plans.append(Plan(k, st, tgt, n_att))
    total = sum(p.target for p in plans)
    have = sum(min(p.store.successes(), p.target) for p in plans)
    bar = tqdm(total=total, initial=have, desc="collect", unit="ok", disable=not progress,
               dynamic_ncols=True, smoothing=0.05)
    in_flight: dict[Future[ChunkResult], tuple[Plan, int]] = {}
    flying: dict[str, set[int]] = {p.key.name: set() for p in plans}

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                                   initializer=_init_worker, max_tasks_per_child=1)

    pool = new_pool()
    try:
        while True:
            # keep every worker busy (plus one queued), round-robin over the models
            progressed = True
            while len(in_flight) < workers + 1 and progressed:
                progressed = False
                def busy(q: Plan) -> tuple[int, int]:
                    return len(flying[q.key.name]), len(q.store.chunks)

                for p in sorted(plans, key=busy):
                    if len(in_flight) >= workers + 1:
                        break
                    i = p.needed(flying[p.key.name])
                    if i is None:
                        continue
                    s = chunk_seed(seed, p.key.name, i)
                    fut = pool.submit(_work, p.key.name, i, s, p.attempts)
                    in_flight[fut] = (p, i)
                    flying[p.key.name].add(i)
                    progressed = True
            if not in_flight:
                break
            done, _ = wait(list(in_flight), return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                p, i = in_flight.pop(fut)
                flying[p.key.name].discard(i)
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                before = min(p.store.successes(), p.target)
                p.store.add(res, p.attempts)
                bar.update(min(p.store.successes(), p.target) - before)
                bar.set_postfix_str(f"{p.key.name} #{i}: {len(res.arm)}/{p.attempts}")
                if on_shard is not None:
                    on_shard(res)
            if broken:  # a worker died: the others' chunks are lost too; run them again
                for p, i in in_flight.values():
                    flying[p.key.name].discard(i)
                in_flight.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                bar.write("collect: a worker process died; restarting its chunks")
                pool = new_pool()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    return {p.key.name: p.store.summary() for p in plans}


# --------------------------------------------------------------------------- training data
def node_matrix(key: ModelKey, data: dict[str, np.ndarray]) -> np.ndarray:
    """(M, dim) training matrix of a collected model, columns in signature order."""
    return np.concatenate([np.asarray(data[f"node/{n}"], dtype=np.float64).reshape(
        len(data["arm"]), -1) for n in key.node_names], axis=1)


def training_matrix(key: ModelKey, root: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """A model's training data and its provenance (source store, counts, hashes)."""
    st = ModelStore.open(root, key.name)
    return node_matrix(key, st.load()), {"sources": [st.summary()]}


def time_left(seconds: float) -> str:
    return time.strftime("%H:%M:%S", time.gmtime(max(0.0, seconds)))
