"""The shipped skill library: it loads, matches the catalogue, every model samples."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gfc.cli import main
from gfc.data.library import LIBRARY_DIR, load_library
from gfc.data.models import model_by_name
from gfc.diffusion import sample_model


@pytest.fixture(scope="module")
def lib():
    return load_library()


def test_manifest_and_signatures(lib):
    assert lib.entries, "the shipped library is empty"
    for e in lib.entries:
        key = model_by_name(e.name)
        assert e.node_names == key.node_names
        assert e.node_dims == key.node_dims
        assert (e.skill, e.object, e.target) == (key.skill, key.obj, key.target)
        assert e.dataset_size >= 2 and len(e.data_sha256) > 0
        assert (LIBRARY_DIR / f"{e.checkpoint}.safetensors").is_file()
    # GFC-S (Table S1) checkpoints are 1.1 MB each in fp16; the library stays well under 40 MB
    assert lib.size_bytes() < 40e6


def test_every_model_loads_once_and_samples(lib):
    for e in lib.entries:
        m = lib.model(e.skill, e.object, e.target)
        assert m is lib.model(e.skill, e.object, e.target)  # cached: one object per model
        x = sample_model(m, 4, steps=8, seed=1).numpy()
        assert x.shape == (4, sum(e.node_dims)) and np.all(np.isfinite(x))


def test_unknown_model_is_a_clear_error(lib):
    from gfc.errors import GFCError

    with pytest.raises(GFCError, match="no model for pick"):
        lib.entry("pick", "anvil")


def test_gfc_skills_lists_the_library(capsys):
    assert main(["skills"]) == 0
    out = capsys.readouterr().out
    assert "pick_hammer" in out and "MB" in out
    assert main(["skills", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= {"pick_hammer", "move_hammer"}


def test_gfc_collect_unknown_skill_is_one_line(capsys):
    assert main(["collect", "juggle"]) == 2
    assert "unknown skill" in capsys.readouterr().err


@pytest.mark.parametrize("args", [
    ["eval-skills", "--sampler", "sde", "--final-steps", "5"],
    ["eval", "pour_cup", "--trials", "1", "--corrector-below", "0.3"],
    ["plan", "pour_cup", "--sampler", "mcmc", "--corrector-steps", "-1"],
])
def test_mcmc_settings_are_checked_before_anything_runs(args, tmp_path: Path, capsys):
    """The Langevin settings belong to the mcmc sampler (and are counts >= 0): a clear
    one-line error, and nothing written."""
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert ("mcmc sampler" in err) or (">= 0" in err), err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_eval_skills_writes_skills_json(tmp_path: Path):
    assert main(["eval-skills", "--trials", "2", "--models", "pick_cube", "move_cube",
                 "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "skills.json").read_text())
    rows = {r["model"]: r for r in rep["skills"]}
    assert set(rows) == {"pick_cube", "move_cube"}
    for r in rows.values():
        assert r["trials"] + r["setup_failed"] == 2
        assert r["successes"] + r["type1"] + r["type2"] + r["type3"] == r["trials"]
        assert {"skill", "object", "arm", "trials", "success"} <= set(r)


@pytest.mark.slow
def test_eval_skills_workers_and_resume(tmp_path: Path, monkeypatch):
    """Two worker processes write every model's row; run again with the same settings, the
    finished models are read back from skills.jsonl (past a cut line and a foreign one), not
    evaluated again; other settings (a new seed) evaluate afresh."""
    from gfc.data import evaluate

    args = ["eval-skills", "--trials", "1", "--models", "pick_cube", "push_cube",
            "--workers", "2", "--out", str(tmp_path)]
    assert main(args) == 0
    first = json.loads((tmp_path / "skills.json").read_text())
    assert [r["model"] for r in first["skills"]] == ["pick_cube", "push_cube"]
    assert len((tmp_path / "skills.jsonl").read_text().splitlines()) == 2

    with (tmp_path / "skills.jsonl").open("a") as fh:  # a cut line and a foreign one
        fh.write('[1, 2]\n{"settings": "x", "row"')

    calls: list[str] = []

    def counting(lib, entry, trials, seed, **kw):
        calls.append(entry.name)
        return evaluate.ModelResult(entry.name, entry.skill, entry.object, entry.target)

    monkeypatch.setattr(evaluate, "evaluate_model", counting)
    assert main(args[:-2] + ["--workers", "1", "--out", str(tmp_path)]) == 0
    assert calls == []  # resumed: both rows came from the log
    again = json.loads((tmp_path / "skills.json").read_text())
    assert again["skills"] == first["skills"]
    assert main([*args[:-4], "--workers", "1", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert calls == ["pick_cube", "push_cube"]
    # the rows appended after the cut line are whole lines, read back in their turn
    monkeypatch.setattr(evaluate, "evaluate_model", lambda *a, **k: pytest.fail("re-run"))
    assert main([*args[:-4], "--workers", "1", "--seed", "1", "--out", str(tmp_path)]) == 0


def test_eval_skills_rejects_zero_workers(tmp_path: Path, capsys):
    assert main(["eval-skills", "--trials", "1", "--workers", "0",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--workers" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
