"""The one typed config: keys, checks, flags and fingerprints derive from its fields, and run directories
written by earlier code (tests/fixtures/runs_v0, made at 0890143) still resume bitwise."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil

import jax
import pytest

from evojax_rl import checkpoint, config, rundir, runner
from evojax_rl.cli import build_parser, main
from evojax_rl.rollout import RolloutConfig

FIXTURES = os.path.join(os.path.dirname(__file__), "fixtures", "runs_v0")


def metrics(path):
    lines = rundir.read_metrics(path)
    for line in lines:
        line.pop("wall_seconds")
    return lines


@pytest.mark.parametrize("name, seed_dirs", [("single_g2", None), ("sweep_g2", ("seed_0", "seed_1"))])
def test_run_directories_of_earlier_code_resume_bitwise(tmp_path, name, seed_dirs):
    run_dir = str(tmp_path / name)
    shutil.copytree(os.path.join(FIXTURES, name), run_dir)
    runner.train(None, run_dir, resume=True, generations=4, log=lambda line: None)
    if seed_dirs is None:
        assert metrics(os.path.join(run_dir, "metrics.jsonl")) == \
            metrics(os.path.join(FIXTURES, "single_g4_metrics.jsonl"))
    else:
        for seed_dir in seed_dirs:
            assert metrics(os.path.join(run_dir, seed_dir, "metrics.jsonl")) == \
                metrics(os.path.join(FIXTURES, f"sweep_g4_{seed_dir}_metrics.jsonl"))
    # The resumed run's checkpoint carries today's fingerprint: its identity omits keys at their defaults.
    recorded = config.resolve(rundir.read_record(run_dir)["config"])
    meta = checkpoint.read_metadata(os.path.join(run_dir, "checkpoint.msgpack"))
    assert meta["config_fingerprint"] == checkpoint.config_fingerprint(config.identity(recorded))
    assert config.identity(recorded)["keys"]["sigma"] == 0.5      # earlier code always set it


def test_a_checkpoint_of_another_config_is_refused(tmp_path):
    run_dir = str(tmp_path / "run")
    shutil.copytree(os.path.join(FIXTURES, "single_g2"), run_dir)
    path = os.path.join(run_dir, "config.json")
    with open(path) as file:
        record = json.load(file)
    record["config"]["sigma"] = 0.25
    with open(path, "w") as file:
        json.dump(record, file)
    with pytest.raises(checkpoint.CheckpointError, match="written by a run with another configuration"):
        runner.train(None, run_dir, resume=True, generations=4, log=lambda line: None)


def test_identity_leaves_out_defaults_and_non_identity_keys():
    base = config.resolve({"task": "cartpole"})
    assert config.identity(base) == {"identity_version": 2, "keys": {"task": "cartpole"}}
    longer = config.resolve({"task": "cartpole", "generations": 50, "seeds_per_call": 2})
    assert config.identity(longer) == config.identity(base)
    crn = config.resolve({"task": "cartpole", "common_random_numbers": True})
    assert config.identity(crn)["keys"] == {"task": "cartpole", "common_random_numbers": True}
    # No run of the earlier code had common random numbers or left sigma to the solver: no legacy identity.
    assert config.legacy_identity(crn) is None and config.legacy_identity(base) is None
    legacy = config.legacy_identity(config.resolve({"task": "cartpole", "sigma": 0.5}))
    assert legacy["sigma"] == 0.5 and "policy" not in legacy and "generations" not in legacy


def test_every_key_is_a_flag_and_a_config_file_key():
    entries = {entry["key"]: entry for entry in config.flags()}
    assert set(entries) == set(config.KEYS) - set(config.TABLE_KEYS)   # tables: --set KEY.NAME=VALUE
    assert entries["pop_size"]["flag"] == "--pop-size" and entries["pop_size"]["kind"] is int
    assert entries["common_random_numbers"]["kind"] is bool and entries["hidden"]["kind"] == "ints"
    parser = build_parser()
    args = parser.parse_args(["train", "--common-random-numbers", "--no-normalize-obs", "--episode-length", "50"])
    assert args.common_random_numbers is True and args.normalize_obs is False and args.episode_length == 50
    assert set(config.ROLLOUT_KEYS) == {field.name for field in dataclasses.fields(RolloutConfig)}


def test_unset_sigma_is_the_solvers_own_default():
    for solver, sigma in (("openai_es", 0.1), ("simple_ga", 0.1), ("pepg", 0.1)):
        _, _, built = runner.build({"task": "cartpole", "solver": solver, "pop_size": 8, "hidden": [4]})
        state = built.init(jax.random.PRNGKey(0), {"w": jax.numpy.zeros(3)})
        assert float(jax.numpy.mean(state.sigma)) == pytest.approx(sigma)
    _, _, built = runner.build({"task": "cartpole", "solver": "openai_es", "pop_size": 8, "sigma": 0.3})
    assert float(built.init(jax.random.PRNGKey(0), {"w": jax.numpy.zeros(3)}).sigma) == pytest.approx(0.3)


def test_values_are_checked_naming_the_key_or_the_flag():
    with pytest.raises(ValueError, match=r"sigma must be a finite number > 0 \(or absent for the solver's own\), "
                                         r"got -1"):
        config.resolve({"sigma": -1})
    with pytest.raises(ValueError, match=r"--sigma must be a finite number > 0"):
        config.resolve({"sigma": -1}, names=config.Names(flags={"sigma"}))
    with pytest.raises(ValueError, match="common_random_numbers must be true or false, got 'yes'"):
        config.resolve({"common_random_numbers": "yes"})
    with pytest.raises(ValueError, match=r"block_size 3 must divide the batch of 32 episodes \(pop_size 32 x "):
        config.resolve({"block_size": 3})
    with pytest.raises(ValueError, match=r"episodes_per_candidate must be an int >= 1, got 0"):
        RolloutConfig(episodes_per_candidate=0)
    with pytest.raises(TypeError, match="unknown rollout setting 'episode_lenght'.*did you mean 'episode_length'"):
        RolloutConfig().replace(episode_lenght=5)


def test_set_sits_between_the_config_file_and_the_flags(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text('task = "cartpole"\nsolver = "openai_es"\npop_size = 8\nhidden = [4]\ngenerations = 1\n'
                    'eval_every = 1\neval_episodes = 2\n[solver_options]\nlearning_rate = 0.5\n')
    run_dir = str(tmp_path / "run")
    assert main(["train", "--config", str(path), "--set", "pop_size=6", "--set", "solver_options.weight_decay=0.5",
                 "--set", "common_random_numbers=true", "--pop-size", "4", "--out", run_dir]) == 0
    recorded = rundir.read_record(run_dir)["config"]
    assert recorded["pop_size"] == 4 and recorded["common_random_numbers"] is True
    assert recorded["solver_options"] == {"learning_rate": 0.5, "weight_decay": 0.5}
    with pytest.raises(SystemExit, match=r"--resume .* continues the run as its config.json says; --set, "
                                         r"--common-random-numbers cannot change it"):
        main(["train", "--resume", run_dir, "--set", "sigma=1", "--common-random-numbers"])
    with pytest.raises(SystemExit, match=r"--set takes KEY=VALUE"):
        main(["train", "--set", "sigma"])


def test_unset_normalisation_is_the_solvers_choice():
    from types import SimpleNamespace

    from evojax_rl.evolve import with_solver

    asks_off = SimpleNamespace(name="ars", normalize_obs=False)
    no_view = SimpleNamespace(name="openai_es", normalize_obs=None)
    assert with_solver(RolloutConfig(), asks_off).normalize_obs is False
    assert with_solver(RolloutConfig(), no_view).normalize_obs is True
    assert with_solver(RolloutConfig(normalize_obs=False), no_view).normalize_obs is False
    with pytest.raises(ValueError, match=r"ars: this solver requires normalize_obs=False .* but normalize_obs=True "
                                         r"was given; leave normalize_obs unset"):
        with_solver(RolloutConfig(normalize_obs=True), asks_off)
    # Through the config: ARS's V1 runs without normalisation, and the generation is built accordingly.
    from evojax_rl import runner
    prepared = runner.prepare({"task": "cartpole", "solver": "ars", "pop_size": 8, "hidden": [4],
                               "solver_options": {"variant": "V1"}})
    assert prepared.rollout.normalize_obs is False
    with pytest.raises(ValueError, match="ars: this solver requires normalize_obs=False"):
        runner.prepare({"task": "cartpole", "solver": "ars", "pop_size": 8, "hidden": [4], "normalize_obs": True,
                        "solver_options": {"variant": "V1"}})


def test_an_earlier_ars_run_without_normalisation_migrates_to_v1():
    """The earlier code ran ARS's step with normalisation as a separate key; a record with it off ran V1, which
    the default variant (V2, which normalises) would now refuse on resume."""
    with open(os.path.join(FIXTURES, "single_g2", "config.json")) as file:
        earlier = json.load(file)["config"]
    record = {**earlier, "solver": "ars", "normalize_obs": False}
    assert config.is_legacy_record(record) and not config.is_legacy_record(config.resolve({}).to_dict())
    assert config.from_record(record).solver_options == {"variant": "V1"}
    assert config.from_record({**record, "solver_options": {"top_directions": 2}}).solver_options == {
        "top_directions": 2, "variant": "V1-t"}
    assert config.from_record({**record, "normalize_obs": True}).solver_options == {}      # V2: the default
    prepared = runner.prepare(config.from_record(record))
    assert prepared.rollout.normalize_obs is False
    # Its checkpoint was fingerprinted from the record as written, without the variant the migration adds.
    legacy = config.identities(config.from_record(record), record)[1]
    assert legacy["solver_options"] == {} and legacy["normalize_obs"] is False
