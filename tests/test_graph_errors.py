"""Bad graph files get one clear message naming the file, the entry and the problem."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from gfc.cli import main
from gfc.errors import SpecError
from gfc.graph import load_graph


def good_graph() -> dict:
    return {
        "nodes": {"s0": {"dim": 2, "observed": [0.5, -0.2]}, "a0": {"dim": 1}, "s1": {"dim": 2},
                  "a1": {"dim": 1}, "s2": {"dim": 2}},
        "temporal": [
            {"name": "step0", "nodes": ["s0", "a0", "s1"],
             "model": {"kind": "gaussian", "mean": [0.5, -0.2, 0.0, 0.6, 0.1],
                       "cov": np.diag([0.1, 0.1, 0.2, 0.1, 0.1]).tolist()}},
            {"name": "step1", "nodes": ["s1", "a1", "s2"],
             "model": {"kind": "gaussian", "mean": [0.6, 0.1, 0.0, 0.8, 0.3],
                       "cov": np.diag([0.1, 0.1, 0.2, 0.1, 0.1]).tolist()}},
        ],
        "spatial": [{"kind": "quadratic", "name": "near", "nodes": ["s1", "s2"],
                     "offset": [0.1, 0.0], "weight": 50.0}],
    }


def write(tmp_path: Path, data: dict | str, name: str = "graph.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return p


def run_cli(path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    rc = main(["sample", str(path), "--out", str(tmp_path / "out.npz"), "--candidates", "4"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err  # one line
    return err


def test_good_graph_loads_and_finds_compensated_nodes(tmp_path: Path) -> None:
    g = load_graph(write(tmp_path, good_graph()))
    assert g.compensated_nodes() == ["s1"]
    assert [f.roles for f in g.temporal] == [("pre", "action", "effect")] * 2


def test_unknown_node(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = good_graph()
    data["temporal"][1]["nodes"] = ["s1", "a1", "s9"]
    p = write(tmp_path, data)
    err = run_cli(p, tmp_path, capsys)
    assert str(p) in err and "temporal[1] 'step1'" in err and "unknown node 's9'" in err


def test_unknown_node_in_spatial(tmp_path: Path) -> None:
    data = good_graph()
    data["spatial"][0]["nodes"] = ["s1", "zz"]
    with pytest.raises(SpecError, match=r"spatial\[0\] 'near': unknown node 'zz'"):
        load_graph(write(tmp_path, data))


def test_dimension_mismatch(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = good_graph()
    data["temporal"][0]["model"]["mean"] = [0.0, 0.0, 0.0, 0.0]
    p = write(tmp_path, data)
    err = run_cli(p, tmp_path, capsys)
    assert "temporal[0] 'step0'" in err and "cov must be 4x4" in err
    data = good_graph()
    data["temporal"][0]["model"]["mean"] = [0.0] * 4
    data["temporal"][0]["model"]["cov"] = np.eye(4).tolist()
    with pytest.raises(SpecError, match="mean has 4 entries but the nodes have 5 dims"):
        load_graph(write(tmp_path, data))


def test_spatial_dimension_mismatch(tmp_path: Path) -> None:
    data = good_graph()
    data["spatial"][0]["nodes"] = ["s1", "a1"]
    with pytest.raises(SpecError, match=r"spatial\[0\] 'near': dimension mismatch.*dims \[2, 1\]"):
        load_graph(write(tmp_path, data))


def test_observed_dimension_mismatch(tmp_path: Path) -> None:
    data = good_graph()
    data["nodes"]["s0"]["observed"] = [1.0]
    with pytest.raises(SpecError, match="nodes 's0': observed has 1 values but dim is 2"):
        load_graph(write(tmp_path, data))


def test_covariance_not_positive_definite(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                          ) -> None:
    text = """\
nodes:
  s0: {dim: 1, observed: [0.0]}
  a0: {dim: 1}
  s1: {dim: 1}
temporal:
  - name: step0
    nodes: [s0, a0, s1]
    model:
      kind: gaussian
      mean: [0, 0, 0]
      cov: [[1, 0, 0], [0, -0.5, 0], [0, 0, 1]]
"""
    p = write(tmp_path, text)
    err = run_cli(p, tmp_path, capsys)
    # file, line of the cov entry, the entry and the problem
    assert f"{p}:11: temporal[0] 'step0': cov is not positive definite" in err


def test_node_produced_by_two_factors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = good_graph()
    data["temporal"][1]["nodes"] = ["s1", "a1", "s1b"]
    data["nodes"]["s1b"] = {"dim": 2}
    data["temporal"].append({"name": "step2", "nodes": ["s0", "a2", "s1b"], "action": "a2",
                             "model": data["temporal"][0]["model"]})
    data["nodes"]["a2"] = {"dim": 1}
    p = write(tmp_path, data)
    err = run_cli(p, tmp_path, capsys)
    assert "node 's1b' is produced by two temporal factors ('step1' and 'step2')" in err
    assert "temporal 'step2'" in err


def test_temporal_cycle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = good_graph()
    # step0 now reads s2, which step1 produces from s1, which step0 produces.
    data["temporal"][0]["nodes"] = ["s2", "a0", "s1"]
    data["temporal"][0]["action"] = "a0"
    p = write(tmp_path, data)
    err = run_cli(p, tmp_path, capsys)
    assert "temporal factors form a cycle: step0 -> step1 -> step0" in err


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "nope.yaml"
    err = run_cli(p, tmp_path, capsys)
    assert str(p) in err and "file not found" in err


def test_unparsable_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write(tmp_path, "nodes:\n  s0: {dim: 2\ntemporal: [\n")
    err = run_cli(p, tmp_path, capsys)
    assert str(p) in err and "not valid YAML" in err


def test_unknown_key_and_kind(tmp_path: Path) -> None:
    data = good_graph()
    data["temporal"][0]["model"]["kind"] = "banana"
    with pytest.raises(SpecError, match=r"temporal\[0\]\.model"):
        load_graph(write(tmp_path, data))
    data = good_graph()
    data["spatial"][0]["wieght"] = 3.0
    with pytest.raises(SpecError, match=r"spatial\[0\]\.wieght: Extra inputs are not permitted"):
        load_graph(write(tmp_path, data))


def test_free_node_without_temporal_factor(tmp_path: Path) -> None:
    data = good_graph()
    data["nodes"]["loose"] = {"dim": 2}
    with pytest.raises(SpecError, match="node 'loose' is sampled but no temporal factor covers it"):
        load_graph(write(tmp_path, data))


def test_existing_output_survives_a_bad_input(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out.npz"
    assert main(["sample", str(write(tmp_path, good_graph())), "--out", str(out),
                 "--candidates", "3", "--sampler", "ode"]) == 0
    before = out.read_bytes()
    data = good_graph()
    data["temporal"][1]["nodes"] = ["s1", "a1", "s9"]
    run_cli(write(tmp_path, data, "bad.yaml"), tmp_path, capsys)
    assert out.read_bytes() == before
