"""A run directory: files written, a real SIGINT stops after a checkpoint, and resume is bitwise identical."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from fake_clock import OneSecondPerReading

from evojax_rl import config as config_lib
from evojax_rl import cpu, rundir, runner
from run_metrics import metrics

# One small config for every run of this module, so that its programs compile once and every later run of it
# reads them from the persistent compilation cache (tests/conftest.py); only the generation count, the seeds and
# what a test is about (fitness keys, live reports) change.
RUN = {"task": "cartpole", "solver": "openai_es", "pop_size": 8, "hidden": [4], "eval_every": 2, "eval_episodes": 2}

# The same config on the command line, with fitness reward_to_go (test_the_fitness_keys_reach_the_solver reads
# the run). --cpu-devices auto: on a machine with several cores the run (and the resume below) is sharded over
# them. Many short chunks, so that the SIGINT below arrives while the run goes on.
GENERATIONS = 40
ARGS = ["--task", "cartpole", "--solver", "openai_es", "--pop-size", "8", "--hidden", "4", "--generations",
        str(GENERATIONS), "--eval-every", "2", "--eval-episodes", "2", "--seed", "3", "--fitness", "reward_to_go",
        "--cpu-devices", "auto"]


def cli(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "evojax_rl", "train", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kwargs)


# The command line's uninterrupted run and then the run that a SIGINT stops, by its main() one after the other in
# one fresh process (one process start and its imports, ~3 s, fewer); the resume gets a fresh process of its own.
TWO_RUNS = """
import sys
from evojax_rl.cli import main
whole, part, *args = sys.argv[1:]
assert main(["train", *args, "--out", whole]) == 0
print("@@@ the run to interrupt", flush=True)
sys.exit(main(["train", *args, "--out", part]))
"""


@pytest.fixture(scope="module")
def command_line(tmp_path_factory):
    """{"whole": RUN_DIR, "whole_out": its output; "part", "part_out", "returncode": the second run's, sent SIGINT
    once its first checkpoint is on disk; "checkpointed": whether that checkpoint appeared}."""
    base = tmp_path_factory.mktemp("command_line")
    whole, part = str(base / "whole"), str(base / "part")
    process = subprocess.Popen([sys.executable, "-c", TWO_RUNS, whole, part, *ARGS], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    checkpoint = os.path.join(part, "checkpoint.msgpack")
    deadline = time.time() + 600
    while not os.path.exists(checkpoint) and time.time() < deadline and process.poll() is None:
        time.sleep(0.05)
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=300)
    assert "@@@ the run to interrupt\n" in out, out       # the uninterrupted run finished
    whole_out, _, part_out = out.partition("@@@ the run to interrupt\n")
    return {"whole": whole, "whole_out": whole_out, "part": part, "part_out": part_out,
            "checkpointed": os.path.exists(checkpoint), "returncode": process.returncode}


@pytest.fixture(scope="module")
def uninterrupted(command_line):
    return command_line["whole"], command_line["whole_out"]


def test_run_directory_files(uninterrupted):
    run_dir, out = uninterrupted
    files = sorted(os.listdir(run_dir))
    assert [f for f in files if not f.startswith("events.out.tfevents")] == [
        "checkpoint.msgpack", "config.json", "metrics.jsonl"]
    events = [f for f in files if f.startswith("events.out.tfevents")]
    assert len(events) == 1 and os.path.getsize(os.path.join(run_dir, events[0])) > 100   # TensorBoard scalars
    with open(os.path.join(run_dir, "config.json")) as file:
        written = json.load(file)
    assert written["config"]["pop_size"] == 8 and written["config"]["task"] == "cartpole"
    assert {"jax", "brax", "evojax_rl"} <= set(written["versions"]) and written["device"]
    # The CLI split the CPU over the cores that divide the population (the resume test below runs on it).
    assert written["cpu_devices"] == written["devices"] == cpu.devices_for(8)
    assert ("population sharded" in out) == (cpu.devices_for(8) > 1)
    lines = metrics(run_dir)
    assert [line["generation"] for line in lines] == list(range(GENERATIONS))
    assert all("eval_mean" in line for line in lines if line["generation"] % 2 == 1)
    assert "evaluation: mean return" in out


def test_sigint_then_resume_gives_the_uninterrupted_metrics(command_line):
    reference, run_dir, out = command_line["whole"], command_line["part"], command_line["part_out"]
    assert command_line["checkpointed"], "no checkpoint appeared"
    if command_line["returncode"] == 0:
        pytest.skip("the run finished before the signal arrived")   # a very fast machine; nothing to resume
    assert command_line["returncode"] == 130, out
    assert "checkpoint written, continue with: evojax-rl train --resume" in out
    stopped_at = len(metrics(run_dir))
    assert 0 < stopped_at < GENERATIONS
    resumed = cli("--resume", run_dir)
    out, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, out
    assert f"resuming {run_dir} at generation {stopped_at}" in out
    assert f"evojax_rl train: cartpole, openai_es pop 8, MLP (4,), {GENERATIONS} generations, seed 3, on cpu" in out
    # The resumed process's progress lines describe the run's own evaluation (config.json), not a default.
    progress = [line for line in out.splitlines() if line.startswith("generation ")]
    assert progress and all("centre on 2 fresh episodes" in line for line in progress), out
    assert f"in this process, from generation {stopped_at}; " in out and "s on the run's clock" in out
    assert metrics(run_dir) == metrics(reference)


def test_refuses_to_overwrite_and_reports_bad_config(uninterrupted, tmp_path):
    run_dir, _ = uninterrupted
    with pytest.raises(ValueError, match="already holds a run; resume it with --resume"):
        runner.train(runner.resolve({"task": "cartpole", "pop_size": 16, "hidden": [8], "generations": 2}),
                     run_dir)
    with pytest.raises(ValueError, match="unknown config key 'pop'.*did you mean 'pop_size'"):
        runner.resolve({"pop": 8})
    with pytest.raises(ValueError, match="unknown solver 'cmaes'.*did you mean 'cma_es'"):
        runner.resolve({"solver": "cmaes"})
    with pytest.raises(ValueError, match=r"survival_bonus must be a finite number .*got 'one'"):
        runner.resolve({"survival_bonus": "one"})


def test_policy_fitness_and_discount_keys_are_checked_and_built():
    from evojax_rl import policies

    with pytest.raises(ValueError, match="unknown policy 'lienar': choose from mlp, linear, gru, lstm.*did you mean "
                                         "'linear'"):
        runner.resolve({"policy": "lienar"})
    with pytest.raises(ValueError, match=r"policy 'linear' has no hidden layers, got hidden \[8\]"):
        runner.resolve({"policy": "linear", "hidden": [8]})
    with pytest.raises(ValueError, match=r"policy 'gru' takes one recurrent layer: hidden must be one size"):
        runner.resolve({"policy": "gru", "hidden": [8, 8]})
    with pytest.raises(ValueError, match="fitness must be one of .*did you mean 'discounted'"):
        runner.resolve({"fitness": "discount"})
    with pytest.raises(ValueError, match=r"discount must lie in \(0, 1\], got 1.5"):
        runner.resolve({"discount": 1.5})
    # ARS's linear policy starts at zero (M_0 = 0), not at a random affine map as an MLP without hidden layers.
    config = runner.resolve({"task": "cartpole", "policy": "linear"})
    assert config["hidden"] == [] and runner.describe_policy(config) == "linear"
    _, policy, _ = runner.build(config)
    params = policy.init(jax.random.PRNGKey(0), 4, 2)
    assert all(not np.any(np.asarray(leaf)) for leaf in jax.tree_util.tree_leaves(params))
    # An MLP's output layer can start at zero (ARS's zero policy) with random hidden features.
    zero_out = runner.resolve({"task": "cartpole", "hidden": [8], "output_init_scale": 0})
    assert runner.describe_policy(zero_out) == "MLP (8,), output layer started at 0×"
    layers = runner.build(zero_out)[1].init(jax.random.PRNGKey(0), 4, 2)["layers"]
    assert not np.any(np.asarray(layers[-1]["w"])) and np.any(np.asarray(layers[0]["w"]))
    with pytest.raises(ValueError, match=r"output_init_scale applies to policy 'mlp' only, got policy 'linear'"):
        runner.resolve({"policy": "linear", "output_init_scale": 0.0})
    with pytest.raises(ValueError, match=r"output_init_scale must be a finite number >= 0, got -0.5"):
        runner.resolve({"output_init_scale": -0.5})
    with pytest.raises(ValueError, match=r"output_init_scale must be a finite number >= 0, got 'zero'"):
        runner.resolve({"output_init_scale": "zero"})
    gru = runner.resolve({"task": "cartpole", "policy": "gru", "hidden": [8]})
    assert runner.describe_policy(gru) == "GRU 8" and runner.build(gru)[1].name == policies.gru(8).name


def test_the_fitness_keys_reach_the_solver(uninterrupted, live):
    """CartPole pays 1 per alive step: reward_to_go is then (T + 1) / 2 per episode, so the mean fitness is
    (mean length + 1) / 2 (the command line's run, fitness reward_to_go); with survival_bonus = 1 the plain return
    fitness is 0 (returns stay T: the live run below)."""
    run_dir, _ = uninterrupted
    assert rundir.read_record(run_dir)["config"]["fitness"] == "reward_to_go"
    for line in metrics(run_dir):
        assert line["mean_fitness"] == pytest.approx((line["mean_length"] + 1) / 2, rel=1e-5)
    bonus, _ = live
    assert bonus.history["max_fitness"].shape == (4,)
    assert np.all(bonus.history["max_fitness"] == 0.0) and np.all(bonus.history["max_return"] > 1)


def test_survival_bonus_is_in_the_checkpoint_identity_unless_zero():
    """A run resumes only under its own survival bonus; at 0 the key is left out, so that checkpoints written
    before the key existed still match."""
    from evojax_rl import config

    plain, shifted = runner.resolve({}), runner.resolve({"survival_bonus": 1})
    assert shifted["survival_bonus"] == 1.0 and isinstance(shifted["survival_bonus"], float)
    assert "survival_bonus" not in config.identity(config.resolve(plain))["keys"]
    assert config.identity(config.resolve(shifted))["keys"]["survival_bonus"] == 1.0
    older = {key: value for key, value in plain.items() if key != "survival_bonus"}
    assert config.identity(config.resolve(plain)) == config.identity(config.resolve(older))


@pytest.fixture(scope="module")
def config_file_run(tmp_path_factory):
    """A run of {**RUN, "generations": 6} by the command line from a config file and flags over it (the file's
    keys that the flags leave are RUN's). The crash test below compares its run with this one."""
    from evojax_rl.cli import main

    base = tmp_path_factory.mktemp("config_file")
    config = base / "cartpole.toml"
    config.write_text('task = "cartpole"\nsolver = "cma_es"\npop_size = 64\nhidden = [4]\n'
                      'generations = 50\neval_every = 2\neval_episodes = 2\n')
    run_dir = str(base / "run")
    assert main(["train", "--config", str(config), "--generations", "6", "--solver", "openai_es", "--pop-size", "8",
                 "--out", run_dir]) == 0
    return run_dir


def test_config_file_flags_override_and_eval(config_file_run, tmp_path, capsys):
    from evojax_rl.cli import main

    run_dir = config_file_run
    with open(os.path.join(run_dir, "config.json")) as file:
        written = json.load(file)["config"]
    assert (written["generations"], written["solver"], written["pop_size"], written["hidden"]) == (
        6, "openai_es", 8, [4])
    capsys.readouterr()
    assert main(["eval", run_dir, "--episodes", "10"]) == 0
    with open(os.path.join(run_dir, "eval.json")) as file:
        report = json.load(file)
    assert report["episodes"] == 10 and report["generation"] == 6 and report["parameters"] == "center"
    assert "mean return" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text('task = "cartpole"\npop = 8\n')
    with pytest.raises(SystemExit, match="unknown config key 'pop'.*did you mean 'pop_size'"):
        main(["train", "--config", str(bad)])
    with pytest.raises(SystemExit, match="no config.json"):
        main(["eval", str(tmp_path)])


def test_list_names_everything(capsys):
    from evojax_rl.cli import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for word in ("cma_es", "cartpole", "ant", "mjx", "mlp", "reward_to_go"):
        assert word in out


def test_every_example_config_resolves_and_builds(monkeypatch):
    """Every config resolves and builds its solver and policy; classic tasks are built for real, brax tasks
    are checked by name and backend only (loading 8 MJX systems would take minutes here; inverted_pendulum is
    built for real in tests/test_solve_tasks.py and tests/test_evolve.py)."""
    import glob
    import tomllib

    from evojax_rl import tasks

    real_make = tasks.make

    def make_without_physics(name, **kwargs):
        if name not in tasks.BRAX_ENVIRONMENTS:
            return real_make(name, **kwargs)
        assert kwargs.get("backend", "mjx") in tasks.BACKENDS, (name, kwargs)
        return tasks.Task(name=name, reset=None, step=None, obs_size=8, action_size=2, discrete=False,
                          episode_length=kwargs.get("episode_length", 1000))

    monkeypatch.setattr(tasks, "make", make_without_physics)
    paths = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "experiments", "configs", "*.toml")))
    assert len(paths) >= 34
    for path in paths:
        with open(path, "rb") as file:
            config = runner.resolve(tomllib.load(file))
        task, policy, solver = runner.build(config)
        assert solver.pop_size == config["pop_size"], path
        assert task.name.startswith(config["task"]), path
        assert os.path.basename(path) == f"{config['task']}_{config['solver']}.toml", path


def test_seed_sweep_writes_one_run_per_seed_and_resumes_exactly(tmp_path):
    from evojax_rl.cli import main

    config = {**RUN, "generations": 6, "seeds": [0, 5]}
    whole = str(tmp_path / "whole")
    runner.train(config, whole, log=lambda line: None)
    assert sorted(os.listdir(whole)) == ["checkpoint.msgpack", "config.json", "seed_0", "seed_5", "summary.json"]
    assert any(f.startswith("events.out.tfevents") for f in os.listdir(os.path.join(whole, "seed_5")))
    with open(os.path.join(whole, "seed_5", "config.json")) as file:
        assert json.load(file)["config"]["seed"] == 5

    def interrupt_after_first_chunk(line):
        if line.startswith("generation     2"):
            signal.raise_signal(signal.SIGINT)     # a real SIGINT, delivered to this process

    # A run of 4 generations, stopped after 2 and resumed, then (finished) extended to 6: the metrics of the run
    # configured for 6 from the start, bit for bit (its first 4 generations' before the extension).
    stopped = str(tmp_path / "stopped")
    with pytest.raises(runner.Interrupted):
        runner.train({**config, "generations": 4}, stopped, log=interrupt_after_first_chunk)
    assert len(metrics(os.path.join(stopped, "seed_0"))) == 2
    runner.train(None, stopped, resume=True, log=lambda line: None)
    for seed in ("seed_0", "seed_5"):
        assert metrics(os.path.join(stopped, seed)) == metrics(os.path.join(whole, seed))[:4]
    with pytest.raises(ValueError, match=r"already has 4 generations, all of its config's 4; extend it with a "
                                         r"larger total: evojax-rl train --resume .* --generations N \(N > 4"):
        runner.train(None, stopped, resume=True, log=lambda line: None)
    with pytest.raises(ValueError, match=r"already has 4 generations \(asked for 3 in total\)"):
        runner.train(None, stopped, resume=True, generations=3, log=lambda line: None)
    with pytest.raises(ValueError, match="generations= extends a resumed run"):
        runner.train(config, str(tmp_path / "new"), generations=4, log=lambda line: None)
    with pytest.raises(SystemExit, match=r"--resume .* continues the run as its config.json says; --pop-size, "
                                         r"--seed cannot change it \(only --generations N"):
        main(["train", "--resume", stopped, "--pop-size", "8", "--seed", "1"])
    extended = stopped
    assert main(["train", "--resume", extended, "--generations", "6"]) == 0     # the CLI extends it
    for seed in ("seed_0", "seed_5"):
        assert metrics(os.path.join(extended, seed)) == metrics(os.path.join(whole, seed))
        with open(os.path.join(extended, seed, "config.json")) as file:
            assert json.load(file)["config"]["generations"] == 6
    with open(os.path.join(extended, "summary.json")) as a, open(os.path.join(whole, "summary.json")) as b:
        assert json.load(a) == json.load(b)
    with pytest.raises(SystemExit, match=r"evojax-rl: error: .* already has 6 generations \(asked for 5 in"):
        main(["train", "--resume", extended, "--generations", "5"])
    with pytest.raises(SystemExit, match=r"evojax-rl: error: --generations must be an int >= 1, got 0"):
        main(["train", "--resume", extended, "--generations", "0"])
    with pytest.raises(ValueError, match=r"seeds_per_call must be an int >= 1 \(or absent for automatic\), got 0"):
        runner.resolve({**config, "seeds_per_call": 0})
    with pytest.raises(ValueError, match=r"block_size must be an int >= 1 \(or absent for the whole population "
                                         r"at once\), got 0"):
        runner.resolve({**config, "block_size": 0})
    assert main(["eval", whole, "--episodes", "3"]) == 0
    with open(os.path.join(whole, "eval.json")) as file:
        assert set(json.load(file)["per_seed_mean"]) == {"0", "5"}
    assert runner.parse_seeds("0-3,8") == [0, 1, 2, 3, 8]
    with pytest.raises(ValueError, match="seeds must look like 0-9 or 0,3,5"):
        runner.parse_seeds("3-1")


def test_seeds_per_call_reaches_evolve(monkeypatch):
    """The key is passed on to evolve (whose groups tests/test_evolve.py compares with the all-seeds program;
    the slow test below compares a grouped sweep's run directory with the one of all seeds at once)."""
    class Called(Exception):
        pass

    def spy(*args, **kwargs):
        raise Called(kwargs)

    monkeypatch.setattr(runner, "evolve", spy)
    with pytest.raises(Called) as called:
        runner.train({**RUN, "generations": 2, "seeds": [0, 5], "seeds_per_call": 1}, log=lambda line: None)
    assert called.value.args[0]["seeds_per_call"] == 1 and list(called.value.args[0]["seeds"]) == [0, 5]


@pytest.mark.slow
def test_a_sweep_one_seed_per_call_writes_the_runs_of_all_seeds_at_once(tmp_path):
    config = {**RUN, "generations": 6, "seeds": [0, 5]}
    whole, grouped = str(tmp_path / "whole"), str(tmp_path / "grouped")
    runner.train(config, whole, log=lambda line: None)
    runner.train({**config, "seeds_per_call": 1}, grouped, log=lambda line: None)   # the same runs, one by one
    for seed in ("seed_0", "seed_5"):
        lines, reference = metrics(os.path.join(grouped, seed)), metrics(os.path.join(whole, seed))
        assert [line["generation"] for line in lines] == [line["generation"] for line in reference]
        # Batched over 2 seeds or not, the programs may differ in the last float bits (tests/test_evolve.py
        # compares whole grouped runs of OpenAI-ES likewise).
        for a, b in zip(lines, reference):
            assert a == pytest.approx(b, rel=1e-5)


Clock = OneSecondPerReading   # advances 1 s per reading (for runner.time)


def live_run(seeds=None, **values):
    """``(result, [(kind, status)])``: the chunk ("chunk") and live ("live") reports of 4 generations in chunks of
    2, on :class:`Clock`."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(runner, "time", Clock)
        Clock.now, events = -1.0, []
        result = runner.train({**RUN, "generations": 4, "seeds": seeds, **values}, log=lambda line: None,
                              progress=lambda status: events.append(("chunk", status)),
                              live=lambda status: events.append(("live", status)))
    return result, events


@pytest.fixture(scope="module")
def live():
    """A run with live reports, with survival_bonus 1 (test_the_fitness_keys_reach_the_solver reads it too): the
    live reports put a host callback in the chunk's program, which the persistent compilation cache does not keep,
    so its program compiles in every test run."""
    return live_run(survival_bonus=1)


def assert_live_reports(result, events, seeds):
    assert [(kind, status["generation"]) for kind, status in events] == [
        ("live", 1), ("live", 2), ("chunk", 2), ("live", 3), ("live", 4), ("chunk", 4)]
    first, third = events[0][1], events[3][1]
    assert first["eval_mean"] != first["eval_mean"]          # NaN: no evaluation before the first chunk
    assert third["eval_mean"] == events[2][1]["eval_mean"]   # the last chunk's evaluation
    assert all(status["steps_per_s"] > 0 and status["eta_s"] >= 0 for _, status in events)
    # On a clock that advances 1 s per reading, the live rate of generation g is the env steps of generations 2..g
    # over the seconds since generation 1's report (whose steps came with the compilation).
    live = [status for kind, status in events if kind == "live"]
    steps = np.asarray(result.history["env_steps"], float).reshape(-1, 4).sum(axis=0)   # summed over seeds
    # readings: began 0, generation 1 at 1, generation 2 at 2, the chunk's report 3, generation 3 at 4, ...
    assert live[1]["steps_per_s"] == pytest.approx(steps[1])
    assert live[2]["steps_per_s"] == pytest.approx((steps[1] + steps[2]) / 3)
    assert [status["seeds"] for status in live] == [seeds] * 4


def test_live_status_every_generation_between_chunk_reports(live):
    assert_live_reports(*live, seeds=1)


def test_a_sweeps_live_status_counts_every_seeds_steps(monkeypatch):
    """The clock's side of a sweep's live reports (the slow test below runs one): once per generation, every
    seed's env steps in the rate, the returns averaged over the seeds."""
    from evojax_rl.evolve import GenerationMetrics

    monkeypatch.setattr(runner, "time", Clock)
    Clock.now = -1.0
    clock = runner._Clock(config_lib.resolve({**RUN, "generations": 4, "seeds": [0, 1]}), 0.0, 0)
    steps = np.array([[30, 50], [20, 40], [25, 35], [10, 60]])             # [generation, seed]

    def generation(g):
        values = {field: np.array([1.0, 3.0]) for field in GenerationMetrics._fields}
        return GenerationMetrics(**{**values, "generation": np.array([g, g]), "env_steps": steps[g]})

    live = [clock.live_status(generation(0)), clock.live_status(generation(1))]
    clock.now()                                                              # the chunk's report
    live += [clock.live_status(generation(2)), clock.live_status(generation(3))]
    assert [status["generation"] for status in live] == [1, 2, 3, 4]
    assert live[1]["steps_per_s"] == pytest.approx(steps[1].sum())
    assert live[2]["steps_per_s"] == pytest.approx((steps[1].sum() + steps[2].sum()) / 3)
    assert [status["seeds"] for status in live] == [2] * 4
    assert all(status["max_return"] == 2.0 and status["mean_return"] == 2.0 for status in live)


@pytest.mark.slow
def test_a_sweeps_live_reports_every_generation_between_chunk_reports():
    """The test above through a sweep's run: its chunk with the host callback, vmapped over the seeds."""
    assert_live_reports(*live_run([0, 1]), seeds=2)


def test_solver_options_reach_the_factory_and_bad_ones_are_named():
    config = runner.resolve({"task": "cartpole", "solver": "openai_es", "pop_size": 8,
                             "solver_options": {"learning_rate": 0.05, "antithetic": False}})
    _, _, solver = runner.build(config)
    assert solver.name == "openai_es" and solver.pop_size == 8
    with pytest.raises(ValueError, match="solver_options for openai_es: .*'learning_rat'.*allowed: .*learning_rate"):
        runner.build(runner.resolve({"task": "cartpole", "solver": "openai_es", "pop_size": 8,
                                     "solver_options": {"learning_rat": 0.05}}))


def test_a_crash_right_after_a_checkpoint_loses_no_metric_lines(config_file_run, tmp_path, monkeypatch):
    """The process dies just after a chunk's checkpoint is on disk (a power cut, SIGKILL): the resumed run still
    has every generation's metrics, because they are written before the checkpoint."""
    config = {**RUN, "generations": 6}
    whole = config_file_run       # the same config, uninterrupted
    assert runner.resolve(rundir.read_record(whole)["config"]) == runner.resolve(config)
    real_save, saves = rundir.checkpoint.save, []

    def save_then_die(*args, **kwargs):
        real_save(*args, **kwargs)
        saves.append(1)
        if len(saves) == 2:
            raise MemoryError("killed right after the second checkpoint")

    crashed = str(tmp_path / "crashed")
    monkeypatch.setattr(rundir.checkpoint, "save", save_then_die)
    with pytest.raises(MemoryError):
        runner.train(config, crashed, log=lambda line: None)
    monkeypatch.setattr(rundir.checkpoint, "save", real_save)
    runner.train(None, crashed, resume=True, log=lambda line: None)
    assert metrics(crashed) == metrics(whole)
