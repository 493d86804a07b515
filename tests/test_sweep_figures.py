"""A sweep's figures agree: its final line, summary.json, `eval` and `report` are all across seeds (the mean over
seeds of each seed's figure ± the std across seeds, per-seed values listed); and the `--resume`/sweep paths the
CLI suggests work from the current directory."""

from __future__ import annotations

import contextlib
import io
import json
import os

import numpy as np
import pytest

from evojax_rl import across_seeds, rundir
from evojax_rl.cli import main

SEEDS = [0, 1, 2]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A 3-seed CartPole sweep started as ``--out sweep`` from its parent directory: ``(parent, output)``."""
    base = os.path.realpath(tmp_path_factory.mktemp("figures"))
    before, out = os.getcwd(), io.StringIO()
    os.chdir(base)
    try:
        with contextlib.redirect_stdout(out):
            assert main(["train", "--task", "cartpole", "--solver", "openai_es", "--pop-size", "8", "--hidden", "4",
                         "--generations", "4", "--eval-every", "2", "--eval-episodes", "4", "--seeds", "0-2",
                         "--out", "sweep"]) == 0
    finally:
        os.chdir(before)
    return base, out.getvalue()


def final_evaluations(base: str) -> list[float]:
    """Each seed's last evaluation, read from its own metrics.jsonl."""
    values = []
    for seed in SEEDS:
        lines = rundir.read_metrics(os.path.join(base, "sweep", f"seed_{seed}", "metrics.jsonl"))
        values.append([line["eval_mean"] for line in lines if "eval_mean" in line][-1])
    return values


def test_final_line_summary_report_and_eval_are_across_seeds(sweep, monkeypatch, capsys):
    base, out = sweep
    values = final_evaluations(base)
    assert len(set(values)) > 1, values   # seeds that differ: a std across them is not the episodes' std
    figure = across_seeds.summarize(values, SEEDS)
    (final,) = [line for line in out.splitlines() if line.startswith("evaluation: ")]
    assert final.startswith(f"evaluation: mean return {across_seeds.describe(figure)}, each seed's mean over 4 fresh "
                            "episodes after 4 generations; ")
    assert final.endswith("; run directory sweep, evaluate with: evojax-rl eval sweep (or report: evojax-rl report "
                          "sweep/seed_* --out REPORT_DIR)")
    with open(os.path.join(base, "sweep", "summary.json")) as file:
        summary = json.load(file)
    assert summary["mean_over_seeds"] == pytest.approx(np.mean(values))
    assert summary["std_over_seeds"] == pytest.approx(np.std(values))
    assert summary["definition"] == across_seeds.DEFINITION

    monkeypatch.chdir(base)
    pytest.importorskip("matplotlib")
    assert main(["report", *(f"sweep/seed_{seed}" for seed in SEEDS), "--out", "report"]) == 0
    with open(os.path.join(base, "report", "report.md")) as file:
        text = file.read()
    header, _, row = [line for line in text.splitlines() if line.startswith("|")]
    assert "final evaluation (mean ± std across seeds; per seed)" in header
    assert [cell.strip() for cell in row.split("|")[1:-1]][4] == across_seeds.describe(figure, interval=True)

    capsys.readouterr()
    assert main(["eval", "sweep", "--episodes", "3"]) == 0
    with open(os.path.join(base, "sweep", "eval.json")) as file:
        scored = json.load(file)
    per_seed = [scored["per_seed_mean"][str(seed)] for seed in SEEDS]
    assert scored["std_across"] == "seeds" and scored["definition"] == across_seeds.DEFINITION
    assert scored["mean"] == pytest.approx(np.mean(per_seed)) and scored["std"] == pytest.approx(np.std(per_seed))
    assert capsys.readouterr().out == (
        f"sweep: center after generation 4: mean return {across_seeds.describe(across_seeds.summarize(per_seed))}, "
        "each seed's mean over 3 fresh episodes (eval.json)\n")


def test_shown_path_is_relative_under_the_working_directory_else_absolute(tmp_path, monkeypatch):
    base = os.path.realpath(tmp_path)
    os.makedirs(os.path.join(base, "here", "runs"))
    monkeypatch.chdir(os.path.join(base, "here"))
    assert rundir.shown_path(os.path.join(base, "here", "runs", "sweep")) == os.path.join("runs", "sweep")
    assert rundir.shown_path("runs/sweep/") == os.path.join("runs", "sweep")
    assert rundir.shown_path(os.path.join(base, "here")) == "."
    assert rundir.shown_path("../there/sweep") == os.path.join(base, "there", "sweep")
    assert rundir.shown_path(os.path.join(base, "here..", "sweep")) == os.path.join(base, "here..", "sweep")


def test_sweep_advice_names_a_path_that_works_from_here(sweep, monkeypatch):
    """Each seed's config.json records the sweep as given when it started ("sweep", from its parent); from
    another directory the advice must still name the sweep, not that relative path."""
    base, _ = sweep
    whole = os.path.join(base, "sweep")
    monkeypatch.chdir(base)
    with pytest.raises(SystemExit) as stopped:
        main(["eval", "sweep/seed_1"])
    assert str(stopped.value) == ("evojax-rl: error: sweep/seed_1 is seed 1 of the sweep sweep, whose checkpoint holds "
                                  "every seed: run the command on sweep (eval scores each seed; render replays its "
                                  "first)")
    os.makedirs(os.path.join(base, "elsewhere"), exist_ok=True)
    monkeypatch.chdir(os.path.join(base, "elsewhere"))
    with pytest.raises(SystemExit) as stopped:
        main(["eval", "../sweep/seed_1"])
    assert str(stopped.value) == (f"evojax-rl: error: ../sweep/seed_1 is seed 1 of the sweep {whole}, whose checkpoint "
                                  f"holds every seed: run the command on {whole} (eval scores each seed; render "
                                  "replays its first)")
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--resume", "../sweep/seed_1"])
    assert str(stopped.value) == (f"evojax-rl: error: ../sweep/seed_1 is seed 1 of the sweep {whole}, whose checkpoint "
                                  f"holds every seed: resume the sweep, --resume {whole}")
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--resume", "../sweep"])
    assert str(stopped.value) == (f"evojax-rl: error: ../sweep already has 4 generations, all of its config's 4; "
                                  f"extend it with a larger total: evojax-rl train --resume {whole} --generations N "
                                  "(N > 4; in Python, train(None, run_dir, resume=True, generations=N))")
