"""The NEAT experiment scripts run end to end on tiny settings: the neat-python reference, the benchmark against
neat-python and the fitness-shaping seed study (its resume included)."""

import json

import pytest

from experiment_scripts import load

pytest.importorskip("neat")


def test_neat_reference_xor_neat_python_side(capsys, tmp_path):
    out = tmp_path / "xor.json"
    load("neat_reference").main(["xor", "--sides", "neat-python", "--seeds", "2", "--generations", "3",
                                 "--json", str(out)])
    rows = json.loads(out.read_text())
    assert [row["side"].split()[0] for row in rows] == ["neat-python"]
    assert len(rows[0]["generations"]) == 2 and len(rows[0]["species"]) == 2
    # Three generations cannot solve XOR to an error < 0.1 from a fresh population.
    assert rows[0]["solved"] == 0 and rows[0]["median"] is None
    assert "| neat-python 2" in capsys.readouterr().out


def test_neat_reference_rejects_unknown_sides():
    with pytest.raises(SystemExit):
        load("neat_reference").main(["xor", "--sides", "neat-pyhton"])


def test_bench_neat_times_both_sides_on_the_same_generations(capsys, tmp_path):
    out = tmp_path / "bench.json"
    load("bench_neat").main(["--pops", "8", "--neat-python-pops", "8", "--generations", "2", "--json", str(out)])
    ours, theirs = json.loads(out.read_text())
    assert ours["impl"] == "evojax_rl" and theirs["impl"].startswith("neat-python")
    assert [chunk["generations"] for chunk in ours["chunks"]] == ["1-2", "3-4"]
    assert theirs["chunks"][0]["generations"] == "1-2"
    for chunk in ours["chunks"] + theirs["chunks"]:
        # every genome runs at least one CartPole step per generation (8 genomes, 1 episode each)
        assert chunk["env_steps_per_generation"] >= 8 and chunk["seconds_per_generation"] > 0
    # ask + tell alone: a share of the whole generation, which also runs the episodes
    assert 0 < ours["solver_seconds_per_generation"] < 10
    table = capsys.readouterr().out
    ratio = theirs["chunks"][0]["seconds_per_generation"] / ours["chunks"][0]["seconds_per_generation"]
    assert f"| {ratio:.1f} |" in table
    assert f"| {ours['solver_seconds_per_generation']:.4g} |" in table


def test_bench_neat_swimmer_reads_its_config_and_has_no_neat_python_row(capsys):
    bench = load("bench_neat")
    with pytest.raises(SystemExit):
        bench.main(["--task", "swimmer", "--neat-python-pops", "150"])
    assert "--neat-python-pops: neat-python has no brax, so --task swimmer has no neat-python row" in \
        capsys.readouterr().err
    from evojax_rl.solvers.neat_config import from_neat_python_config
    config = from_neat_python_config(bench.SWIMMER_CONFIG)
    assert (config.num_inputs, config.num_outputs, config.pop_size) == (8, 2, 10000)
    assert bench.TASKS["swimmer"]["max_nodes"] >= config.num_inputs + config.num_outputs


def test_fitness_shaping_study_writes_cells_and_resumes(capsys, tmp_path):
    study = load("neat_fitness_shaping")
    args = ["--out", str(tmp_path), "--tasks", "cartpole", "--fitness", "return,standardized", "--episodes", "1",
            "--seeds", "2", "--generations", "2", "--pop-size", "8"]
    cells = study.main(args)
    assert [(c["task"], c["episodes"], c["fitness"]) for c in cells] == [
        ("cartpole", 1, "return"), ("cartpole", 1, "standardized")]
    for cell in cells:
        assert len(cell["curves"]) == 2 and len(cell["curves"][0]) == 2
        assert all(value >= 1 for curve in cell["curves"] for value in curve)   # a CartPole return is >= 1
    for name in ("table.md", "study.json", "curves.png"):
        assert (tmp_path / name).stat().st_size > 0
    capsys.readouterr()
    again = study.main(args)                     # every cell is on disk: nothing runs again
    assert again == cells
    assert capsys.readouterr().out.count("kept ") == 2
    with pytest.raises(SystemExit):
        study.main(["--out", str(tmp_path), "--fitness", "rteurn"])


def test_our_speciate_gives_neat_pythons_partition_on_its_populations(capsys):
    # Eight generations of neat-python on XOR reach several species (seed 3: 2 by generation 6).
    records = load("neat_speciate_check").main(["--seed", "3", "--generations", "8"])
    assert len(records) == 9                       # the initial speciation and one per generation
    assert all(same for *_, same in records), records
    assert [ours for _, _, ours, _ in records] == [theirs for _, theirs, _, _ in records]
    assert max(theirs for _, theirs, _, _ in records) >= 2, records
    assert "9 of 9 speciations gave the same partition" in capsys.readouterr().out


def test_drift_statistics_of_the_neat_python_side():
    means = load("neat_drift").main(["--side", "neat-python", "--seeds", "2", "--generations", "3"])
    assert means.shape == (3, 7)
    hidden, connections, enabled, distance, species, mean_fitness, best = means[0]
    # xor_neat.ini starts fully connected without hidden nodes: 2 connections, both enabled
    assert (hidden, connections, enabled) == (0.0, 2.0, 2.0)
    assert species >= 1 and 0 < distance and mean_fitness <= best <= 4
