"""Bad input to `evojax-rl train`, `eval`, `render`, `report` and `--resume` stops with one line naming the key,
the flag or the file, before anything compiles or is written; and what the commands print agrees with the run."""

from __future__ import annotations

import json
import os
import shutil

import pytest

from evojax_rl import config, rundir, runner
from evojax_rl.cli import main

# Every run of the module: the same programs, compiled once (tests/conftest.py's persistent cache). Episodes of at
# most 20 steps keep the sweep's replay GIF short (matplotlib draws every frame).
TINY = ["--task", "cartpole", "--solver", "openai_es", "--pop-size", "8", "--hidden", "4", "--generations", "2",
        "--eval-every", "2", "--eval-episodes", "2", "--episode-length", "20"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A finished 2-seed sweep of 2 generations (its seed_<k>/ directories are runs of their own)."""
    run_dir = str(tmp_path_factory.mktemp("sweep") / "sw")
    assert main(["train", *TINY, "--seeds", "3-4", "--out", run_dir]) == 0
    return run_dir


@pytest.mark.parametrize("config, message", [
    ({"normalize_obs": "no"}, r"normalize_obs must be true or false \(or absent for the solver's choice, else "
                              r"true\), got 'no'"),
    ({"task": "cartpole", "backend": "foo"}, r"backend must be one of \('mjx', .*got 'foo'"),
    ({"seed": "a"}, "seed must be an int >= 0, got 'a'"),
    ({"seed": 1.5}, "seed must be an int >= 0, got 1.5"),
    ({"seed": True}, "seed must be an int >= 0, got True"),
    ({"task": [1]}, r"task must be a task name \(evojax-rl list names them\), got \[1\]"),
    ({"seed": 5, "seeds": [0, 1]}, r"seed 5 and seeds \[0, 1\] exclude each other"),
    ({"discount": 0.5}, "discount applies to fitness 'discounted' only, got fitness 'return' with discount 0.5"),
    ({"task": "cartpole", "policy": "constant"}, "policy 'constant' ignores the observation .* it is for function:"),
    ({"task": "function:sphere", "policy": "constant", "hidden": [4]}, "policy 'constant' has no hidden layers"),
])
def test_config_values_are_checked(config, message):
    with pytest.raises(ValueError, match=message):
        runner.resolve(config)


def test_function_tasks_default_to_the_constant_policy():
    """A benchmark function's action is the point: the constant policy searches it unbounded (an MLP's tanh head
    would confine it to [-1, 1], outside which Rosenbrock's optimum at 1 sits on the edge)."""
    config = runner.resolve({"task": "function:rosenbrock"})
    assert config["policy"] == "constant" and config["hidden"] == []
    task, policy, _ = runner.build(config)
    assert policy.name == "constant" and task.action_size == 10
    assert runner.resolve({"task": "function:rosenbrock", "policy": "mlp"})["policy"] == "mlp"   # asked for
    assert runner.resolve({"task": "function:rosenbrock", "hidden": [8]})["policy"] == "mlp"     # an MLP sized


def test_errors_name_the_flag_for_flags_and_the_key_for_config_files(tmp_path):
    cases = [
        (["--pop-size", "1"], "error: --pop-size must be an int >= 2, got 1$"),
        (["--eval-every", "0"], "error: --eval-every must be an int >= 1, got 0"),
        (["--hidden", "0"], r"error: --hidden must be a list of positive ints, got \[0\]"),
        (["--policy", "linear", "--hidden", "16"],
         r"error: policy 'linear' has no hidden layers, got hidden \[16\]; drop --hidden$"),
        (["--fitness", "disc"], "error: --fitness must be one of"),
        (["--discount", "0.5"], "error: --discount applies to fitness 'discounted' only, .* drop --discount or "
                                "choose fitness 'discounted'"),
    ]
    for flags, message in cases:
        with pytest.raises(SystemExit, match=message):
            main(["train", "--task", "cartpole", *flags])
    config = tmp_path / "c.toml"
    config.write_text('task = "cartpole"\npop_size = "8"\n')
    with pytest.raises(SystemExit, match=r"error: pop_size must be an int >= 2, got '8'$"):
        main(["train", "--config", str(config)])
    config.write_text('task = "cartpole"\nhidden = [64, 64]\n')
    with pytest.raises(SystemExit, match=r"error: policy 'linear' has no hidden layers, got hidden \[64, 64\]; drop "
                                         r"hidden or set hidden = \[\] \(or give --hidden ''\)$"):
        main(["train", "--config", str(config), "--policy", "linear"])
    config.write_text('task = "cartpole"\ngenerations = 1.5\n')
    with pytest.raises(SystemExit, match=r"error: generations must be an int >= 1, got 1.5$"):
        main(["train", "--config", str(config)])


def test_seed_and_seeds_flags_exclude_each_other():
    with pytest.raises(SystemExit, match="error: --seed 5 and --seeds 3-4 exclude each other"):
        main(["train", *TINY, "--seeds", "3-4", "--seed", "5"])
    assert runner.format_seeds([3, 4]) == "3-4"
    assert runner.format_seeds([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"
    assert runner.parse_seeds(runner.format_seeds([0, 1, 2, 5, 7, 8])) == [0, 1, 2, 5, 7, 8]


def test_block_size_that_does_not_fit_stops_before_the_run_directory(tmp_path):
    run_dir = str(tmp_path / "bs")
    with pytest.raises(SystemExit, match=r"error: --block-size 3 must divide the batch of 8 episodes \(pop_size 8 x "
                                         r"episodes_per_candidate 1\)"):
        main(["train", *TINY, "--block-size", "3", "--out", run_dir])
    assert not os.path.exists(run_dir)


def test_out_must_be_a_directory_without_a_run(tmp_path, sweep):
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(SystemExit, match="error: --out .*afile: a file of that name exists; give a directory"):
        main(["train", *TINY, "--out", str(afile)])
    with pytest.raises(SystemExit, match="error: .*sw already holds a run; resume it with --resume .*sw or choose"):
        main(["train", *TINY, "--out", sweep])


def test_broken_run_directories_are_named_not_tracebacks(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    not_json = tmp_path / "not_json"
    not_json.mkdir()
    (not_json / "config.json").write_text("{oops")
    no_table = tmp_path / "no_table"
    no_table.mkdir()
    (no_table / "config.json").write_text('{"x": 1}')
    expected = {empty: "no config.json; is it a run directory written by evojax-rl train --out",
                not_json: r"not_json/config.json: not a readable JSON file \(",
                no_table: r'no_table/config.json: no "config" table'}
    for run_dir, message in expected.items():
        for command in (["train", "--resume", str(run_dir)], ["eval", str(run_dir)], ["render", str(run_dir)]):
            with pytest.raises(SystemExit, match=message):
                main(command)
    assert sorted(os.listdir(empty)) == []      # nothing written by the refused commands


def test_a_metrics_file_cut_mid_line_resumes_and_reports(tmp_path, sweep):
    """A process killed while appending a chunk's lines leaves a last line cut short: it lies after the last
    checkpoint, so read_metrics leaves it out (resume recomputes it); a broken line before the last is named."""
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"generation": 0, "x": 1}\n{"generation": 1, "x"')
    assert rundir.read_metrics(str(path)) == [{"generation": 0, "x": 1}]
    path.write_text('{"generation": 0, "x"\n{"generation": 1, "x": 2}\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl, line 1: not a JSON line"):
        rundir.read_metrics(str(path))
    run_dir = str(tmp_path / "run")
    shutil.copytree(os.path.join(sweep, "seed_3"), run_dir)
    with open(os.path.join(run_dir, "metrics.jsonl"), "a") as file:
        file.write('{"generation": 2, "max_ret')
    out = str(tmp_path / "report")
    assert main(["report", run_dir, "--out", out]) == 0
    assert "| cartpole | jax | openai_es | 1 |" in open(os.path.join(out, "report.md")).read()


def test_one_seed_of_a_sweep_points_to_the_sweep(sweep, capsys):
    seed_dir = os.path.join(sweep, "seed_3")
    for command in (["eval", seed_dir], ["render", seed_dir]):
        with pytest.raises(SystemExit, match=f"seed_3 is seed 3 of the sweep {sweep}, whose checkpoint holds every "
                                             f"seed: run the command on {sweep}"):
            main(command)
    with pytest.raises(SystemExit, match=f"seed_3 is seed 3 of the sweep {sweep}, .* --resume {sweep}$"):
        main(["train", "--resume", seed_dir, "--generations", "4"])
    with pytest.raises(SystemExit, match=r"sw is not a run directory: .*; it holds a sweep's seeds: report .*seed_\*"):
        main(["report", sweep, "--out", os.path.join(sweep, "x")])
    capsys.readouterr()
    assert main(["render", sweep]) == 0
    assert "(seed 3, the first of the sweep's 2): replayed one episode" in capsys.readouterr().out


def test_sweep_header_names_its_seeds(capsys, monkeypatch):
    # The header comes before the run (the sweep fixture's run is the one the other tests read).
    monkeypatch.setattr(runner, "train", lambda *args, **kwargs: None)
    assert main(["train", *TINY, "--seeds", "0,2"]) == 0
    assert "evojax_rl train: cartpole, openai_es pop 8, MLP (4,), 2 generations, seeds 0,2, on cpu" in \
        capsys.readouterr().out


def test_report_refuses_rows_that_are_not_distinct_seeds_of_one_config(tmp_path, sweep):
    one, other = os.path.join(sweep, "seed_3"), os.path.join(sweep, "seed_4")
    out = str(tmp_path / "rep")
    with pytest.raises(SystemExit, match=r"the runs of cartpole \(jax\), openai_es: .*seed_3 is given 2 times"):
        main(["report", one, one, "--out", out])
    copy = str(tmp_path / "copy")
    shutil.copytree(one, copy)
    with pytest.raises(SystemExit, match=r"seed 3 appears in more than one run"):
        main(["report", one, copy, "--out", out])
    record = json.load(open(os.path.join(copy, "config.json")))
    record["config"].update(seed=9, sigma=0.3)
    json.dump(record, open(os.path.join(copy, "config.json"), "w"))
    with pytest.raises(SystemExit, match=r"seed_3 and .*copy differ in sigma; a row averages seeds of one"):
        main(["report", one, copy, "--out", out])
    assert main(["report", one, other, "--out", out]) == 0
    assert "| cartpole | jax | openai_es | 2 |" in open(os.path.join(out, "report.md")).read()


def test_list_policies_are_the_ones_train_takes(capsys):
    from evojax_rl import policies

    assert set(config.POLICIES) == set(policies.NAMES) | set(policies.SIZED)
    assert main(["list"]) == 0
    assert "policies: " + ", ".join(policies.NAMES) in capsys.readouterr().out


def test_functions_marks_values_below_the_known_minimum(capsys):
    """Schwefel is unbounded below outside its box: a solver that leaves it finds "gaps" below 0, which the
    table marks instead of passing them off as distances to the optimum."""
    assert main(["functions", "--solvers", "snes", "--functions", "schwefel,sphere", "--generations", "300"]) == 0
    out = capsys.readouterr().out
    schwefel = next(line for line in out.splitlines() if line.startswith("| snes | schwefel |"))
    sphere = next(line for line in out.splitlines() if line.startswith("| snes | sphere |"))
    assert "†" in schwefel and "†" not in sphere
    assert "† below schwefel's known minimum: the solver left its box [-500, 500]" in out


def test_evolve_refuses_seed_beside_seeds():
    from evojax_rl import evolve, policies, solvers, tasks

    with pytest.raises(ValueError, match=r"seed=3 and seeds=\[0, 1\] exclude each other"):
        evolve(tasks.make("cartpole"), policies.mlp((4,)), solvers.openai_es(8), generations=1, seed=3, seeds=[0, 1])
