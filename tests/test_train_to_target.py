"""experiments/train_to_target.py: runs stop at the first evaluation at the target, or run their generations
out; the table and the JSON say which; configs it cannot compare are refused naming the key."""

from __future__ import annotations

import contextlib
import io
import json
import os
import pathlib
import subprocess
import sys
import traceback
from typing import NamedTuple
from unittest import mock

import pytest
import experiment_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = str(ROOT / "experiments" / "train_to_target.py")
CONFIGS = ROOT / "experiments" / "configs"
# brax inverted_pendulum on spring, 20-step episodes: the cheapest brax program to compile on a CPU.
TINY = ["--config", str(CONFIGS / "inverted_pendulum_openai_es.toml"), "--backend", "spring", "--pop-size", "16",
        "--episode-length", "20", "--eval-every", "2", "--eval-episodes", "4", "--seeds", "0"]


class Done(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


def run(*flags, workers="in-process", fresh=False):
    """The script's main in this process. Its runs, a worker process each for a user, run here too unless
    ``workers="processes"`` (see :class:`InProcess`): one test keeps the real launch, the others pay no
    interpreter start, jax and brax import and compilation per run. ``fresh``: the runs are built again
    (and remembered), so that their wall times include the build, as a user's do."""
    script = script_module()
    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        for context in (contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), contextlib.chdir(ROOT)):
            stack.enter_context(context)
        if workers == "in-process":
            stack.enter_context(mock.patch.object(script, "subprocess", InProcess))
            for name in ("build_ours", "build_evosax"):
                stack.enter_context(mock.patch.object(script, name, built_once(getattr(script, name), fresh)))
        else:
            assert workers == "processes", workers
        try:
            code = script.main(list(flags))
        except SystemExit as exit:        # argparse's errors
            code = exit.code if isinstance(exit.code, int) else 1
    return Done(code, out.getvalue(), err.getvalue())


class InProcess:
    """The script's ``subprocess`` while :func:`run` keeps the workers in this process: ``run`` calls the
    worker command's main here and returns what its process would (stdout and stderr captured; an exception
    is exit 1, its traceback on stderr; argparse's exit its code). The worker still stops itself at its
    ``--worker-deadline``; the kill at ``timeout`` is the real launch's, which no test here reaches."""

    TimeoutExpired = subprocess.TimeoutExpired

    @staticmethod
    def run(command, *, capture_output, text, timeout, env):
        assert command[:2] == [sys.executable, SCRIPT] and "--worker" in command and capture_output and text
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = script_module().main(command[2:])
            except SystemExit as exit:
                code = exit.code if isinstance(exit.code, int) else 1
            except Exception:
                traceback.print_exc()
                code = 1
        return subprocess.CompletedProcess(command, code, out.getvalue(), err.getvalue())


_BUILT: dict = {}


def built_once(build, fresh=False):
    """The script's ``build_ours`` or ``build_evosax``, each run built once for the workers in this process: a
    built run is a pure function of its config, seed and (ours) common random numbers — evosax's ``probe`` is
    our task built from the same config — whose carry starts at generation 0 (advancing or scoring it makes new
    carries), so a worker given one built before draws the numbers a fresh build would, without tracing and
    compiling its programs again. The key leaves out the config's ``generations`` (how many chunks ``_loop``
    runs), which neither build reads. ``fresh``: built again all the same, and remembered."""
    def remembered(config, seed, crn_or_probe):
        key = (build.__name__, json.dumps({k: v for k, v in config.items() if k != "generations"}, sort_keys=True),
               seed, crn_or_probe if build.__name__ == "build_ours" else None)
        if fresh or key not in _BUILT:
            _BUILT[key] = build(config, seed, crn_or_probe)
        return _BUILT[key]

    return remembered


def numbers(curve: list[dict]) -> list[tuple]:
    """What a continued or branched run must reproduce bit for bit: all but the wall times."""
    return [(p["generation"], p["env_steps"], p["mean"], p["std"]) for p in curve]


def table_row(out: str, impl: str) -> list[str]:
    rows = [line for line in out.splitlines() if line.startswith(f"| {impl} |")]
    assert len(rows) == 1, out
    return [cell.strip() for cell in rows[0].strip("|").split("|")]


def test_a_reachable_target_stops_the_run_at_its_first_evaluation(tmp_path):
    # Every inverted_pendulum return is >= 0, so the first evaluation (after eval_every = 2 generations) reaches 0.
    # Built afresh: the wall time to the target includes the build (the first test compiles it anyway).
    state = str(tmp_path / "state")
    done = run(*TINY, "--target", "0", "--peers", "ours", "--state-dir", state, "--json", str(tmp_path / "runs.json"),
               fresh=True)
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((tmp_path / "runs.json").read_text())["runs"][0]
    assert record["impl"] == "ours" and record["seed"] == 0 and record["processes"] == 1
    assert [point["generation"] for point in record["curve"]] == [2]
    reached = record["reached"]
    assert reached == record["curve"][0] and reached["mean"] >= 0 and reached["env_steps"] > 0 and reached["wall_s"] > 0
    assert "[ours seed 0] reached" in done.stdout
    row = table_row(done.stdout, "ours")
    assert row[1] == "1/1" and row[3] == "2" and row[-1] == "2"
    # Started again on its state, a finished run reports its record and trains no further.
    again = run(*TINY, "--target", "0", "--peers", "ours", "--state-dir", state, "--json", str(tmp_path / "again.json"))
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads((tmp_path / "again.json").read_text())["runs"][0] == record


@pytest.fixture(scope="module")
def four_generations(tmp_path_factory):
    """An uninterrupted run of 4 generations (2 chunks) that cannot reach its target."""
    path = tmp_path_factory.mktemp("whole") / "runs.json"
    done = run(*TINY, "--target", "1e9", "--max-generations", "4", "--peers", "ours", "--json", str(path))
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(path.read_text())["runs"][0], done.stdout


def test_an_unreachable_target_runs_the_generations_out(four_generations):
    record, out = four_generations
    assert record["reached"] is None and record["processes"] == 1
    curve = record["curve"]
    assert [point["generation"] for point in curve] == [2, 4]
    assert curve[1]["env_steps"] > curve[0]["env_steps"] > 0 and curve[1]["wall_s"] >= curve[0]["wall_s"]
    assert all(0 <= point["mean"] <= 20 for point in curve)   # at most one reward per step of 20
    row = table_row(out, "ours")
    assert row[1] == "0/1" and row[2] == "—" and row[-1] == "4"
    assert "[ours seed 0] not reached: last" in out and "(stopped: generations)" in out
    assert "; survival bonus 0; target 1000000000.0" in out and record["stopped"] == "generations"


def test_a_run_continued_from_its_state_gives_the_uninterrupted_numbers(four_generations, tmp_path):
    whole, _ = four_generations
    state = str(tmp_path / "state")
    first = run(*TINY, "--target", "1e9", "--max-generations", "2", "--peers", "ours", "--state-dir", state)
    assert first.returncode == 0, first.stderr[-3000:]
    assert os.path.exists(os.path.join(state, "ours_seed0.msgpack"))
    # A run branched from the 2-generation state takes its carry as it stands: under the same settings it
    # draws the uninterrupted numbers too, and its record says where it forked.
    branched = run(*TINY, "--target", "1e9", "--max-generations", "4", "--peers", "ours", "--state-dir",
                   str(tmp_path / "variant"), "--branch-from", state, "--json", str(tmp_path / "branch.json"))
    assert branched.returncode == 0, branched.stderr[-3000:]
    record = json.loads((tmp_path / "branch.json").read_text())["runs"][0]
    assert numbers(record["curve"]) == numbers(whole["curve"])   # bitwise
    assert record["branched_from"] == {"state": os.path.join(state, "ours_seed0.msgpack"), "generation": 2}
    assert f"(from generation 2 of {os.path.join(state, 'ours_seed0.msgpack')})" in branched.stdout
    # A variant (another sigma: its fingerprint differs) forks from the same point: the shared generation is
    # copied, the next one is its own. The one run through the real launch: a worker process (the script's
    # command line and environment), its record read from its stdout. (Sigma is the solver state's, so the
    # variant runs the programs compiled above; a variant compiling its own is the slow
    # test_a_variant_with_programs_of_its_own_forks_from_the_same_point.)
    variant = run(*TINY, "--target", "1e9", "--max-generations", "4", "--peers", "ours", "--set", "sigma=0.3",
                  "--state-dir", str(tmp_path / "sigma03"), "--branch-from", state,
                  "--json", str(tmp_path / "variant.json"), workers="processes")
    assert variant.returncode == 0, variant.stderr[-3000:]
    curve = json.loads((tmp_path / "variant.json").read_text())["runs"][0]["curve"]
    assert numbers(curve)[0] == numbers(whole["curve"])[0] and [p["generation"] for p in curve] == [2, 4]
    missing = run(*TINY, "--target", "1", "--branch-from", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and f"--branch-from {tmp_path / 'nowhere'} holds no state for ours seed 0" \
        in missing.stderr, missing.stderr[-2000:]
    done = run(*TINY, "--target", "1e9", "--max-generations", "4", "--peers", "ours", "--state-dir", state,
               "--json", str(tmp_path / "runs.json"))
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((tmp_path / "runs.json").read_text())["runs"][0]
    assert record["processes"] == 2
    assert numbers(record["curve"]) == numbers(whole["curve"])   # bitwise: the same floats
    # Another target is another run: its state is refused, naming the reason, and left as it was.
    before = open(os.path.join(state, "ours_seed0.msgpack"), "rb").read()
    other = run(*TINY, "--target", "5", "--max-generations", "4", "--peers", "ours", "--state-dir", state)
    assert "[ours seed 0] exit 1" in other.stdout and "another configuration" in other.stdout
    assert open(os.path.join(state, "ours_seed0.msgpack"), "rb").read() == before


@pytest.mark.slow
def test_a_variant_with_programs_of_its_own_forks_from_the_same_point(four_generations, tmp_path):
    """Behind -m slow: a decaying step size and a survival bonus make the variant's generation another
    program to compile (~15 s on a 2-core CPU); the default suite's variant changes sigma only
    (test_a_run_continued_from_its_state_gives_the_uninterrupted_numbers)."""
    whole, _ = four_generations
    state = str(tmp_path / "state")
    first = run(*TINY, "--target", "1e9", "--max-generations", "2", "--peers", "ours", "--state-dir", state)
    assert first.returncode == 0, first.stderr[-3000:]
    variant = run(*TINY, "--target", "1e9", "--max-generations", "4", "--peers", "ours", "--set", "sigma=0.3",
                  "--set", "solver_options.learning_rate_decay=0.99", "--survival-bonus", "0.5",
                  "--state-dir", str(tmp_path / "sigma03"), "--branch-from", state,
                  "--json", str(tmp_path / "variant.json"))
    assert variant.returncode == 0, variant.stderr[-3000:]
    record = json.loads((tmp_path / "variant.json").read_text())["runs"][0]
    assert numbers(record["curve"])[0] == numbers(whole["curve"])[0]
    assert [p["generation"] for p in record["curve"]] == [2, 4] and record["branched_from"]["generation"] == 2


EVOSAX_FLAGS = [*TINY, "--target", "0", "--peers", "evosax", "--set", "solver_options.learning_rate_decay=0.9",
                "--set", "solver_options.learning_rate_limit=0.001"]


@pytest.mark.slow
def test_evosax_runs_the_same_protocol(tmp_path):
    """Behind -m slow: evosax's generation and evaluation are two more programs to compile (~40 s on a 2-core
    CPU). The default suite builds evosax's side from the same flags and reports its state
    (test_evosax_side_builds_from_the_flags_and_reports_its_state)."""
    pytest.importorskip("evosax")
    # A decaying step size maps onto evosax's optax optimiser too (the same schedule function).
    done = run(*EVOSAX_FLAGS, "--json", str(tmp_path / "runs.json"))
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((tmp_path / "runs.json").read_text())["runs"][0]
    assert record["impl"] == "evosax" and [p["generation"] for p in record["curve"]] == [2]
    # evosax runs every episode to its full length: pop x generations x episode length steps.
    assert record["reached"]["env_steps"] == 16 * 2 * 20
    assert table_row(done.stdout, "evosax")[1] == "1/1"


def test_evosax_side_builds_from_the_flags_and_reports_its_state(tmp_path):
    """The worker builds evosax's side from the protocol's flags (the decaying step size mapped onto its optax
    optimiser), takes a state of that side's structure from --state-dir, and the table reports it; running
    its generations is the slow test_evosax_runs_the_same_protocol's."""
    pytest.importorskip("evosax")
    from evojax_rl import checkpoint, runner

    script = script_module()
    config = script.load_config(str(CONFIGS / "inverted_pendulum_openai_es.toml"), {
        "backend": "spring", "pop_size": 16, "episode_length": 20, "eval_every": 2, "eval_episodes": 4},
        script.parse_settings(["solver_options.learning_rate_decay=0.9", "solver_options.learning_rate_limit=0.001"]))
    carry = built_once(script.build_evosax)(config, 0, runner.build(config)[0]).carry
    point = {"generation": 2, "wall_s": 12.5, "env_steps": 16 * 2 * 20, "mean": 7.0, "std": 1.0}
    checkpoint.save(tmp_path / "evosax_seed0.msgpack", carry, generation=2,
                    config=script.run_identity("evosax", 0, 0.0, False, config),
                    extra={"curve": [point], "env_steps": point["env_steps"], "wall_s": 12.5, "processes": 1,
                           "reached": point, "device": "cpu", "branched_from": None})
    done = run(*EVOSAX_FLAGS, "--state-dir", str(tmp_path), "--json", str(tmp_path / "runs.json"))
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((tmp_path / "runs.json").read_text())["runs"][0]
    assert record["impl"] == "evosax" and record["curve"] == [point] and record["stopped"] == "target"
    assert "[evosax seed 0] reached 7.0 at generation 2, 12 s" in done.stdout
    row = table_row(done.stdout, "evosax")
    assert row[1] == "1/1" and row[3] == "2" and row[4] == "640"


@pytest.mark.parametrize("flags, message", [
    (["--config", str(CONFIGS / "cartpole_cma_es.toml")],
     "solver 'cma_es'; train_to_target compares openai_es with evosax's Open_ES, so the config's solver must be "
     "openai_es"),
    (["--config", str(CONFIGS / "cartpole_openai_es.toml")],
     "task 'cartpole' is not a brax environment; evosax's BraxProblem needs one"),
    (["--peers", "ours,pycma"], "unknown peer 'pycma' in --peers; choose from ours, evosax"),
    (["--time-limit", "0"], "--time-limit must be > 0 seconds, got 0.0"),
    (["--seeds", "3-1"], "seeds must look like 0-9 or 0,3,5, got '3-1'"),
    (["--survival-bonus", "nan"], "survival_bonus must be a finite number (the reward per alive step"),
])
def test_refuses_what_it_cannot_compare_naming_the_flag(flags, message):
    done = run("--target", "1", *flags)
    assert done.returncode == 2 and message in done.stderr, done.stderr[-2000:]


def test_solver_options_without_an_evosax_counterpart_are_refused(tmp_path):
    config = tmp_path / "ant.toml"
    config.write_text('task = "ant"\nsolver = "openai_es"\n[solver_options]\nantithetic = false\n')
    done = run("--target", "1", "--config", str(config))
    assert done.returncode == 2, done.stderr[-2000:]
    assert "solver_options antithetic have no evosax counterpart here; allowed: learning_rate, " \
           "learning_rate_decay, learning_rate_limit, sigma_decay, sigma_limit, weight_decay" in done.stderr


def script_module():
    """The script as a module (one for the whole test process), for :func:`run` and its pieces that need no
    process of their own."""
    return experiment_scripts.load("train_to_target")


def test_evosax_alive_steps_count_up_to_the_first_done_only():
    script = script_module()
    # Two candidates x two rollouts x six steps; after a done the environment resets itself (later flags vary).
    done = [[[0, 0, 1, 0, 1, 1], [0, 0, 0, 0, 0, 0]],
            [[1, 0, 0, 0, 0, 0], [0, 1, 0, 1, 0, 0]]]
    assert script.alive_steps(done).tolist() == [(3 + 6) / 2, (1 + 2) / 2]


def fake_run(script, seconds_per_chunk):
    """A Run whose chunks only sleep: _loop's stopping rules without compiling anything."""
    import time

    import numpy as np

    def advance(carry, generation):
        time.sleep(seconds_per_chunk)
        return carry + 1, 10

    return script.Run(0, advance, lambda carry, generation: np.array([float(carry)]), lambda: 0)


def test_a_run_stops_before_its_deadline_and_says_why():
    import time

    script = script_module()
    config = {"generations": 20, "eval_every": 1}
    whole = script._loop(fake_run(script, 0.0), config, 1e9, 1e9, time.perf_counter(), None, {})
    assert whole["stopped"] == "generations" and len(whole["curve"]) == 20
    # Chunks of 0.3 s and a deadline 0.75 s away: another chunk after the second would end past it.
    cut = script._loop(fake_run(script, 0.3), config, 1e9, 1e9, time.perf_counter(), None, {},
                       deadline=time.time() + 0.75)
    assert cut["stopped"] == "deadline" and 1 <= len(cut["curve"]) <= 2
    timed = script._loop(fake_run(script, 0.0), config, 1e9, 0.0, time.perf_counter(), None, {})
    assert timed["stopped"] == "time limit" and len(timed["curve"]) == 1
    reached = script._loop(fake_run(script, 0.0), config, 3.0, 1e9, time.perf_counter(), None, {})
    assert reached["stopped"] == "target" and reached["reached"]["generation"] == 3


def test_a_killed_run_reports_the_curve_it_saved(tmp_path):
    from evojax_rl import checkpoint

    script = script_module()
    curve = [{"generation": 10, "wall_s": 60.0, "env_steps": 1000, "mean": 53.2, "std": 4.0},
             {"generation": 20, "wall_s": 83.3, "env_steps": 2000, "mean": 567.6, "std": 9.0}]
    checkpoint.save(tmp_path / "ours_seed0.msgpack", {"x": 1.0}, generation=20, config={}, extra={
        "curve": curve, "env_steps": 2000, "wall_s": 83.3, "processes": 1, "reached": None, "device": "cpu"})
    record = {"impl": "ours", "seed": 0, "error": "killed after 520 s",
              **script.saved_progress(str(tmp_path), "ours", 0)}
    assert record["curve"] == curve and record["reached"] is None and record["processes"] == 1
    assert script.outcome(record) == ("killed after 520 s; saved: not reached: last 567.6 at generation 20, 83 s")
    row = script.summarize("ours", [record], 6000.0)
    assert row == "| ours | 0/1 | — | — | — | 567.6 ± 0.0 | 567.6 | 20 (killed after 520 s) |"
    assert script.saved_progress(str(tmp_path), "ours", 1) == {} and script.saved_progress(None, "ours", 0) == {}


def test_set_overrides_one_key_or_one_solver_option():
    script = script_module()
    settings = script.parse_settings(["sigma=0.07", "solver_options.learning_rate=0.03", "hidden=[8, 8]",
                                      'backend="spring"', "task=ant"])
    assert settings == {"sigma": 0.07, "solver_options": {"learning_rate": 0.03}, "hidden": [8, 8],
                        "backend": "spring", "task": "ant"}
    path = str(CONFIGS / "ant_openai_es.toml")          # four solver options: the other three are kept
    base = script.load_config(path, {})
    assert len(base["solver_options"]) == 4
    config = script.load_config(path, {"pop_size": 32}, script.parse_settings(
        ["sigma=0.07", "solver_options.learning_rate=0.03", "pop_size=8"]))
    assert config["sigma"] == 0.07 and config["pop_size"] == 32          # the dedicated flag comes last
    assert config["solver_options"] == {**base["solver_options"], "learning_rate": 0.03}
    for bad, message in (("sigma", "--set takes KEY=VALUE"),
                         ("policy.x=1", "only solver_options.NAME and env_options.NAME take a dotted key")):
        with pytest.raises(ValueError, match=message):
            script.parse_settings([bad])


@pytest.mark.parametrize("items, message", [
    (["pop=8"], "unknown config key 'pop'"),
    (["solver_options.antithetic=false"], "solver_options antithetic have no evosax counterpart here"),
    (["policy=gru", "hidden=[8]"], "policy 'gru'; evosax's side here is an MLP (or a zero-start linear policy) "
     "maximising the return, so policy must be one of: mlp, linear"),
    (["fitness=discounted"], "fitness 'discounted'; evosax's side here is an MLP (or a zero-start linear policy) "
     "maximising the return, so fitness must be one of: return"),
])
def test_set_is_checked_like_the_config_file(items, message):
    done = run("--target", "1", *[flag for item in items for flag in ("--set", item)])
    assert done.returncode == 2 and message in done.stderr, done.stderr[-2000:]


def test_states_saved_before_later_config_keys_still_continue():
    """A state's identity holds the config's keys away from their defaults, so keys added later (at their
    defaults) leave it alone; states saved by the code before evojax_rl.config match its legacy form."""
    from evojax_rl import checkpoint

    script = script_module()
    config = script.load_config(str(CONFIGS / "halfcheetah_openai_es.toml"), {})   # an MLP: later keys at defaults
    now, before = script.run_identities("ours", 0, 6000.0, False, config)
    assert "discount" not in now["config"]["keys"] and "common_random_numbers" not in now["config"]["keys"]
    # The earlier form: the whole flat config less the generation total and the keys it added later, at defaults.
    assert {"pop_size", "sigma", "episode_length", "seeds_per_call"} <= set(before["config"])
    assert not {"policy", "fitness", "discount", "generations", "common_random_numbers"} & set(before["config"])
    shifted = script.run_identity("ours", 0, 6000.0, False, {**config, "survival_bonus": 1.0})
    assert checkpoint.config_fingerprint(shifted) != checkpoint.config_fingerprint(now)
    # The ant config names a key away from its default (policy = "linear"): it is part of the identity.
    ant = script.load_config(script.DEFAULT_CONFIG, {})
    assert script.run_identity("ours", 0, 6000.0, False, ant)["config"]["keys"]["policy"] == "linear"


def test_a_linear_policy_starts_at_zero_on_both_sides():
    """policy = "linear" maps onto evosax's MLP without hidden layers; ARS's zero start must hold on both sides,
    or the two would start from different policies."""
    pytest.importorskip("evosax")
    import numpy as np

    from evojax_rl import runner

    script = script_module()
    config = script.load_config(str(CONFIGS / "inverted_pendulum_openai_es.toml"), {"backend": "spring"},
                                script.parse_settings(['policy="linear"', "hidden=[]"]))
    probe, _, solver = runner.build(config)
    centre = jax_leaves(solver.center(script.build_ours(config, 0, False).carry.solver_state))
    assert [leaf.shape for leaf in centre] == [(1,), (4, 1)] and all(not np.any(leaf) for leaf in centre)
    es_state = script.build_evosax(config, 0, probe).carry[0]
    assert np.asarray(es_state.mean).shape == (5,) and not np.any(np.asarray(es_state.mean))


def test_an_output_layer_started_at_zero_is_so_on_both_sides():
    """output_init_scale = 0: ours and evosax's MLPs both start at the zero policy, hidden layers random."""
    pytest.importorskip("evosax")
    import numpy as np

    from evojax_rl import runner

    script = script_module()
    config = script.load_config(str(CONFIGS / "inverted_pendulum_openai_es.toml"), {"backend": "spring"},
                                script.parse_settings(["hidden=[8]", "output_init_scale=0"]))
    probe, _, solver = runner.build(config)
    ours = solver.center(script.build_ours(config, 0, False).carry.solver_state)["layers"]
    assert not np.any(np.asarray(ours[1]["w"])) and np.any(np.asarray(ours[0]["w"]))
    es = script.build_evosax(config, 0, probe)
    mean = np.asarray(es.carry[0].mean)
    # evosax ravels {Dense_0: {bias [8], kernel [4, 8]}, Dense_1: {bias [1], kernel [8, 1]}} in key order.
    assert mean.shape == (8 + 32 + 1 + 8,)
    assert np.any(mean[8:40]) and not np.any(mean[40:])


def jax_leaves(tree):
    import jax
    return jax.tree_util.tree_leaves(tree)


def test_a_branch_takes_sigma_from_its_own_schedule():
    """The carried mean and moments stay; sigma becomes the variant's max(sigma * decay^g, limit), as evosax's
    side computes its std from the schedule."""
    script = script_module()
    config = script.load_config(str(CONFIGS / "inverted_pendulum_openai_es.toml"), {"backend": "spring"},
                                script.parse_settings(["sigma=0.3", "solver_options.sigma_limit=0.25"]))
    run = script.build_ours(config, 0, False)
    rebased = run.rebase(run.carry, 4).solver_state
    assert float(rebased.sigma) == pytest.approx(0.3 * 0.999 ** 4)
    assert float(run.rebase(run.carry, 1000).solver_state.sigma) == pytest.approx(0.25)
    assert rebased.mean is run.carry.solver_state.mean
