"""Skill checkpoints: ``CKPT.safetensors`` (weights) next to ``CKPT.json`` (everything else).

A checkpoint is named by its path stem ``CKPT``; ``CKPT``, ``CKPT.json`` and
``CKPT.safetensors`` all name the same checkpoint. The JSON holds:

- ``format``, ``format_version``, ``gfc_version``
- ``signature``: the factor's name and nodes (name, dim, role, kind), in order
- ``network``: the named config and its keyword arguments
- ``preconditioning``: the fixed σ_data of the network (not a dataset statistic)
- ``normalization``: ``{"kind": "identity"}`` — the model sees the global normalised coordinates
- ``schedule``: the noise schedule it was trained with
- ``training``: the settings, steps done, wall time, final loss, the data file and its hash
- ``weights``: the weights file name, its byte size and its sha256 (the content hash)

The safetensors file holds the EMA weights and, in its own metadata, the signature again; the
hash therefore protects the signature too. Both files are written atomically (temporary file +
``os.replace``), weights first, so a reader sees either the old pair, the new pair, or a pair whose
hash disagrees (which :func:`read_checkpoint` refuses).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from gfc.errors import CheckpointError

FORMAT = "gfc.skill-checkpoint"
FORMAT_VERSION = 1
WEIGHTS_SUFFIX = ".safetensors"
META_SUFFIX = ".json"


def checkpoint_paths(path: str | Path) -> tuple[Path, Path]:
    """(weights, meta) file paths of the checkpoint named by ``path`` (stem or either file)."""
    p = Path(path)
    name = p.name
    for suffix in (WEIGHTS_SUFFIX, META_SUFFIX):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    stem = p.with_name(name)
    return stem.with_name(name + WEIGHTS_SUFFIX), stem.with_name(name + META_SUFFIX)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers never see a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())      # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_checkpoint(path: str | Path, tensors: Mapping[str, torch.Tensor],
                     meta: Mapping[str, Any]) -> tuple[Path, Path]:
    """Write the weights and the JSON; fills in ``format``, ``weights`` and the hash.

    ``meta`` must hold ``signature``. Returns (weights path, meta path).
    """
    weights_path, meta_path = checkpoint_paths(path)
    signature = meta["signature"]
    blob = st_save(
        {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()},
        # one metadata key: safetensors does not keep the order of several, and the bytes
        # (hence the hash) must be reproducible
        metadata={"gfc": json.dumps({"format": FORMAT, "signature": signature}, sort_keys=True)},
    )
    full = {"format": FORMAT, "format_version": FORMAT_VERSION, **meta}
    full["weights"] = {
        "file": weights_path.name,
        "bytes": len(blob),
        "sha256": sha256_bytes(blob),
        "tensors": "ema",
    }
    atomic_write_bytes(weights_path, blob)
    atomic_write_bytes(meta_path, (json.dumps(full, indent=2, sort_keys=False) + "\n").encode())
    return weights_path, meta_path


def read_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any], Path]:
    """Read and verify a checkpoint: (tensors, meta, meta path).

    Refuses, with a :class:`CheckpointError` naming the file and the problem: a missing JSON or
    weights file, a JSON that does not parse or is not a GFC checkpoint, a weights file whose
    sha256 differs from the JSON's, a weights file that does not parse, and a signature in the
    JSON that differs from the one stored inside the weights file.
    """
    weights_path, meta_path = checkpoint_paths(path)
    if not meta_path.is_file():
        hint = f" (its weights {weights_path} exist)" if weights_path.is_file() else ""
        raise CheckpointError(f"{meta_path}: checkpoint JSON is missing{hint}")
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{meta_path}: checkpoint JSON does not parse: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{meta_path}: not a GFC skill checkpoint (format != {FORMAT!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{meta_path}: checkpoint format version {meta.get('format_version')!r} is not "
            f"supported (this gfc reads version {FORMAT_VERSION})")
    for key in ("signature", "network", "preconditioning", "normalization", "schedule",
                "weights"):
        if key not in meta:
            raise CheckpointError(f"{meta_path}: checkpoint JSON has no {key!r} entry")
    weights = meta["weights"]
    if not isinstance(weights, dict) or not isinstance(weights.get("sha256"), str):
        raise CheckpointError(f"{meta_path}: checkpoint JSON has no weights hash")
    if weights.get("file") not in (None, weights_path.name):
        raise CheckpointError(
            f"{meta_path}: names weights file {weights.get('file')!r}, expected "
            f"{weights_path.name!r} (checkpoint files renamed separately?)")
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path}: checkpoint weights file is missing")
    blob = weights_path.read_bytes()
    digest = sha256_bytes(blob)
    if digest != weights["sha256"]:
        raise CheckpointError(
            f"{weights_path}: content hash mismatch (sha256 {digest[:16]}…, the JSON "
            f"{meta_path.name} records {weights['sha256'][:16]}…): the file is corrupt or "
            "does not belong to this JSON")
    try:
        tensors = st_load(blob)
        header_meta = _safetensors_metadata(blob)
    except (SafetensorError, ValueError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"{weights_path}: weights do not parse: {exc}") from None
    try:
        inner = json.loads(header_meta.get("gfc", "{}")).get("signature")
    except (json.JSONDecodeError, AttributeError):
        inner = None
    if inner != meta["signature"]:
        raise CheckpointError(
            f"{meta_path}: signature in the JSON differs from the one stored with the weights "
            f"in {weights_path.name} (edited JSON?)")
    return tensors, meta, meta_path


def _safetensors_metadata(blob: bytes) -> dict[str, str]:
    """The ``__metadata__`` of a safetensors header (8-byte little-endian length + JSON)."""
    n = int.from_bytes(blob[:8], "little")
    header = json.loads(blob[8 : 8 + n].decode("utf-8"))
    meta = header.get("__metadata__") or {}
    if not isinstance(meta, dict):
        raise ValueError("bad __metadata__")
    return meta
