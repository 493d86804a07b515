"""Multi-process runs (evojax_rl.distributed): two processes on 127.0.0.1 with CPU collectives through gloo.

Two processes of one device each run the program that one process of two devices runs (the metrics agree to
float reassociation); a SIGTERM on one process stops both after the same checkpoint and the resumed run is
bitwise the uninterrupted one; a process that dies ends the other with a message, the checkpoint intact."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from distributed_launch import launch
from run_metrics import metrics

from evojax_rl import checkpoint, distributed
from evojax_rl.cli import main

FLAGS = ["--task", "cartpole", "--solver", "openai_es", "--pop-size", "8", "--hidden", "4", "--generations", "6",
         "--eval-every", "2", "--eval-episodes", "2", "--seed", "0"]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def one_process(args: list[str], devices: int, timeout: float = 600) -> subprocess.CompletedProcess:
    """``evojax-rl train ARGS`` in one process of ``devices`` forced CPU devices."""
    flags = [flag for flag in os.environ.get("XLA_FLAGS", "").split() if "host_platform_device_count" not in flag]
    env = {key: value for key, value in os.environ.items()
           if key not in (distributed.ADDRESS, distributed.COUNT, distributed.PROCESS_ID)}
    env.update(XLA_FLAGS=" ".join(flags + [f"--xla_force_host_platform_device_count={devices}"]), JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "evojax_rl", "train", *args], capture_output=True, text=True,
                          env=env, timeout=timeout)


def succeeded(results) -> None:
    for index, result in enumerate(results):
        assert result.returncode == 0, f"process {index}:\n{result.stdout[-2000:]}\n{result.stderr[-3000:]}"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The runs every test here reads: one process of two devices, and two processes of one device each."""
    base = tmp_path_factory.mktemp("distributed")
    single = one_process([*FLAGS, "--out", str(base / "single")], devices=2)
    assert single.returncode == 0, single.stderr[-3000:]
    pair = launch([*FLAGS, "--out", str(base / "pair")])
    succeeded(pair)
    return {"base": base, "single": str(base / "single"), "pair": str(base / "pair"), "pair_output": pair}


def test_two_processes_run_the_one_process_program_over_the_same_devices(runs):
    single, pair = metrics(runs["single"]), metrics(runs["pair"])
    assert [line["generation"] for line in pair] == list(range(6))
    for field in ("mean_return", "max_return", "min_return", "best_fitness", "mean_length", "eval_mean"):
        np.testing.assert_allclose([line.get(field, np.nan) for line in pair],
                                   [line.get(field, np.nan) for line in single], rtol=1e-5, err_msg=field)
    assert [line["env_steps"] for line in pair] == [line["env_steps"] for line in single]
    with open(os.path.join(runs["pair"], "config.json")) as file:
        record = json.load(file)
    assert (record["processes"], record["devices"], record["cpu_devices"]) == (2, 2, 1)
    first, second = runs["pair_output"]
    # Process 0 speaks for the run; process 1 runs the same generations silently.
    assert "evojax_rl train: cartpole, openai_es pop 8" in first.stdout and "over 2 processes" in first.stdout
    assert "evaluation: mean return" in first.stdout
    assert "evojax_rl train" not in second.stdout and "evaluation:" not in second.stdout


def test_sigterm_on_one_process_stops_both_after_its_checkpoint_and_the_resume_is_bitwise(runs):
    run_dir = str(runs["base"] / "stopped")
    stopped = launch([*FLAGS, "--out", run_dir], fault="signal:1:2")
    assert [result.returncode for result in stopped] == [130, 130], stopped[0].stderr[-3000:]
    assert (f"evojax-rl: stopped by SIGTERM on process 1 of 2 after generation 2; checkpoint written, continue "
            f"with: evojax-rl train --distributed --resume {run_dir} in every process") in stopped[0].stdout
    assert "stopped by" not in stopped[1].stdout
    assert checkpoint.read_metadata(os.path.join(run_dir, "checkpoint.msgpack"))["generation"] == 2
    assert len(metrics(run_dir)) == 2
    resumed = launch(["--resume", run_dir])
    succeeded(resumed)
    assert f"resuming {run_dir} at generation 2" in resumed[0].stdout
    assert metrics(run_dir) == metrics(runs["pair"])


@pytest.mark.parametrize("dying", [1, pytest.param(0, marks=pytest.mark.slow)])
def test_a_process_that_dies_ends_the_other_at_once_with_the_checkpoint_intact(runs, dying):
    run_dir = str(runs["base"] / f"died_{dying}")
    results = launch([*FLAGS, "--out", run_dir], fault=f"die:{dying}:2", timeout=300)
    dead, survivor = results[dying], results[1 - dying]
    assert dead.returncode == -9
    # at once: the survivor's next collective (or, for the coordinator's death, its runtime client) fails as the
    # connection closes (about a second here), well before the heartbeat's 30 s (distributed_launch) would
    assert survivor.seconds - dead.seconds < 20, (survivor.seconds, dead.seconds)
    if dying == 1:
        assert survivor.returncode == 1, survivor.stderr[-3000:]
        lines = [line for line in survivor.stderr.splitlines() if line.startswith("evojax-rl: error:")]
        assert len(lines) == 1 and lines[0].startswith(
            "evojax-rl: error: process 0 of 2: a collective with the other processes failed, so one of them died or "
            "stopped answering (UNKNOWN: Gloo AllGather failed:"), survivor.stderr[-3000:]
        assert lines[0].endswith("; the run stopped, its last checkpoint, generation 2, is intact; continue with: "
                                 f"evojax-rl train --distributed --resume {run_dir} in every process")
        assert survivor.stderr.rstrip().endswith(lines[0])    # nothing after it: no runtime abort at exit
    else:   # the coordinator's death: JAX's runtime client ends the process itself, with its own message
        assert survivor.returncode == -6, survivor.stderr[-3000:]
        assert ("Terminating process because the JAX distributed service detected fatal errors. This most likely "
                "indicates that another task died") in survivor.stderr
    assert checkpoint.read_metadata(os.path.join(run_dir, "checkpoint.msgpack"))["generation"] == 2
    assert [line["generation"] for line in metrics(run_dir)] == [0, 1]


@pytest.mark.parametrize("environ, message", [
    ({}, "a multi-process run needs JAX_COORDINATOR_ADDRESS (host:port of process 0), JAX_NUM_PROCESSES and "
         "JAX_PROCESS_ID in every process's environment, or a SLURM (srun) or Open MPI (mpirun) launch; none is set"),
    ({"JAX_COORDINATOR_ADDRESS": "10.0.0.1:29500"},
     "a multi-process run needs JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID; JAX_COORDINATOR_ADDRESS "
     "is set, JAX_NUM_PROCESSES, JAX_PROCESS_ID are not"),
    ({"JAX_COORDINATOR_ADDRESS": "10.0.0.1", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "0"},
     "JAX_COORDINATOR_ADDRESS must be host:port (process 0's address and a free port, e.g. 10.0.0.1:29500), got "
     "'10.0.0.1'"),
    ({"JAX_COORDINATOR_ADDRESS": "h:1", "JAX_NUM_PROCESSES": "two", "JAX_PROCESS_ID": "0"},
     "JAX_NUM_PROCESSES must be an int >= 1, got 'two'"),
    ({"JAX_COORDINATOR_ADDRESS": "h:1", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "2"},
     r"JAX_PROCESS_ID must be in [0, JAX_NUM_PROCESSES) = [0, 2), got 2"),
])
def test_a_bad_launch_is_named(environ, message):
    with pytest.raises(ValueError) as error:
        distributed.launch_from_environment(environ)
    assert str(error.value) == message


def test_clusters_are_left_to_jax_detection():
    assert distributed.launch_from_environment({"SLURM_JOB_ID": "7", "SLURM_NTASKS": "4"}) == distributed.Launch(
        None, None, None, "slurm")
    assert distributed.launch_from_environment({"OMPI_COMM_WORLD_SIZE": "2", "JAX_COORDINATOR_ADDRESS": "h:5"}) == \
        distributed.Launch("h:5", None, None, "open mpi")
    assert distributed.launch_from_environment(
        {"JAX_COORDINATOR_ADDRESS": "h:5", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}) == distributed.Launch(
        "h:5", 2, 1, "environment")


def test_the_cli_refuses_a_launch_it_cannot_use_before_anything_runs(monkeypatch, tmp_path):
    for name in (distributed.ADDRESS, distributed.COUNT, distributed.PROCESS_ID, "SLURM_JOB_ID",
                 "OMPI_COMM_WORLD_SIZE"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(SystemExit) as refused:
        main(["train", "--distributed", *FLAGS, "--out", str(tmp_path / "run")])
    assert str(refused.value).startswith("evojax-rl: error: --distributed: a multi-process run needs "
                                         "JAX_COORDINATOR_ADDRESS (host:port of process 0)")
    with pytest.raises(SystemExit) as refused:
        main(["train", "--distributed", "--task", "gymnasium:CartPole-v1", "--pop-size", "8"])
    assert str(refused.value).startswith(
        "evojax-rl: error: --distributed: task 'gymnasium:CartPole-v1' runs its episodes on this host's Gymnasium "
        "workers, which a multi-process run cannot share out")
    assert not os.path.exists(tmp_path / "run")


@pytest.mark.slow
@pytest.mark.parametrize("task, devices, extra", [
    ("brax:inverted_pendulum", 1, ["--generations", "4", "--eval-every", "2", "--hidden", "8"]),
    ("cartpole", 2, []),
])
def test_slow_two_processes_match_one_process_on_brax_and_on_two_devices_each(tmp_path, task, devices, extra):
    flags = [*FLAGS, "--task", task, *extra]
    single = one_process([*flags, "--out", str(tmp_path / "single")], devices=2 * devices)
    assert single.returncode == 0, single.stderr[-3000:]
    succeeded(launch([*flags, "--out", str(tmp_path / "pair")], devices=devices))
    single, pair = metrics(str(tmp_path / "single")), metrics(str(tmp_path / "pair"))
    assert len(pair) == len(single)
    for field in ("mean_return", "max_return", "best_fitness", "eval_mean"):
        np.testing.assert_allclose([line.get(field, np.nan) for line in pair],
                                   [line.get(field, np.nan) for line in single], rtol=1e-5, err_msg=field)
