"""experiments/biped.py (the biped study of issue #25): cells run, resume and make the table; arguments are checked.

The runs are tiny (LunarLander-v3, pop 4, 2 generations, 50-step episodes, one worker in this process) and need
the ``box2d`` extra; without it they skip naming the extra. Argument checks need neither Gymnasium nor Box2D.
"""

from __future__ import annotations

import json
import os

import pytest

from tests import experiment_scripts

TINY = ["--env", "LunarLander-v3", "--seeds", "1", "--generations", "2", "--pop-size", "4",
        "--episode-length", "50", "--eval-episodes", "2", "--workers", "1"]


def _needs_box2d():
    pytest.importorskip("gymnasium")
    pytest.importorskip("Box2D", reason='the biped study needs the box2d extra: pip install ".[box2d]"')


def test_cells_run_resume_and_write_the_table(tmp_path, capsys):
    _needs_box2d()
    biped = experiment_scripts.load("biped")
    out = str(tmp_path / "study")
    cells = biped.main([*TINY, "--solvers", "simple_ga,openai_es", "--out", out])
    assert [(cell["solver"], cell["seed"]) for cell in cells] == [("simple_ga", 0), ("openai_es", 0)]
    for cell in cells:
        curve = cell["curve"]
        assert len(curve["max_return"]) == len(curve["wall_s"]) == 2
        assert 0 < curve["env_steps"][0] <= curve["env_steps"][1] == cell["env_steps"] <= 2 * 4 * 50
        assert curve["wall_s"][0] <= curve["wall_s"][1]
        assert set(cell["final"]) == {"mean", "std"} and "training_fitness" in cell["best"]
    table = open(os.path.join(out, "table.md")).read()
    assert "| simple_ga | 1 |" in table and "| openai_es | 1 |" in table
    assert "| td3 | 0 | not a row: TD3 takes continuous actions and LunarLander-v3's are discrete |" in table
    assert len(json.load(open(os.path.join(out, "study.json")))["cells"]) == 2
    written = {name: open(os.path.join(out, "cells", name)).read() for name in os.listdir(os.path.join(out, "cells"))}
    assert sorted(written) == ["openai_es_seed0.json", "simple_ga_seed0.json"]
    capsys.readouterr()

    # Run again: both cells are kept as they are, nothing trains.
    again = biped.main([*TINY, "--solvers", "simple_ga,openai_es", "--out", out])
    assert capsys.readouterr().out.count("kept ") == 2
    assert again == cells
    assert {name: open(os.path.join(out, "cells", name)).read() for name in written} == written


def test_learnable_legs_cells_record_the_learnt_body_beside_the_fixed_ones(tmp_path, capsys):
    _needs_box2d()
    biped = experiment_scripts.load("biped")
    out = str(tmp_path / "design")
    walker = [*TINY, "--solvers", "pepg"]
    walker[walker.index("--env") + 1] = "BipedalWalker-v3"
    walker[walker.index("--episode-length") + 1] = "30"
    cells = biped.main([*walker, "--bodies", "fixed,legs", "--out", out])
    assert [(cell["solver"], cell["body"]) for cell in cells] == [("pepg", "fixed"), ("pepg", "legs")]
    assert cells[0]["learnt_body"] is None
    learnt = cells[1]["learnt_body"]
    assert list(learnt) == ["length:left_thigh", "width:left_thigh", "length:left_shin", "width:left_shin",
                            "length:right_thigh", "width:right_thigh", "length:right_shin", "width:right_shin"]
    assert all(0.25 <= value <= 1.75 for value in learnt.values()) and len(set(learnt.values())) > 1
    assert sorted(os.listdir(os.path.join(out, "cells"))) == ["pepg_legs_seed0.json", "pepg_seed0.json"]
    table = open(os.path.join(out, "table.md")).read()
    assert "| pepg | 1 |" in table and "| pepg + legs | 1 |" in table
    assert "| pepg + legs | 0 | " + " | ".join(f"{value:.2f}" for value in learnt.values()) + " |" in table
    capsys.readouterr()
    with pytest.raises(SystemExit):
        biped.parse([*TINY, "--bodies", "legs", "--out", out])      # LunarLander has no legs to learn
    assert "--bodies legs: learnable legs are BipedalWalker's" in capsys.readouterr().err


def test_a_cell_of_another_budget_runs_again(tmp_path, capsys):
    _needs_box2d()
    biped = experiment_scripts.load("biped")
    out = str(tmp_path / "study")
    first = biped.main([*TINY, "--solvers", "pepg", "--out", out])
    capsys.readouterr()
    changed = [*TINY, "--solvers", "pepg", "--out", out]
    changed[changed.index("--eval-episodes") + 1] = "3"
    second = biped.main(changed)
    assert "kept" not in capsys.readouterr().out
    assert second[0]["budget"]["eval_episodes"] == 3 != first[0]["budget"]["eval_episodes"]


def test_the_table_marks_missing_rows_and_shows_the_source():
    biped = experiment_scripts.load("biped")
    cell = {"solver": "cma_es", "seed": 0, "budget": {"eval_episodes": 100}, "final": {"mean": 10.0, "std": 1.0},
            "best": {"mean": 20.0, "std": 2.0}, "env_steps": 1000, "wall_s": 5.0}
    text = biped.table("BipedalWalker-v3", [cell, {**cell, "seed": 1, "final": {"mean": 30.0, "std": 0.0}}],
                       ["simple_ga", "cma_es"], "python experiments/biped_td3.py --steps 1000")
    assert "| cma_es | 2 | 20.0 ± 10.0 | 20.0 ± 0.0 | 259 / 244 | 1,000 | 5 |" in text
    assert "| simple_ga | 0 | not run | | 163 / 245 |" in text
    assert "| td3 | 0 | not measured: run `python experiments/biped_td3.py --steps 1000` | | 270 |" in text
    assert "100 fresh episodes" in text


def test_generations_to_solve_is_the_first_check_at_the_threshold_and_the_table_counts_the_seeds():
    biped = experiment_scripts.load("biped")
    checks = [{"generation": 25, "mean": 120.0}, {"generation": 50, "mean": 300.0}, {"generation": 75, "mean": 290.0}]
    assert biped.generations_to_solve(checks, 300.0) == 50
    assert biped.generations_to_solve(checks, 300.5) is None
    cell = {"solver": "cma_es", "seed": 0, "budget": {"eval_episodes": 100}, "final": {"mean": 10.0, "std": 1.0},
            "best": {"mean": 20.0, "std": 2.0}, "env_steps": 1000, "wall_s": 5.0, "generations_to_solve": 1400}
    cells = [cell, {**cell, "seed": 1, "generations_to_solve": 1300}, {**cell, "seed": 2, "generations_to_solve": None}]
    text = biped.table("BipedalWalker-v3", cells, ["simple_ga", "cma_es"], None)
    assert "generations to solve (300 over the checks' episodes): seeds solved, median |" in text.splitlines()[0]
    assert "| cma_es | 3 | 10.0 ± 0.0 | 20.0 ± 0.0 | 259 / 244 | 1,000 | 5 | 2 of 3, median 1350 |" in text
    assert "| simple_ga | 0 | not run | | 163 / 245 | | | |" in text
    # Without the checks the table keeps its columns.
    unchecked = {key: value for key, value in cell.items() if key != "generations_to_solve"}
    assert "generations to solve" not in biped.table("BipedalWalker-v3", [unchecked], ["cma_es"], None)


def test_solve_checks_score_the_centre_every_n_generations_and_enter_the_budget(tmp_path, capsys):
    _needs_box2d()
    biped = experiment_scripts.load("biped")
    out = str(tmp_path / "solve")
    argv = [*TINY, "--solvers", "pepg", "--solve-every", "1", "--solve-episodes", "2", "--out", out]
    (cell,) = biped.main(argv)
    assert [check["generation"] for check in cell["solve_checks"]] == [1, 2]
    # 50-step LunarLander episodes cannot land, let alone reach 200.
    assert all(check["mean"] < 200 for check in cell["solve_checks"]) and cell["generations_to_solve"] is None
    assert cell["budget"]["solve_every"] == 1 and cell["budget"]["solve_episodes"] == 2
    assert "seeds solved, median |" in open(os.path.join(out, "table.md")).read()
    capsys.readouterr()
    biped.main([*TINY, "--solvers", "pepg", "--out", out])       # without the checks: another budget
    assert "kept" not in capsys.readouterr().out


@pytest.mark.parametrize("argv, names", [
    (["--env", "Walker-v9"], ["--env", "BipedalWalker-v3", "LunarLander-v3"]),
    (["--solve-every", "-1"], ["--solve-every", ">= 0"]),
    (["--solve-episodes", "0"], ["--solve-episodes", ">= 1"]),
    (["--solvers", "simple_ga,td4"], ["--solvers", "td4", "neat", "pepg"]),
    (["--seeds", "0"], ["--seeds", ">= 1"]),
    (["--pop-size", "2"], ["--pop-size", ">= 4"]),
    (["--pop-size", "5", "--solvers", "openai_es"], ["--pop-size", "even"]),
    (["--episode-length", "0"], ["--episode-length"]),
    (["--eval-episodes", "0"], ["--eval-episodes"]),
    (["--workers", "0"], ["--workers"]),
    (["--hidden", "0"], ["--hidden"]),
    (["--bodies", "fixed,wings"], ["--bodies", "wings", "fixed, legs"]),
    (["--bodies", "legs", "--solvers", "neat"], ["--bodies legs", "NEAT's genomes have no room for a body"]),
])
def test_bad_arguments_name_the_argument_and_the_allowed_values(argv, names, capsys, tmp_path):
    biped = experiment_scripts.load("biped")
    with pytest.raises(SystemExit):
        biped.parse([*argv, "--out", str(tmp_path)])
    error = capsys.readouterr().err
    for name in names:
        assert name in error


@pytest.mark.parametrize("argv, names", [
    (["--env", "Walker-v9"], ["--env", "BipedalWalker-v3"]),
    (["--library", "rllib"], ["--library", "sbx", "sb3"]),
    (["--steps", "0"], ["--steps"]),
])
def test_bad_td3_arguments_name_the_argument(argv, names, capsys, tmp_path):
    td3 = experiment_scripts.load("biped_td3")      # parsing imports neither torch nor the RL libraries
    with pytest.raises(SystemExit):
        td3.parse([*({"--steps": []}.get(argv[0], ["--steps", "10"])), *argv, "--out", str(tmp_path)])
    error = capsys.readouterr().err
    for name in names:
        assert name in error


@pytest.mark.slow
@pytest.mark.parametrize("env", ["LunarLander-v3", "BipedalWalker-v3"])
def test_neat_cells_run_on_both_action_kinds(env, tmp_path):
    _needs_box2d()
    biped = experiment_scripts.load("biped")
    argv = [*TINY, "--solvers", "neat", "--out", str(tmp_path)]
    argv[argv.index("--env") + 1] = env
    (cell,) = biped.main(argv)
    assert cell["solver"] == "neat" and len(cell["curve"]["max_return"]) == 2
    assert cell["final"]["mean"] == cell["final"]["mean"]     # not NaN
