"""Sharded skill-data storage: one npz shard per collected chunk, and a JSON manifest.

Layout (``ROOT/<model>/``)::

    shard_00000.npz   node/<name> (M, dim) float64, arm (M,) int8 [0 left, 1 right],
                      grasp (M, 9) [Pick/Move: measured X_OG], meta (a JSON string: chunk,
                      seed, attempts, counts by outcome type, failure reasons, seconds)
    manifest.json     the model, base seed, attempts per chunk, target, and per chunk its file,
                      sha256, successes and counts

Every file is written to a temporary name and renamed into place, so a killed writer leaves
either the old file or the new one. A shard is the unit of work: it is written once, whole; the
manifest is re-derived from the shards on open, so a shard written just before a kill is kept
and never duplicated (its chunk index names it). The dataset of a model is the shards
0..K-1 with K the smallest count reaching the target successes: the same data whatever the
number of workers or the order in which chunks finished.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from gfc.data.episodes import ChunkResult
from gfc.diffusion.checkpoint import atomic_write_bytes

SHARD = "shard_{:05d}.npz"
MANIFEST = "manifest.json"


atomic_write = atomic_write_bytes  # one implementation of atomic writes in the package


def read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """The JSON objects of an append-only log, one per line (none if there is no file). A
    line cut by an interruption, or one that is not an object, is skipped: what it recorded
    is simply done again."""
    if not path.exists():
        return
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            yield rec


def open_jsonl_append(path: Path) -> IO[str]:
    """An append-only log opened for appending. After a line cut by an interruption it starts
    a fresh line, so the next record is not glued to the cut one (and lost with it)."""
    cut = False
    if path.exists() and path.stat().st_size:
        with path.open("rb") as fh:
            fh.seek(-1, 2)
            cut = fh.read(1) != b"\n"
    fh = path.open("a")
    if cut:
        fh.write("\n")
    return fh


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def shard_bytes(res: ChunkResult, attempts: int) -> bytes:
    arrays = res.arrays()
    meta = {"model": res.model, "chunk": res.chunk, "seed": res.seed, "attempts": attempts,
            "successes": len(res.arm), "counts": res.counts, "reasons": res.reasons,
            "seconds": round(res.seconds, 3)}
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    return buf.getvalue()


@dataclass
class ModelStore:
    """The shards and manifest of one model's data."""

    root: Path
    model: str
    chunks: dict[int, dict[str, Any]] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def dir(self) -> Path:
        return self.root / self.model

    @classmethod
    def open(cls, root: str | Path, model: str) -> ModelStore:
        """Read the shards on disk (dropping unreadable or foreign ones) and the settings."""
        s = cls(Path(root), model)
        man = s.dir / MANIFEST
        if man.is_file():
            try:
                s.settings = dict(json.loads(man.read_text()).get("settings", {}))
            except (json.JSONDecodeError, UnicodeDecodeError):
                s.settings = {}
        if s.dir.is_dir():
            for f in sorted(s.dir.glob("shard_*.npz")):
                blob = f.read_bytes()
                try:
                    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
                        meta = json.loads(str(z["meta"]))
                except Exception:  # noqa: BLE001 - a torn or foreign file: redo that chunk
                    f.unlink()
                    continue
                if meta.get("model") != model or f.name != SHARD.format(meta["chunk"]):
                    continue
                s.chunks[int(meta["chunk"])] = {
                    "file": f.name, "sha256": sha256(blob), "seed": meta["seed"],
                    "attempts": meta["attempts"], "successes": meta["successes"],
                    "counts": meta["counts"], "seconds": meta["seconds"]}
        return s

    def check_settings(self, settings: dict[str, Any]) -> None:
        """Refuse to extend data collected with other settings (seed, chunk size)."""
        from gfc.errors import GFCError

        for k in ("base_seed", "attempts_per_chunk"):
            if self.chunks and k in self.settings and self.settings[k] != settings[k]:
                raise GFCError(
                    f"{self.dir}: data was collected with {k}={self.settings[k]}, not "
                    f"{settings[k]}; use another --data directory or the same settings")
        self.settings.update(settings)

    def add(self, res: ChunkResult, attempts: int) -> None:
        blob = shard_bytes(res, attempts)
        f = self.dir / SHARD.format(res.chunk)
        atomic_write(f, blob)
        self.chunks[res.chunk] = {
            "file": f.name, "sha256": sha256(blob), "seed": res.seed, "attempts": attempts,
            "successes": len(res.arm), "counts": res.counts, "seconds": round(res.seconds, 3)}
        self.write_manifest()

    def used_chunks(self, target: int | None = None) -> list[int]:
        """Chunks 0..K-1 (contiguous), K the smallest reaching ``target`` successes."""
        target = self.settings.get("target_successes") if target is None else target
        out, total, i = [], 0, 0
        while i in self.chunks:
            if target is not None and total >= target:
                break
            out.append(i)
            total += self.chunks[i]["successes"]
            i += 1
        return out

    def successes(self) -> int:
        return sum(self.chunks[i]["successes"] for i in self.used_chunks())

    def totals(self) -> dict[str, int]:
        tot: dict[str, int] = {}
        for i in self.used_chunks():
            for k, v in self.chunks[i]["counts"].items():
                tot[k] = tot.get(k, 0) + int(v)
        return tot

    def summary(self) -> dict[str, Any]:
        used = self.used_chunks()
        digest = hashlib.sha256("".join(self.chunks[i]["sha256"] for i in used).encode())
        return {"model": self.model, "chunks": len(used), "successes": self.successes(),
                "counts": self.totals(), "data_sha256": digest.hexdigest(),
                "seconds": round(sum(self.chunks[i]["seconds"] for i in used), 1),
                "settings": self.settings}

    def write_manifest(self) -> None:
        d = {"model": self.model, "settings": self.settings, "summary": self.summary(),
             "chunks": {str(i): self.chunks[i] for i in sorted(self.chunks)}}
        atomic_write(self.dir / MANIFEST, (json.dumps(d, indent=1) + "\n").encode())

    def load(self, target: int | None = None) -> dict[str, np.ndarray]:
        """The model's dataset: node arrays (node/<name>), arm, grasp, chunk, concatenated."""
        parts: dict[str, list[np.ndarray]] = {}
        for i in self.used_chunks(target):
            with np.load(self.dir / SHARD.format(i), allow_pickle=False) as z:
                m = len(z["arm"])
                for k in z.files:
                    if k != "meta":
                        parts.setdefault(k, []).append(z[k])
                parts.setdefault("chunk", []).append(np.full(m, i, dtype=np.int32))
        n = len(parts.get("chunk", []))
        # a chunk without successes stores (0, 0) node arrays: leave them out of the join
        return {k: np.concatenate([a for a in v if len(a)] or v[:1])
                for k, v in parts.items() if len(v) == n}
