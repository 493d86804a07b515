"""--task gymnax:<id> and --task MODULE:CALLABLE on the command line: built through tasks.make, named by their
TaskFamily, listed by `evojax-rl list`, and every bad spec refused with one line naming it."""

from __future__ import annotations

import json
import os
import sys
import textwrap

import pytest
from run_metrics import metrics

from evojax_rl import config
from evojax_rl.cli import main

TINY = ["--solver", "cma_es", "--pop-size", "8", "--hidden", "4", "--generations", "2", "--eval-every", "1",
        "--eval-episodes", "2"]
MODULE = "evojax_rl_user_tasks_27"   # a name no other test imports


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A module of tasks in a fresh working directory (not on sys.path: it is found there because it is the
    working directory)."""
    (tmp_path / f"{MODULE}.py").write_text(textwrap.dedent("""
        from evojax_rl import tasks

        def make_task():
            return tasks.make("cartpole")

        def not_a_task():
            return 3

        VALUE = 3
    """))
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    sys.modules.pop(MODULE, None)


def test_list_spells_the_task_families_that_have_no_list(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "          gymnax:<id> (any gymnax id, e.g. gymnax:CartPole-v1; pure JAX, like the classic tasks)" in lines
    assert ("          MODULE:CALLABLE (a task of your own, e.g. my_tasks:make_task: a callable, in a module "
            "importable from the working directory or sys.path, that returns an evojax_rl.tasks.Task)") in lines


def test_list_enumerates_gymnax_ids_or_says_how_to_install_gymnax(capsys, monkeypatch):
    gymnax = pytest.importorskip("gymnax")
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    gymnax_line = lines.index("          gymnax:<id> (any gymnax id, e.g. gymnax:CartPole-v1; pure JAX, like the "
                              "classic tasks)")
    assert lines[gymnax_line + 1] == "          gymnax ids: " + ", ".join(gymnax.registered_envs)
    assert "CartPole-v1" in gymnax.registered_envs and "MountainCarContinuous-v0" in gymnax.registered_envs

    monkeypatch.setitem(sys.modules, "gymnax", None)       # not installed: `import gymnax` raises ImportError
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert ("          gymnax:<id> (any gymnax id, e.g. gymnax:CartPole-v1; pure JAX, like the classic tasks) "
            "(gymnax is not installed: pip install 'evojax_rl[gymnax]')") in lines
    assert not any("gymnax ids" in line for line in lines)


def test_families_are_config_entries():
    assert config.task_family("gymnax:CartPole-v1").label == "gymnax:*"
    assert config.task_family("my_tasks:make_task").label == "MODULE:CALLABLE"
    assert config.task_family("my.package.tasks:factory.build").label == "MODULE:CALLABLE"
    assert config.task_family("gymnasium:CartPole-v1").label == "gymnasium:*"
    assert config.task_family("brax:ant").label == "other"          # a reserved prefix is never a module
    assert config.task_family("cartpole").label == "other"
    with pytest.raises(ValueError) as refused:
        config.resolve({"task": "gymnax:CartPole-v1", "workers": 2}, names=config.Names(flags={"workers"}))
    assert str(refused.value) == ("--workers applies to gymnasium:* tasks only, got task 'gymnax:CartPole-v1'; drop "
                                  "--workers")


def test_gymnax_task_trains(tmp_path, capsys):
    pytest.importorskip("gymnax")
    run_dir = str(tmp_path / "run")
    assert main(["train", "--task", "gymnax:CartPole-v1", *TINY, "--episode-length", "50", "--out", run_dir]) == 0
    header = "evojax_rl train: gymnax:CartPole-v1, cma_es pop 8, MLP (4,), 2 generations, seed 0"
    assert header in capsys.readouterr().out
    with open(os.path.join(run_dir, "config.json")) as file:
        assert json.load(file)["config"]["task"] == "gymnax:CartPole-v1"
    lines = metrics(run_dir)
    assert [line["generation"] for line in lines] == [0, 1]
    assert all(line["mean_length"] <= 50 for line in lines)      # --episode-length reached the rollout
    assert all(1 <= line["eval_mean"] <= 50 for line in lines)   # CartPole pays 1 a step, 50 steps at most


def test_gymnax_errors_name_the_task(monkeypatch):
    pytest.importorskip("gymnax")
    with pytest.raises(SystemExit) as refused:
        main(["train", "--task", "gymnax:CartPol-v1"])
    message = str(refused.value)
    assert message.startswith("evojax-rl: error: unknown gymnax environment 'CartPol-v1': choose from CartPole-v1, ")
    assert message.endswith("; did you mean 'CartPole-v1'?")
    monkeypatch.setitem(sys.modules, "gymnax", None)   # as if the extra were not installed
    with pytest.raises(SystemExit) as refused:
        main(["train", "--task", "gymnax:CartPole-v1"])
    assert str(refused.value) == ("evojax-rl: error: task 'gymnax:CartPole-v1' needs gymnax, an optional extra: pip "
                                  "install 'evojax_rl[gymnax]'")


def test_user_task_runs_exactly_like_the_task_it_returns(user_module, capsys):
    assert main(["train", "--task", f"{MODULE}:make_task", *TINY, "--out", "mine"]) == 0
    assert main(["train", "--task", "cartpole", *TINY, "--out", "builtin"]) == 0
    assert metrics("mine") == metrics("builtin")
    with open(os.path.join("mine", "config.json")) as file:
        assert json.load(file)["config"]["task"] == f"{MODULE}:make_task"
    assert main(["eval", "mine", "--episodes", "2"]) == 0      # the recorded spec is imported again
    assert "mine: center after generation 2: mean return" in capsys.readouterr().out


def test_user_task_errors_name_the_spec(user_module):
    def refused(task: str) -> str:
        with pytest.raises(SystemExit) as stopped:
            main(["train", "--task", task])
        return str(stopped.value)

    assert refused(f"{MODULE}:make_tsk") == (f"evojax-rl: error: task '{MODULE}:make_tsk': {MODULE} has no attribute "
                                             "'make_tsk'; did you mean 'make_task'?")
    assert refused(f"{MODULE}:VALUE") == (f"evojax-rl: error: task '{MODULE}:VALUE': {MODULE}.VALUE is not callable "
                                          "(it is of type int); name a function that returns a Task")
    assert refused(f"{MODULE}:not_a_task") == (f"evojax-rl: error: task '{MODULE}:not_a_task': {MODULE}.not_a_task() "
                                               "returned an object of type int, not an evojax_rl.tasks.Task")
    assert refused("no_such_module_27:make") == (
        "evojax-rl: error: task 'no_such_module_27:make': no module named 'no_such_module_27' in the working "
        "directory or on sys.path (MODULE:CALLABLE names an importable module and a callable in it returning a Task)")
    # not a module spec (the id has a dash): a mistyped family is pointed at the right one
    assert refused("gymnasim:CartPole-v1").endswith("; did you mean 'gymnasium:CartPole-v1'?")
