"""experiments/episode_breakdown.py: a saved centre's episodes, each one's length and reward terms, whose sum
is the episode's return; bad arguments are refused naming the flag."""

from __future__ import annotations

import pathlib
import sys

import pytest
import experiment_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
# brax ant on spring, 20-step episodes: a task with reward terms that compiles in seconds on a CPU.
SETTINGS = ["backend=spring", "episode_length=20"]
if str(EXPERIMENTS) not in sys.path:   # episode_breakdown imports train_to_target as a sibling module
    sys.path.insert(0, str(EXPERIMENTS))


load = experiment_scripts.load


@pytest.fixture(scope="module")
def saved_state(tmp_path_factory):
    """The ant config's starting state (the zero-start linear policy) saved as train_to_target.py saves one."""
    from evojax_rl import checkpoint

    script = load("train_to_target")
    config = script.load_config(script.DEFAULT_CONFIG, {}, script.parse_settings(SETTINGS))
    run = script.build_ours(config, 0, False)
    path = tmp_path_factory.mktemp("state") / "ours_seed0.msgpack"
    checkpoint.save(path, run.carry, generation=0, config=script.run_identity("ours", 0, 6000.0, False, config),
                    extra={"curve": []})
    return str(path)


def rows(out: str) -> list[dict[str, float]]:
    lines = [line for line in out.splitlines() if line.startswith("| ")]
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    return [dict(zip(header, (float(cell) for cell in line.strip("|").split("|")))) for line in lines[2:]]


def test_every_episode_is_its_reward_terms(saved_state, capsys):
    breakdown = load("episode_breakdown")
    args = ["--state", saved_state, "--episodes", "3"] + [item for s in SETTINGS for item in ("--set", s)]
    assert breakdown.main(args) == 0
    out = capsys.readouterr().out
    table = rows(out)
    assert [row["episode"] for row in table] == [0, 1, 2]
    terms = ("reward_contact", "reward_ctrl", "reward_forward", "reward_survive")
    for row in table:
        assert set(terms) <= set(row) and 1 <= row["length"] <= 20
        # brax's ant reward is exactly these terms; the table rounds each to 0.1.
        assert abs(row["return"] - sum(row[t] for t in terms)) <= 0.25
        # The zero policy outputs zero actions: no control cost, and the survival bonus of 1 per step alive.
        assert row["mean_abs_action"] == 0.0 and row["reward_ctrl"] == 0.0 and row["reward_survive"] == row["length"]
        assert 0.0 < row["end_height"] < 2.0   # the torso, metres above the floor
    assert "centre after generation 0, 3 episodes of up to 20 steps, ant (spring)" in out
    assert "episodes ended early" in out


def test_bad_arguments_name_the_flag(saved_state, tmp_path, capsys):
    breakdown = load("episode_breakdown")
    with pytest.raises(SystemExit):
        breakdown.main(["--state", saved_state, "--episodes", "0"])
    assert "--episodes must be >= 1, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        breakdown.main(["--state", str(tmp_path / "missing.msgpack")])
    assert "--state: no file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        breakdown.main(["--state", saved_state, "--set", "sigma"])
    assert "--set takes KEY=VALUE" in capsys.readouterr().err
