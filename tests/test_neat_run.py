"""NEAT in a run directory: `evojax-rl train --solver neat`, an interrupted run resumed bit for bit, eval, report
(with the champion's network as PNG) and evojax_rl.load; the NEAT keys and their errors; the network's layout
against a hand-made genome.

The run tests share one small run (pop 16, 10 node rows, 20 connection rows, 50-step episodes); the resumed runs
compile the same programs and read them from the test run's persistent compilation cache (tests/conftest.py),
so only the first compile (~50 s of NEAT's ask on a 2-core CPU) is paid."""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

import evojax_rl
from evojax_rl import config as config_lib
from evojax_rl import neat_draw, policies, rundir, runner, solvers
from evojax_rl.cli import main
from evojax_rl.report import write_report
from evojax_rl.solvers import neat_genome as genes
from run_metrics import metrics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
INI = os.path.join(ROOT, "experiments", "configs", "cartpole_neat.ini")
SMALL = {"max_nodes": 10, "max_conns": 20}
ARGS = ["--task", "cartpole", "--solver", "neat", "--pop-size", "16", "--set", "solver_options.max_nodes=10",
        "--set", "solver_options.max_conns=20", "--episode-length", "50", "--generations", "4", "--eval-every", "2",
        "--eval-episodes", "4", "--seed", "1"]




@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("neat") / "run")
    assert main(["train", *ARGS, "--out", path]) == 0
    return path


# ------------------------------------------------------------------------------------------------ the run itself

def test_train_writes_a_neat_run(run_dir):
    record = rundir.read_record(run_dir)
    assert record["config"]["solver"] == "neat" and record["config"]["policy"] == "neat"
    assert record["config"]["solver_options"] == SMALL and record["config"]["hidden"] == []
    lines = metrics(run_dir)
    assert [line["generation"] for line in lines] == [0, 1, 2, 3]
    assert all(0 < line["max_return"] <= 50 for line in lines)
    assert os.path.exists(os.path.join(run_dir, "checkpoint.msgpack"))


def test_interrupted_then_resumed_gives_the_uninterrupted_metrics(run_dir, tmp_path):
    config = config_lib.from_record(rundir.read_record(run_dir)["config"])
    other = str(tmp_path / "run")

    def interrupt(status):        # a real SIGINT, after the first chunk's checkpoint
        if status["generation"] == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(runner.Interrupted, match="after generation 2"):
        runner.train(config, other, progress=interrupt, log=lambda line: None)
    assert len(metrics(other)) == 2
    runner.train(None, other, resume=True, log=lambda line: None, progress=lambda status: None)
    assert metrics(other) == metrics(run_dir)


def test_eval_scores_the_champion(run_dir, capsys):
    assert main(["eval", run_dir, "--episodes", "3"]) == 0
    assert "center after generation 4: mean return" in capsys.readouterr().out
    with open(os.path.join(run_dir, "eval.json")) as file:
        scored = json.load(file)
    assert scored["episodes"] == 3 and 0 < scored["mean"] <= 50


def test_load_acts_with_the_champion(run_dir):
    trained = evojax_rl.load(run_dir)
    assert trained.config.solver == "neat" and trained.generation == 4
    assert set(trained.params) == {"nodes", "conns"} and trained.params["nodes"].shape == (10, 5)
    action = trained.act(np.zeros(4))
    assert action.shape == () and int(action) in (0, 1)
    assert trained.act(np.zeros((3, 4))).shape == (3,)
    assert "NEAT network (at most 10 nodes, 20 connections)" in repr(trained)


def test_report_draws_the_champion_network(run_dir, tmp_path):
    pytest.importorskip("matplotlib")
    out = str(tmp_path / "report")
    text = write_report([run_dir], out)
    assert "## Champion networks" in text and "cartpole (jax), neat, seed 1: champion after generation 4" in text
    png = os.path.join(out, "cartpole_jax_neat_network_seed1.png")
    with open(png, "rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"
    # Without matplotlib (the main job's report): the champion in words, and how to get the picture.
    text = write_report([run_dir], str(tmp_path / "table"), plots=False)
    assert "its drawing needs matplotlib: pip install matplotlib" in text
    assert not any(name.endswith(".png") for name in os.listdir(tmp_path / "table"))


# ---------------------------------------------------------------------------------------- keys, defaults, errors

def build(**values):
    return runner.build(config_lib.resolve({"task": "cartpole", "solver": "neat", "pop_size": 16, **values}))


def test_neat_implies_its_policy_and_the_sizes_default_from_the_task(monkeypatch):
    seen = {}
    real = policies.neat_network

    def spy(*args, **kwargs):
        seen.update(args=args, **kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(runner.policies, "neat_network", spy)
    task, policy, solver = build(solver_options={"activation_options": ["tanh", "relu"],
                                                 "activation_default": "tanh", "feed_forward": False})
    assert (policy.name, solver.name, solver.pop_size) == ("neat_network", "neat", 16)
    # cartpole: 4 inputs, 2 argmax units; 10 spare node rows; 8 + 2 self-loops (recurrent) + 30 connection rows.
    assert seen["args"] == (4, 2, 16, 40)
    assert seen["activations"] == ("tanh", "relu") and seen["aggregations"] == ("sum",)
    assert seen["recurrent"] is True and policy.recurrent is True
    assert runner.neat_sizes(4, 2, {"num_hidden": 0, "feed_forward": True}) == {"max_nodes": 16, "max_conns": 38}
    assert config_lib.resolve({"solver": "neat"}).policy == "neat"


@pytest.mark.parametrize("values, message", [
    ({"policy": "mlp"}, r"solver 'neat' evolves the network itself and runs it as policy 'neat', got policy 'mlp'; "
                        r"drop policy or set it to 'neat'"),
    ({"sigma": 0.1}, r"sigma is not a setting of solver 'neat'.*weight_mutate_power"),
    ({"hidden": [8]}, r"solver 'neat' grows its hidden nodes: hidden does not apply"),
    ({"solver_options": {"max_node": 12}}, r"solver_options for neat: unknown key 'max_node'; allowed: max_nodes, "
                                           r"max_conns, num_hidden, .*did you mean 'max_nodes'"),
    ({"solver_options": {"max_nodes": 5}}, r"solver_options.max_nodes must be >= num_inputs \+ num_outputs \+ "
                                           r"num_hidden = 4 \+ 2 \+ 0 = 6 .*got 5"),
    ({"solver_options": {"max_conns": 4}}, r"solver_options for neat: max_conns must be >= the 8 connections of "
                                           r"initial_connection='full_direct', got 4"),
    ({"solver_options": {"max_nodes": 0}}, r"solver_options.max_nodes must be a positive int, got 0"),
    ({"solver_options": {"conn_add_prob": 2}}, r"solver_options for neat: conn_add_prob must be a number in \[0, 1\]"),
    ({"solver_options": {"activation_options": ["tanh", "sigmoyd"]}},
     r"activation_options must be a non-empty list of names from sigmoid, tanh, .*did you mean 'sigmoid'"),
    ({"solver_options": {"num_inputs": 3}}, r"solver_options: num_inputs = 3 does not fit: it must be 4, the obs_size"),
])
def test_bad_neat_keys_are_named(values, message):
    with pytest.raises(ValueError, match=message):
        build(**values)


def test_policy_neat_needs_solver_neat():
    with pytest.raises(ValueError, match=r"policy 'neat' runs the genomes of solver 'neat', got solver 'snes'; set "
                                         r"solver = 'neat' or choose policy from mlp, linear, gru, lstm, constant"):
        config_lib.resolve({"task": "cartpole", "policy": "neat"})
    with pytest.raises(SystemExit, match=r"--policy 'linear'.*drop --policy or set it to 'neat'"):
        main(["train", "--task", "cartpole", "--solver", "neat", "--policy", "linear"])
    with pytest.raises(ValueError, match=r"solver 'neat' takes the task's sizes: build it with solvers.neat\(pop_size, "
                                         r"num_inputs, num_outputs"):
        solvers.get("neat")
    assert "neat" in solvers.ALL_NAMES and "neat" not in solvers.NAMES


def test_neat_config_fills_solver_options_and_is_not_read_again(tmp_path):
    ini = tmp_path / "cartpole.ini"
    ini.write_text(open(INI).read())
    config = config_lib.resolve({"task": "cartpole", "solver": "neat", "neat_config": str(ini),
                                 "solver_options": {"conn_add_prob": 0.25, **SMALL}})
    assert config.pop_size == 50                                          # the file's, unless given
    options = config.solver_options
    assert options["elitism"] == 2 and options["node_delete_prob"] == 0.05 and options["num_inputs"] == 4
    assert options["conn_add_prob"] == 0.25                               # solver_options given win
    assert config_lib.resolve({"solver": "neat", "neat_config": str(ini), "pop_size": 20}).pop_size == 20
    _, _, solver = runner.build(config)
    assert solver.pop_size == 50
    # The record holds the settings: a resume does not need the file (and ignores later edits to it).
    record = json.loads(json.dumps(config.to_dict()))
    ini.unlink()
    assert config_lib.from_record(record) == config
    assert config_lib.identity(config)["keys"]["solver_options"]["elitism"] == 2
    assert "neat_config" not in config_lib.identity(config)["keys"]


def test_neat_config_from_a_toml_file_and_its_errors(tmp_path):
    (tmp_path / "neat.ini").write_text(open(INI).read())
    (tmp_path / "run.toml").write_text('task = "pendulum"\nsolver = "neat"\nneat_config = "neat.ini"\n')
    values = config_lib.read_file(str(tmp_path / "run.toml"))
    assert values["neat_config"] == str(tmp_path / "neat.ini")             # relative to the TOML file
    with pytest.raises(ValueError, match=r"neat_config .*neat.ini'?: num_inputs = 4 does not fit: it must be 3, the "
                                         r"obs_size of task 'pendulum'"):
        runner.build(config_lib.resolve(values))
    bad = tmp_path / "bad.ini"
    bad.write_text(open(INI).read().replace("conn_add_prob", "conn_add_prb"))
    with pytest.raises(ValueError, match=r"neat_config: .*unknown or unsupported key 'conn_add_prb' in "
                                         r"\[DefaultGenome\]; the keys of \[DefaultGenome\] here are .*conn_add_prob"):
        config_lib.resolve({"solver": "neat", "neat_config": str(bad)})
    with pytest.raises(ValueError, match=r"applies to solver 'neat' only, got solver 'snes'"):
        config_lib.resolve({"neat_config": str(tmp_path / "neat.ini")})
    with pytest.raises(SystemExit, match=r"--neat-config: neat-python config .*nope.ini' does not exist"):
        main(["train", "--solver", "neat", "--neat-config", str(tmp_path / "nope.ini")])


# ------------------------------------------------------------------------------------------------------- drawing

# Inputs -1, -2; output 0; hidden 3 (from -1), 4 (from 3 and -2), 5 (no enabled input); -2 -> 0 disabled.
HAND = genes.from_genes(2, [(0, 0.0, 1.0, "sigmoid", "sum"), (3, 0.0, 1.0, "sigmoid", "sum"),
                            (4, 0.0, 1.0, "sigmoid", "sum"), (5, 0.0, 1.0, "sigmoid", "sum")],
                        [(0, -1, 0, 1.0, True), (1, -2, 0, -0.5, False), (2, -1, 3, 2.0, True), (3, 3, 4, -1.5, True),
                         (4, 4, 0, 0.25, True), (5, -2, 4, 0.75, True), (6, 5, 0, 0.5, True)],
                        max_nodes=8, max_conns=10)


def test_layout_of_a_hand_made_genome():
    shape = neat_draw.layout(HAND, num_outputs=1)
    assert (shape.inputs, shape.outputs, shape.hidden) == ([-1, -2], [0], [3, 4, 5])
    assert shape.column == {-1: 0, -2: 0, 3: 1, 5: 1, 4: 2, 0: 3} and shape.depth == 3
    assert shape.position == {-1: (0.0, 0.5), -2: (0.0, -0.5), 3: (1.0, 0.5), 5: (1.0, -0.5), 4: (2.0, 0.0),
                              0: (3.0, 0.0)}
    assert shape.edges == [(-1, 0, 1.0), (-1, 3, 2.0), (3, 4, -1.5), (4, 0, 0.25), (-2, 4, 0.75), (5, 0, 0.5)]
    assert neat_draw.describe(HAND, 1) == "3 hidden nodes, 6 enabled connections of 7"
    # Without hidden nodes the outputs sit in column 1; a cycle (4 -> 3 besides 3 -> 4) does not loop.
    bare = genes.from_genes(2, [(0, 0.0, 1.0, "sigmoid", "sum")], [(0, -1, 0, 1.0, True)], max_nodes=4, max_conns=2)
    assert neat_draw.layout(bare, 1).column == {-1: 0, -2: 0, 0: 1}
    looped = dict(HAND, conns=HAND["conns"].copy())
    looped["conns"][1] = (7, 4, 3, 1.0, 1.0)
    column = neat_draw.layout(genes.sort_genome(looped), 1).column
    assert (column[3], column[4], column[0]) == (2, 1, 3)      # 3 is placed first, so its edge from 4 counts


def test_draw_writes_a_png(tmp_path):
    pytest.importorskip("matplotlib")
    path = str(tmp_path / "net.png")
    shape = neat_draw.draw(HAND, path, num_outputs=1, input_names=["x", "y"], output_names=["xor"])
    assert shape.depth == 3
    with open(path, "rb") as file:
        assert file.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_wann_champion_is_reported_with_every_nodes_activation(monkeypatch, tmp_path):
    from evojax_rl import report
    mixed = genes.from_genes(2, [(0, 0.0, 1.0, "tanh", "sum"), (3, 0.0, 1.0, "sin", "sum"),
                                 (4, 0.0, 1.0, "gauss", "sum"), (5, 0.0, 1.0, "abs", "sum")],
                             [(0, -1, 0, 1.0, True), (2, -1, 3, 1.0, True), (3, 3, 4, 1.0, True), (4, 4, 0, 1.0, True),
                              (5, -2, 4, 1.0, True), (6, 5, 0, 1.0, True)], max_nodes=8, max_conns=10)
    assert neat_draw.describe_activations(mixed, 1) == "hidden 3 sin, 4 gauss, 5 abs; out 0 tanh"
    monkeypatch.setattr(report, "champion", lambda run_dir: (mixed, 1, 7))
    run = [{"config": {"seed": 2}, "dir": str(tmp_path)}]
    (wann,) = report._networks(("cartpole_swingup", "jax", "wann"), run, str(tmp_path), plots=False)
    assert wann.startswith("cartpole_swingup (jax), wann, seed 2: champion after generation 7, 3 hidden nodes, "
                           "6 enabled connections of 6; activations: hidden 3 sin, 4 gauss, 5 abs; out 0 tanh")
    (neat,) = report._networks(("cartpole_swingup", "jax", "neat"), run, str(tmp_path), plots=False)
    assert "activations" not in neat
    pytest.importorskip("matplotlib")
    drawn = []
    monkeypatch.setattr(neat_draw, "draw", lambda *args, **kwargs: drawn.append(kwargs["activations"]))
    report._networks(("cartpole_swingup", "jax", "wann"), run, str(tmp_path), plots=True)
    report._networks(("cartpole_swingup", "jax", "neat"), run, str(tmp_path), plots=True)
    assert drawn == [True, False]
