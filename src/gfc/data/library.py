"""The skill library: trained checkpoints shipped in ``gfc/library/`` with their manifest.

Planner-side API::

    lib = load_library()                      # the shipped library (or load_library(DIR))
    lib.entries                               # LibraryEntry per model (skill, object, target, …)
    lib.model("pick", "hammer")               # LearnedFactor, loaded once and cached
    lib.model("place", "cube", "box")         # Place needs its target kind
    lib.entry("move", "hammer").node_names    # ('pre_obj', 'pre_ee', 'action', 'effect_obj', …)

Weights are stored as float16 (the network computes in float32; halving the size keeps the
library committable), each checkpoint a verified safetensors + JSON pair of gfc.diffusion.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gfc.data.models import ModelKey, all_models, model_by_name
from gfc.errors import GFCError

LIBRARY_DIR = Path(__file__).resolve().parent.parent / "library"
MANIFEST = "manifest.json"
#: the network and training steps of the shipped library (see build_model): the paper's network
#: (Table S1). GFC-XS at 3000 steps gave samples 2-5 cm from any training grasp; GFC-S at
#: 8000 steps gets close to the data (bench/bench_library.py measures it)
NETWORK = "GFC-S"
TRAIN_STEPS = 8000
#: relative input tokens per skill (TrainConfig.relative): ReGrasp's model sees the giving
#: gripper in the object's frame, the frame its action (the new grasp X_OG) is in. On the
#: nail's 155 hand-overs it took eval-skills from 12 / 45 to 21 / 41 (two seeds); the same
#: token for Place and Move (the grasp, pre_ee in pre_obj's frame) changed nothing beyond
#: noise on place_nail_table and move_pot (39 / 57 against 36 / 56, 27 / 51 against 27 / 49)
RELATIVE_TOKENS: dict[str, tuple[tuple[str, str], ...]] = {
    "regrasp": (("pre_obj", "pre_other_ee"),),
}


@dataclass
class LibraryEntry:
    name: str
    skill: str
    object: str
    target: str | None
    tool: str | None
    checkpoint: str            # relative to the library directory (stem)
    signature: dict[str, Any]
    dataset_size: int
    yields: dict[str, Any]
    data_sha256: str
    train_seconds: float
    network: str
    train_steps: int
    final_loss: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> ModelKey:
        return model_by_name(self.name)

    @property
    def node_names(self) -> tuple[str, ...]:
        return tuple(n["name"] for n in self.signature["nodes"])

    @property
    def node_dims(self) -> tuple[int, ...]:
        return tuple(int(n["dim"]) for n in self.signature["nodes"])

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class SkillLibrary:
    def __init__(self, root: str | Path = LIBRARY_DIR) -> None:
        self.root = Path(root)
        path = self.root / MANIFEST
        if not path.is_file():
            raise GFCError(f"no skill library at {self.root} (missing {MANIFEST}); "
                           "build one with `gfc build-library`")
        d = json.loads(path.read_text())
        self.info: dict[str, Any] = {k: v for k, v in d.items() if k != "models"}
        self.entries: list[LibraryEntry] = [LibraryEntry(**e) for e in d["models"]]
        self._models: dict[str, Any] = {}

    def entry(self, skill: str, obj: str, target: str | None = None) -> LibraryEntry:
        for e in self.entries:
            if e.skill == skill and e.object == obj and (e.target == target or (
                    target is None and e.skill != "place")):
                return e
        have = ", ".join(e.name for e in self.entries if e.skill == skill) or "none"
        what = f"{skill}({obj}{', ' + target if target else ''})"
        raise GFCError(f"the skill library has no model for {what}; {skill} models: {have}")

    def model(self, skill: str, obj: str, target: str | None = None) -> Any:
        """The LearnedFactor of one model (one object per model, shared by all its uses)."""
        e = self.entry(skill, obj, target)
        if e.name not in self._models:
            from gfc.diffusion import load_learned_factor

            f = load_learned_factor(self.root / e.checkpoint, expected_node_dims=e.node_dims)
            self._models[e.name] = f
        return self._models[e.name]

    def by_name(self, name: str) -> LibraryEntry:
        for e in self.entries:
            if e.name == name:
                return e
        raise GFCError(f"the skill library has no model {name!r}")

    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.root.rglob("*") if f.is_file())


_CACHE: dict[Path, SkillLibrary] = {}


def load_library(root: str | Path | None = None) -> SkillLibrary:
    """The skill library at ``root`` (default: the shipped one), cached per directory."""
    p = Path(root or LIBRARY_DIR).resolve()
    if p not in _CACHE:
        _CACHE[p] = SkillLibrary(p)
    return _CACHE[p]


# --------------------------------------------------------------------------- building
def build_model(name: str, data_root: str, lib_root: str, work_root: str, steps: int,
                network: str, seed: int = 0,
                options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train one model on its collected data; write its fp16 checkpoint into the library.

    Returns its manifest entry. Runs in a worker process (one torch thread).
    """
    import torch

    from gfc.data.collect import training_matrix
    from gfc.diffusion import (
        TrainConfig,
        load_learned_factor,
        parse_signature,
        read_checkpoint,
        train_model,
        write_checkpoint,
    )

    torch.set_num_threads(1)
    key = model_by_name(name)
    x, prov = training_matrix(key, data_root)
    if len(x) < 2:
        raise GFCError(f"{name}: only {len(x)} transitions collected; run `gfc collect` first")
    sig = parse_signature(key.signature_dict())
    summary = prov["sources"]
    data_hash = "+".join(s["data_sha256"][:16] for s in summary)
    work = Path(work_root) / name
    t0 = time.perf_counter()
    res = train_model(np.asarray(x, dtype=np.float32), sig,
                      config=TrainConfig(**{"relative": RELATIVE_TOKENS.get(key.skill, ()),
                                            **(options or {}), "steps": steps,
                                            "network": network, "seed": seed,
                                            "checkpoint_every": 0}),
                      out=work, data_info={"data_manifest_sha256": data_hash})
    seconds = time.perf_counter() - t0
    tensors, meta, _ = read_checkpoint(work)
    half = {k: v.to(torch.float16) for k, v in tensors.items()}
    meta = {k: v for k, v in meta.items() if k not in ("format", "format_version", "weights")}
    meta["library"] = {"weights_dtype": "float16", "model": name}
    rel = f"models/{name}"
    write_checkpoint(Path(lib_root) / rel, half, meta)
    load_learned_factor(Path(lib_root) / rel, expected_node_dims=key.node_dims)  # verify
    yields = {s["model"]: {"successes": s["successes"], **s["counts"]} for s in summary}
    return LibraryEntry(
        name=name, skill=key.skill, object=key.obj, target=key.target, tool=key.tool,
        checkpoint=rel, signature=key.signature_dict(), dataset_size=int(len(x)),
        yields=yields, data_sha256=data_hash, train_seconds=round(seconds, 1),
        network=network, train_steps=steps, final_loss=round(float(res.final_loss), 5),
        extra={"data_sources": [s["model"] for s in summary]}).to_dict()


def write_manifest(lib_root: str | Path, entries: list[dict[str, Any]],
                   info: dict[str, Any]) -> Path:
    from gfc.data.store import atomic_write

    order = {k.name: i for i, k in enumerate(all_models())}
    entries = sorted(entries, key=lambda e: order.get(e["name"], 1 << 20))
    # the networks and step counts the entries were actually trained with
    info = {**info, "network": "+".join(sorted({str(e.get("network")) for e in entries})),
            "train_steps": sorted({int(e.get("train_steps", 0)) for e in entries})}
    d = {**info, "models": entries}
    path = Path(lib_root) / MANIFEST
    atomic_write(path, (json.dumps(d, indent=1) + "\n").encode())
    _CACHE.pop(Path(lib_root).resolve(), None)
    return path


def train_library(names: list[str], data_root: str | Path, lib_root: str | Path, *,
                  workers: int = 2, steps: int = TRAIN_STEPS, network: str = NETWORK,
                  seed: int = 0, progress: bool = True,
                  options: dict[str, Any] | None = None) -> Path:
    """Train the named models in parallel worker processes and (re)write the manifest.

    Entries of models not retrained are kept from the existing manifest, as long as the
    catalogue (gfc.data.models.all_models) still has them.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from multiprocessing import get_context

    from tqdm import tqdm

    lib_root = Path(lib_root)
    old: dict[str, dict[str, Any]] = {}
    if (lib_root / MANIFEST).is_file():
        old = {e["name"]: e for e in json.loads((lib_root / MANIFEST).read_text())["models"]}
    work = Path(data_root).parent / "train"
    known = {k.name for k in all_models()}
    entries = {n: e for n, e in old.items() if n in known}   # models gone from the catalogue drop
    t0 = time.perf_counter()
    bar = tqdm(total=len(names), desc="train", unit="model", disable=not progress,
               dynamic_ncols=True)
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futs = {pool.submit(build_model, n, str(data_root), str(lib_root), str(work), steps,
                            network, seed, options): n for n in names}
        try:
            for fut in as_completed(futs):
                e = fut.result()
                entries[e["name"]] = e
                bar.update(1)
                bar.set_postfix_str(f"{e['name']} {e['train_seconds']:.0f}s")
                write_manifest(lib_root, list(entries.values()), _info(seed))
        finally:
            bar.close()
    info = _info(seed)
    info["last_build_seconds"] = round(time.perf_counter() - t0, 1)
    return write_manifest(lib_root, list(entries.values()), info)


def _info(seed: int) -> dict[str, Any]:
    """The manifest's header (write_manifest adds the networks and steps of its entries)."""
    from gfc.version import __version__

    return {"format": "gfc-skill-library", "format_version": 1, "gfc_version": __version__,
            "frame": "every pose in the acting arm's base frame B, as gfc.geometry.pose_to_vec9",
            "weights_dtype": "float16", "train_seed": seed}
