"""Splitting the CPU into devices: the count chosen, the order rule, and how the CLI applies it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from evojax_rl import cli, cpu


def test_devices_for_takes_the_most_cores_that_divide_the_population():
    assert cpu.devices_for(256, cores=2) == 2
    assert cpu.devices_for(30, cores=4) == 3
    assert cpu.devices_for(7, cores=2) == 1
    assert cpu.devices_for(2, cores=16) == 2
    assert cpu.devices_for(16, cores=1) == 1
    with pytest.raises(ValueError, match="pop_size must be an int >= 1, got 0"):
        cpu.devices_for(0)
    with pytest.raises(ValueError, match="cores must be an int >= 1, got 0"):
        cpu.devices_for(8, cores=0)


SPLIT = textwrap.dedent("""
    import os
    os.environ.pop("XLA_FLAGS", None)
    import jax, jax.numpy as jnp
    from evojax_rl import cpu
    assert cpu.split(3) == 3 and len(jax.devices()) == 3
    jnp.ones(2).block_until_ready()
    assert cpu.split(3) == 3            # already so: nothing to do
    try:
        cpu.split(2)
    except RuntimeError as error:
        print(error)
""")


def test_split_sets_the_device_count_and_refuses_once_jax_runs():
    env = {key: value for key, value in os.environ.items() if key != "XLA_FLAGS"}
    done = subprocess.run([sys.executable, "-c", SPLIT], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-1] == (
        "evojax_rl.cpu.split(2) must run before the first JAX computation of the process (JAX's backends are "
        "already running); call it right after the imports")


def test_split_defers_to_forced_xla_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=5")
    assert cpu.forced_by_xla_flags() and cpu.split(2) == 5
    with pytest.raises(ValueError, match="devices must be an int >= 1, got 0"):
        monkeypatch.delenv("XLA_FLAGS")
        cpu.split(0)


def test_cli_splits_only_when_asked_and_resume_keeps_the_recorded_count(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(cpu, "split", lambda count: calls.append(count) or count)
    (tmp_path / "config.json").write_text(json.dumps({"config": {"pop_size": 16, "task": "cartpole"},
                                                      "cpu_devices": 4}))
    cli._split_cpu(None, None, str(tmp_path))           # the recorded count, whatever this machine has
    cli._split_cpu("8", None, str(tmp_path))            # an explicit flag wins
    cli._split_cpu(None, 15, None)            # a new run (its population): one device unless asked
    cli._split_cpu("auto", 15, None)          # the most cores dividing 15
    assert calls == [4, 8, 1, cpu.devices_for(15)]
    with pytest.raises(SystemExit, match=r"--cpu-devices must be 'auto' or an int >= 1 that divides the "
                                         r"population \(16\), got '3'; choose one of 1, 2, 4, 8, 16"):
        cli._split_cpu("3", 16, None)


def test_cli_splits_mjx_tasks_too(monkeypatch):
    """MJX once deadlocked on a split CPU and was refused; its Cholesky is now pure JAX there (test_cholesky)."""
    calls = []
    monkeypatch.setattr(cpu, "split", lambda count: calls.append(count) or count)
    for count in ("2", "4"):
        cli._split_cpu(count, 256, None)       # the split depends on the population only, MJX or not
    assert calls == [2, 4]
