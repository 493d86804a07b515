"""experiments/bench_mnist.py: both sides time the same fitness, without compiling inside a timed call."""

from __future__ import annotations

import pytest
from experiment_scripts import load

bench_mnist = load("bench_mnist")


def test_unknown_solvers_and_too_few_repeats_are_refused(capsys):
    with pytest.raises(SystemExit):
        bench_mnist.main(["--solvers", "openai_es,adam,nes"])
    assert "--solvers: unknown adam, nes; choose from simple_ga, cma_es, sep_cma_es" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench_mnist.main(["--repeats", "2"])
    assert "--repeats must be >= 3, got 2" in capsys.readouterr().err


def test_a_tiny_bench_times_ours_and_evosax_on_one_objective(tmp_path):
    pytest.importorskip("evosax", reason="the peer side needs evosax (pip install '.[bench]'); not in the test extra")
    result = bench_mnist.main(["--solvers", "openai_es,sep_cma_es", "--pop-size", "8", "--batch-size", "8",
                               "--hidden", "4", "--generations", "2", "--json", str(tmp_path / "b.json")])
    assert result["header"]["parameters"] == 64 * 4 + 4 + 4 * 10 + 10
    for row in result["rows"].values():
        assert {label: len(values) for label, values in row["seconds"].items()} == {"ours": 3, "evosax": 3}
        assert row["evosax_over_ours"] > 0
    import json
    written = json.loads((tmp_path / "b.json").read_text())      # rewritten after every row, atomically
    assert list(written["rows"]) == ["openai_es", "sep_cma_es"] and not (tmp_path / "b.json.tmp").exists()
