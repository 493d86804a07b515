"""Wall time to a target return: ours beside evosax, the same OpenAI-ES settings, one brax task.

The throughput issue's training item ("brax ant to return >= 6000 and humanoid to >= 6000 on one GPU, wall time
to that return, median of 3 seeds, beside evosax with the same solver settings in the same command"). Every
(implementation, seed) run is its own process, so that neither inherits the other's compiled programs, caches
or memory; each runs chunks of ``eval_every`` generations, scores the centre (the search distribution's mean)
on ``eval_episodes`` fresh episodes after every chunk, and stops at the first evaluation at or above
``--target``, after ``--time-limit`` seconds, or after the config's ``generations``.

Settings come from an ``evojax-rl train`` config (default ``experiments/configs/ant_openai_es.toml``), whose
solver must be ``openai_es``; they map onto evosax 0.3.2 as follows (both maximise the return, centred ranks):

* pop_size, mirrored sampling: ``Open_ES(population_size, use_antithetic_sampling=True)``;
* sigma, sigma_decay, sigma_limit: ``std_schedule`` = estool's ``max(sigma * decay^t, limit)`` (evosax reads it
  one generation late, see ``bench_solvers.exponential_sigma``);
* learning_rate, weight_decay: ours adds OpenAI's l2coeff term before the division by sigma (its optimiser sees
  ``(-g + weight_decay * mean) / sigma``), evosax's gradient is already divided by sigma, so its side is
  ``optax.chain(optax.add_decayed_weights(weight_decay / sigma), optax.adam(lr))`` with the initial sigma
  (exact while sigma stays at its start, as in the ant and humanoid configs); learning_rate_decay and
  learning_rate_limit: the same ``openai_es.decaying_adam`` in place of ``optax.adam`` on both sides;
* hidden: evosax's ``MLP(hidden + [actions], tanh hidden layers, tanh output)``, ours ``policies.mlp`` (tanh);
  policy ``linear``: evosax's ``MLP([actions], tanh output)`` with its mean started at zero, ours
  ``policies.linear`` (``tanh(obs @ w + b)``, zero start); output_init_scale ``s``: evosax's last ``Dense``
  kernel scaled by ``s`` at the start, as ours scales its output layer (0: both start at the zero policy);
* episodes_per_candidate, normalize_obs: ``BraxProblem(num_rollouts=..., use_normalize_obs=...)``;
* survival_bonus ``b`` (ARS's removal of the survival bonus from the fitness, not from the reported returns):
  ours ``make_generation(survival_bonus=b)``; evosax's fitness minus ``b`` times each candidate's alive steps,
  counted from the ``done`` flags of the states its ``eval`` returns (the same ``R - b T`` as ours).

What differs by design of each library, not by setting: evosax's ``BraxProblem`` gives every candidate of a
generation the same rollout keys (ours draws independent ones unless ``--common-random-numbers``), keeps every
step's observation for its statistics, and runs its episodes to the full length; ours streams and (by
default) exits once every episode of the batch is done. The evaluation of the centre uses fresh keys on both
sides, observation statistics frozen.

Usage (on a GPU; a first MJX compile on a fresh machine takes a minute or more, so allow for it):

    python experiments/train_to_target.py --target 6000 --seeds 0-2 --time-limit 600
    python experiments/train_to_target.py --config experiments/configs/humanoid_openai_es.toml --target 6000
    python experiments/train_to_target.py --peers ours --seeds 0 --target 6000 --time-limit 440 --timeout 540 \
        --state-dir runs/t2t
    python experiments/train_to_target.py --peers ours --seeds 0 --target 6000 --time-limit 150 \
        --set sigma=0.02 --set solver_options.learning_rate=0.01 --state-dir runs/t2t_sigma002

``--set KEY=VALUE`` (repeatable) overrides one key of the config, or one of its solver options, so that a
variant needs no file of its own; give each variant its own ``--state-dir`` (a state is only continued
under the settings it was saved with). ``--branch-from DIR`` starts a variant from the state another run
saved in DIR (its own ``--state-dir``) instead of from scratch — device time saved in a settings search. The
state is taken as it stands (the mean, the optimiser's moments and step count — so a learning-rate schedule
counts from that run's start — and the observation statistics) except sigma, which becomes the variant's
schedule at that generation, ``max(sigma * sigma_decay^g, sigma_limit)``, as evosax's side computes it; the
record's ``branched_from`` says where the curve forked.

A run also stops, after the chunk that would otherwise run past it, before its process's timeout
(``--timeout``), so a run killed for time is rare; if one is, the record keeps the curve saved in
``--state-dir`` up to the kill.

With ``--state-dir DIR`` every run saves its state and record after each chunk (evojax_rl.checkpoint: atomic,
no pickle) and continues from DIR when started again with the same settings, drawing the numbers of an
uninterrupted run; a run longer than one device call (600 s) then spans several calls, DIR carried along. Its
wall times go on from the saved total, and each further process pays its start-up and compilation again
(``processes`` in the record says how many there were).

Wall times include compilation and the evaluations; env steps count ours' alive steps and evosax's
``pop x episodes x episode_length`` per generation (it has no early exit), so generations compare the work.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

from bench_solvers import exponential_sigma  # noqa: E402  (the sigma schedule the solver benchmark uses)

from evojax_rl import checkpoint, cli, runner, solvers  # noqa: E402
from evojax_rl import config as config_lib  # noqa: E402
from evojax_rl.evolve import make_chunk, make_evaluation, make_generation, with_solver  # noqa: E402
from evojax_rl.solvers.openai_es import decaying_adam  # noqa: E402

IMPLEMENTATIONS = ("ours", "evosax")
# Policies with an evosax counterpart: mlp (its MLP with the same hidden layers) and linear (its MLP without
# hidden layers, started at zero as ours).
COMPARABLE_POLICIES = ("mlp", "linear")
DEFAULT_CONFIG = os.path.join(HERE, "configs", "ant_openai_es.toml")
# openai_es keyword arguments that evosax's Open_ES can be given the same way (see the module docstring).
MAPPED_OPTIONS = ("learning_rate", "learning_rate_decay", "learning_rate_limit", "sigma_decay", "sigma_limit",
                  "weight_decay")


parse_settings = config_lib.parse_settings   # --set KEY=VALUE, as `evojax-rl train --set`


def load_config(path: str, overrides: dict, settings: dict | None = None) -> dict:
    """The resolved config, checked for what the comparison needs; ValueError names the key.

    ``settings`` (from ``--set``) override the file's keys, its solver options one by one; ``overrides``
    (the dedicated flags) come last."""
    raw = cli.read_config_file(path)
    settings = dict(settings or {})
    options = {**raw.get("solver_options", {}), **settings.pop("solver_options", {})}
    raw = {**raw, **settings, **({"solver_options": options} if options else {})}
    config = runner.resolve({**raw, **{k: v for k, v in overrides.items() if v is not None}})
    if config["solver"] != "openai_es":
        raise ValueError(f"{path}: solver {config['solver']!r}; train_to_target compares openai_es with evosax's "
                         "Open_ES, so the config's solver must be openai_es")
    if not runner.is_brax_task(config["task"]):
        raise ValueError(f"{path}: task {config['task']!r} is not a brax environment; evosax's BraxProblem "
                         "needs one (e.g. ant, humanoid, halfcheetah)")
    for key, allowed in (("policy", COMPARABLE_POLICIES), ("fitness", ("return",))):
        if config[key] not in allowed:
            raise ValueError(f"{path}: {key} {config[key]!r}; evosax's side here is an MLP (or a zero-start linear "
                             f"policy) maximising the return, so {key} must be one of: {', '.join(allowed)}")
    unmapped = sorted(set(config["solver_options"]) - set(MAPPED_OPTIONS))
    if unmapped:
        raise ValueError(f"{path}: solver_options {', '.join(unmapped)} have no evosax counterpart here; "
                         f"allowed: {', '.join(MAPPED_OPTIONS)}")
    return config


def solver_settings(config: dict) -> dict:
    """sigma and the mapped openai_es options, our factory's defaults filled in."""
    defaults = {name: p.default for name, p in inspect.signature(solvers.openai_es).parameters.items()
                if name in ("sigma", *MAPPED_OPTIONS)}
    return {**defaults, **({} if config["sigma"] is None else {"sigma": config["sigma"]}), **config["solver_options"]}


def episode_length_of(config: dict, task) -> int:
    return config["episode_length"] if config["episode_length"] is not None else task.episode_length


class Run(NamedTuple):
    """One implementation's run, as ``_loop`` drives it. Chunk and evaluation keys derive from the seed and the
    generation index only, so a run continued from a saved carry draws the numbers of an uninterrupted one."""

    carry: Any                                   # the state at generation 0
    advance: Callable[[Any, int], tuple]         # (carry, generation at the chunk's end) -> (carry, env steps)
    score: Callable[[Any, int], np.ndarray]      # (carry, generation) -> the centre's returns [eval_episodes]
    template: Callable[[], Any]                  # shapes and dtypes of the carry after a chunk (for loading)
    # (another run's carry, its generation) -> that carry under this run's settings, for --branch-from: what the
    # settings fix and the state also holds (ours: sigma; evosax derives it from its schedule) is the settings'.
    rebase: Callable[[Any, int], Any] = lambda carry, generation: carry


def _keyed_by_generation(score, eval_key):
    """``score(carry, key)`` -> ``(carry, generation) -> returns``: fresh evaluation episodes per generation."""
    return lambda carry, generation: np.asarray(score(carry, jax.random.fold_in(eval_key, generation)))


def build_ours(config: dict, seed: int, crn: bool) -> Run:
    task, policy, solver = runner.build(config)
    length = episode_length_of(config, task)
    rollout = with_solver(config_lib.resolve(config).rollout.replace(episode_length=length, common_random_numbers=crn),
                          solver)
    init, step = make_generation(task, policy, solver, rollout)
    chunk = make_chunk(step, config["eval_every"])
    evaluate = make_evaluation(task, policy, episodes=config["eval_episodes"], rollout=rollout)
    score = jax.jit(lambda carry, key: evaluate(solver.center(carry.solver_state), carry.obs_stats, key))
    run_key, eval_key = jax.random.PRNGKey(seed), jax.random.PRNGKey(10_000 + seed)
    carry = jax.jit(init)(run_key)

    def advance(carry, generation):   # make_chunk folds the carry's own generation counter into run_key
        carry, metrics = chunk(carry, run_key)
        return carry, int(np.sum(np.asarray(metrics.env_steps), dtype=np.int64))

    settings = solver_settings(config)

    def rebase(carry, generation):   # estool's schedule at that generation, as the evosax side reads it
        state = carry.solver_state
        dtype = np.dtype(state.sigma.dtype)
        # Step by step in the state's precision, as the solver's tell does: the same settings give the same bits.
        sigma, decay, limit = (dtype.type(settings[k]) for k in ("sigma", "sigma_decay", "sigma_limit"))
        for _ in range(generation):
            sigma = max(sigma * decay, limit)
        return carry._replace(solver_state=state._replace(sigma=jnp.asarray(sigma, dtype)))

    return Run(carry, advance, _keyed_by_generation(score, eval_key), lambda: jax.eval_shape(chunk, carry, run_key)[0],
               rebase)


def alive_steps(done):
    """``done`` flags [pop, rollouts, steps] of evosax's states -> [pop] mean steps alive per rollout, the
    terminating step included: the steps whose reward BraxProblem sums (those with no earlier step done; its
    environment resets itself after a done, so later flags say nothing)."""
    done = jnp.asarray(done, jnp.float32)
    none_done_yet = jnp.cumprod(1.0 - done, axis=-1)
    alive = jnp.concatenate([jnp.ones_like(none_done_yet[..., :1]), none_done_yet[..., :-1]], axis=-1)
    return jnp.mean(jnp.sum(alive, axis=-1), axis=-1)


def build_evosax(config: dict, seed: int, probe) -> Run:
    """``probe``: our task built from the config, for its action size and default episode length."""
    from evosax.algorithms import Open_ES
    from evosax.problems.networks import MLP, tanh_output_fn
    from evosax.problems.rl.brax import BraxProblem

    settings = solver_settings(config)
    length = episode_length_of(config, probe)
    policy = MLP(layer_sizes=(*config["hidden"], probe.action_size), activation=jnp.tanh, output_fn=tanh_output_fn)
    problem = BraxProblem(config["task"], policy, episode_length=length, num_rollouts=config["episodes_per_candidate"],
                          use_normalize_obs=config["normalize_obs"] is not False,
                          env_kwargs={"backend": config["backend"]})
    key, eval_key = jax.random.key(seed), jax.random.key(10_000 + seed)
    solution = problem.sample(key)
    if config["policy"] == "linear":   # ours starts at zero (ARS's M_0 = 0): so does evosax's mean
        solution = jax.tree_util.tree_map(jnp.zeros_like, solution)
    scale = config["output_init_scale"]
    if scale != 1.0:   # ours scales its output layer's initial weights (policies.mlp): so does evosax's start
        last = f"Dense_{len(config['hidden'])}"
        layers = dict(solution["params"])
        layers[last] = {**layers[last], "kernel": scale * layers[last]["kernel"]}
        solution = {**solution, "params": layers}
    adam = decaying_adam(settings["learning_rate"], settings["learning_rate_decay"], settings["learning_rate_limit"])
    # ours: (-g + weight_decay * mean) / sigma; evosax's gradient is -g / sigma already (see the module docstring)
    optimizer = optax.chain(optax.add_decayed_weights(settings["weight_decay"] / settings["sigma"]), adam)
    es = Open_ES(population_size=config["pop_size"], solution=solution, use_antithetic_sampling=True,
                 optimizer=optimizer, std_schedule=exponential_sigma(settings["sigma"], settings["sigma_decay"],
                                                                     settings["sigma_limit"]))
    params = es.default_params
    carry = (es.init(key, solution, params), problem.init(key))
    episodes, bonus = config["eval_episodes"], config["survival_bonus"]

    @jax.jit
    def generations(carry, key):
        def one(carry, k):
            es_state, problem_state = carry
            k_ask, k_eval, k_tell = jax.random.split(k, 3)
            population, es_state = es.ask(k_ask, es_state, params)
            fitness, problem_state, info = problem.eval(k_eval, population, problem_state)
            if bonus:
                fitness = fitness - bonus * alive_steps(info["env_states"].done)
            es_state, _ = es.tell(k_tell, population, -fitness, es_state, params)   # evosax minimises
            return (es_state, problem_state), None

        keys = jax.random.split(key, config["eval_every"])
        return jax.lax.scan(one, carry, keys)[0]

    @jax.jit
    def score(carry, key):
        es_state, problem_state = carry
        mean = jax.tree_util.tree_map(lambda leaf: leaf[None], es.get_mean(es_state))
        # One candidate, fresh keys per episode; the returned statistics are dropped (frozen for evaluation).
        returns = jax.vmap(lambda k: problem.eval(k, mean, problem_state)[0][0])(jax.random.split(key, episodes))
        return returns

    per_chunk = config["eval_every"] * config["pop_size"] * config["episodes_per_candidate"] * length

    def advance(carry, generation):
        return generations(carry, jax.random.fold_in(key, generation)), per_chunk

    return Run(carry, advance, _keyed_by_generation(score, eval_key), lambda: jax.eval_shape(generations, carry, key))


def _loop(run: Run, config: dict, target: float, time_limit: float, began: float, saved: str | None,
          identity: list[dict], deadline: float | None = None, branch: str | None = None) -> dict:
    """Runs chunks until the target, the time limit or the config's generations; returns the run's record.

    With ``saved`` (a checkpoint path), the carry and the record so far are written there after every chunk,
    and a run that finds one continues from it: its wall times go on from the saved total (this process's
    start-up and compilation are counted again, as they would be by a user resuming).

    ``deadline`` (a ``time.time()``, e.g. the moment the parent kills this process): the run also stops after
    a chunk when one more chunk as long as the last would end past it. The record's ``stopped`` says why the
    run stopped: ``"target"``, ``"time limit"``, ``"deadline"`` or ``"generations"``.

    ``branch`` (another run's state file, used only when ``saved`` holds none yet): the run starts from that
    state under its own settings — a variant tried from where another run got to. Its curve, generation count,
    env steps and wall time go on from the other run's, and the record's ``branched_from`` says where from."""
    carry, curve, generation, steps, offset, processes, branched_from = run.carry, [], 0, 0, 0.0, 1, None
    resume = saved if saved and os.path.exists(saved) else None
    if resume or branch:
        carry, meta = checkpoint.load(resume or branch, run.template(), config=identity[0], also_accept=identity[1:],
                                      any_config=not resume)
        extra = meta["extra"]
        curve, generation, steps = extra["curve"], meta["generation"], extra["env_steps"]
        offset, processes = extra["wall_s"], extra["processes"] + 1
        branched_from = extra.get("branched_from") if resume else {"state": branch, "generation": generation}
        if not resume:
            carry = run.rebase(carry, generation)
        if resume and extra["reached"] is not None:
            return {"reached": extra["reached"], "curve": curve, "device": extra["device"],
                    "processes": processes - 1, "stopped": "target", "branched_from": branched_from}
    reached, elapsed, stopped = None, offset, "generations"
    while generation < config["generations"]:
        chunk_began = time.time()
        generation += config["eval_every"]
        carry, chunk_steps = run.advance(carry, generation)
        steps += chunk_steps
        returns = run.score(carry, generation)
        elapsed = offset + time.perf_counter() - began
        point = {"generation": generation, "wall_s": round(elapsed, 2), "env_steps": int(steps),
                 "mean": float(np.mean(returns)), "std": float(np.std(returns))}
        curve.append(point)
        print(f"  gen {generation}: centre {point['mean']:.1f} ± {point['std']:.1f} at {elapsed:.0f} s",
              file=sys.stderr, flush=True)
        if point["mean"] >= target:
            reached = point
        if saved:
            checkpoint.save(saved, carry, generation=generation, config=identity[0], extra={
                "curve": curve, "env_steps": int(steps), "wall_s": elapsed, "processes": processes,
                "reached": reached, "device": jax.devices()[0].device_kind, "branched_from": branched_from})
        if reached is not None:
            stopped = "target"
        elif time.perf_counter() - began >= time_limit:
            stopped = "time limit"
        elif deadline is not None and 2 * time.time() - chunk_began > deadline:
            stopped = "deadline"
        if stopped != "generations":
            break
    return {"reached": reached, "curve": curve, "device": jax.devices()[0].device_kind, "processes": processes,
            "stopped": stopped, "branched_from": branched_from}


def run_identity(impl: str, seed: int, target: float, crn: bool, config: dict) -> dict:
    """The identity a state is saved under (the first of :func:`run_identities`)."""
    return run_identities(impl, seed, target, crn, config)[0]


def run_identities(impl: str, seed: int, target: float, crn: bool, config: dict) -> list[dict]:
    """What a saved run must agree on to be continued: everything but the generation count and time limits
    (the config's identity: keys at their defaults are left out, so that states saved before a key existed
    continue). Then the form the code before evojax_rl.config gave the same run, for states it saved."""
    resolved = config_lib.resolve(config)
    run = {"impl": impl, "seed": seed, "target": target, "crn": crn}
    legacy = config_lib.legacy_identity(resolved, omit=("generations",))
    return [{**run, "config": config_lib.identity(resolved)}] + ([{**run, "config": legacy}] if legacy else [])


def state_path(state_dir: str, impl: str, seed: int) -> str:
    """Where a run's state lives in ``--state-dir``."""
    return os.path.join(state_dir, f"{impl}_seed{seed}.msgpack")


def run_worker(args) -> int:
    impl, seed = args.worker[0], int(args.worker[1])
    config = load_config(args.config, overrides(args), parse_settings(args.set))
    # Building our task once first pays, for both sides alike, the process's one-time start-up (brax, MJX and
    # XLA initialisation: ~20 s on a CPU) and gives evosax the action size; each clock then starts before
    # that side builds its own environment.
    probe = runner.build(config)[0]
    began = time.perf_counter()
    crn = args.common_random_numbers or config["common_random_numbers"]
    run = build_ours(config, seed, crn) if impl == "ours" else build_evosax(config, seed, probe)
    saved = None
    if args.state_dir:
        os.makedirs(args.state_dir, exist_ok=True)
        saved = state_path(args.state_dir, impl, seed)
    crn = args.common_random_numbers or config["common_random_numbers"]
    identity = run_identities(impl, seed, args.target, crn, config)
    branch = state_path(args.branch_from, impl, seed) if args.branch_from else None
    try:
        record = _loop(run, config, args.target, args.time_limit, began, saved, identity, args.worker_deadline,
                       branch)
    except checkpoint.CheckpointError as error:   # another run's state, or a damaged file: left untouched
        print(f"--state-dir {args.state_dir}: {error}", file=sys.stderr)
        return 1
    print(json.dumps({"impl": impl, "seed": seed, **record}))
    return 0


def outcome(record: dict) -> str:
    """One line on how a run ended: reached, not reached (and why it stopped), or its error."""
    reached, curve = record.get("reached"), record.get("curve")
    if reached:
        text = f"reached {reached['mean']:.1f} at generation {reached['generation']}, {reached['wall_s']:.0f} s"
    elif curve:
        text = (f"not reached: last {curve[-1]['mean']:.1f} at generation {curve[-1]['generation']}, "
                f"{curve[-1]['wall_s']:.0f} s" + (f" (stopped: {record['stopped']})" if record.get("stopped") else ""))
    else:
        return record.get("error", "failed")
    if record.get("branched_from"):
        text += f" (from generation {record['branched_from']['generation']} of {record['branched_from']['state']})"
    return f"{record['error']}; saved: {text}" if record.get("error") else text


def saved_progress(state_dir: str | None, impl: str, seed: int) -> dict:
    """What a killed run saved in ``state_dir`` (its curve up to the last chunk), or nothing."""
    path = state_path(state_dir, impl, seed) if state_dir else None
    if not path or not os.path.exists(path):
        return {}
    try:
        extra = checkpoint.read_metadata(path)["extra"]
    except checkpoint.CheckpointError:
        return {}
    return {"reached": extra["reached"], "curve": extra["curve"], "processes": extra["processes"],
            "branched_from": extra.get("branched_from")}


def overrides(args) -> dict:
    return {"backend": args.backend, "pop_size": args.pop_size, "episode_length": args.episode_length,
            "eval_every": args.eval_every, "eval_episodes": args.eval_episodes, "generations": args.max_generations,
            "survival_bonus": args.survival_bonus}


def summarize(impl: str, runs: list[dict], target: float) -> str:
    """One markdown row: seeds reaching the target, medians to it, and the last evaluation across seeds."""
    hits = [run["reached"] for run in runs if run.get("reached")]
    finished = [run for run in runs if run.get("curve")]
    last = [run["curve"][-1]["mean"] for run in finished]
    median = (lambda key: f"{statistics.median(h[key] for h in hits):,.0f}") if hits else (lambda key: "—")
    final = f"{np.mean(last):.1f} ± {np.std(last):.1f}" if last else "—"
    best = f"{max(max(p['mean'] for p in run['curve']) for run in finished):.1f}" if finished else "—"
    gens = ", ".join((str(run["curve"][-1]["generation"]) + (f" ({run['error']})" if run.get("error") else ""))
                     if run.get("curve") else run.get("error", "failed") for run in runs)
    return (f"| {impl} | {len(hits)}/{len(runs)} | {median('wall_s')} | {median('generation')} | "
            f"{median('env_steps')} | {final} | {best} | {gens} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="an evojax-rl train config with solver openai_es "
                        "(default: experiments/configs/ant_openai_es.toml)")
    parser.add_argument("--target", type=float, required=True, help="return of the centre that counts as reached")
    parser.add_argument("--seeds", default="0-2", help="e.g. 0-2 or 0,3 (default 0-2)")
    parser.add_argument("--peers", default=",".join(IMPLEMENTATIONS), help="comma list of ours,evosax")
    parser.add_argument("--time-limit", type=float, default=600.0,
                        help="seconds per run's process, compile included; a run stops after the chunk then "
                             "running (a run continued from --state-dir gets them again; default 600)")
    parser.add_argument("--timeout", type=float, default=None,
                        help="seconds per run's process before it is killed (default: time limit + 300)")
    parser.add_argument("--backend", help="override the config's brax backend (mjx, spring, positional, generalized)")
    parser.add_argument("--pop-size", type=int, help="override the config's pop_size")
    parser.add_argument("--episode-length", type=int, help="override the config's episode length")
    parser.add_argument("--eval-every", type=int, help="override the config's eval_every (generations per chunk)")
    parser.add_argument("--eval-episodes", type=int, help="override the config's eval_episodes")
    parser.add_argument("--max-generations", type=int,
                        help="override the config's generations (the most a run does, in whole chunks)")
    parser.add_argument("--survival-bonus", type=float,
                        help="override the config's survival_bonus (reward per alive step removed from the fitness "
                             "on both sides, not from the reported returns)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config key, e.g. --set sigma=0.02 --set solver_options.learning_rate=0.01 "
                             "(repeatable; a variant of the config without a file of its own)")
    parser.add_argument("--common-random-numbers", action="store_true",
                        help="ours: the same rollout keys for the whole population, as evosax's BraxProblem does")
    parser.add_argument("--state-dir", metavar="DIR",
                        help="save each run's state here after every chunk, and continue the runs found here: a "
                             "run longer than one device call spans several (carry DIR from call to call)")
    parser.add_argument("--branch-from", metavar="DIR",
                        help="start each run that --state-dir does not hold yet from another run's state in DIR "
                             "(a --state-dir of other settings): a variant tried from where that run got to; its "
                             "curve, generations and wall time go on from there")
    parser.add_argument("--json", metavar="PATH", help="also write every run's record (curves included) here")
    parser.add_argument("--worker", nargs=2, metavar=("IMPL", "SEED"), help=argparse.SUPPRESS)
    parser.add_argument("--worker-deadline", type=float, help=argparse.SUPPRESS)   # time.time() of the kill
    args = parser.parse_args(argv)
    if args.worker:
        return run_worker(args)
    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    for peer in peers:
        if peer not in IMPLEMENTATIONS:
            parser.error(f"unknown peer {peer!r} in --peers; choose from {', '.join(IMPLEMENTATIONS)}")
    if args.time_limit <= 0:
        parser.error(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    try:
        seeds = runner.parse_seeds(args.seeds)
        config = load_config(args.config, overrides(args), parse_settings(args.set))
    except ValueError as error:
        parser.error(str(error))
    if not seeds:
        parser.error("--seeds names no seed")
    if args.branch_from:
        if args.state_dir and os.path.abspath(args.branch_from) == os.path.abspath(args.state_dir):
            parser.error("--branch-from names the --state-dir itself; a run found there continues anyway")
        for impl in peers:
            for seed in seeds:
                if not os.path.exists(state_path(args.branch_from, impl, seed)):
                    parser.error(f"--branch-from {args.branch_from} holds no state for {impl} seed {seed} "
                                 f"({state_path(args.branch_from, impl, seed)})")
    timeout = args.timeout if args.timeout is not None else args.time_limit + 300
    flags = list(argv if argv is not None else sys.argv[1:])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [os.path.dirname(HERE),
                                                                    os.environ.get("PYTHONPATH")]))}
    print(f"# train_to_target {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"device: {jax.devices()[0].device_kind}; jax {jax.__version__}")
    print("command: python experiments/train_to_target.py " + " ".join(flags))
    print(f"config: {args.config}: {config['task']} ({config['backend']}), pop {config['pop_size']}, "
          f"{runner.describe_policy(config)}, {solver_settings(config)}, eval every {config['eval_every']} "
          f"generations on {config['eval_episodes']} episodes, at most {config['generations']} generations or "
          f"{args.time_limit:.0f} s; survival bonus {config['survival_bonus']:g}; target {args.target}", flush=True)
    records = []
    for impl in peers:
        for seed in seeds:
            # The worker stops early enough to report before the kill (a margin for writing its record).
            deadline = time.time() + timeout - min(30.0, 0.1 * timeout)
            command = [sys.executable, os.path.abspath(__file__), *flags, "--worker", impl, str(seed),
                       "--worker-deadline", repr(deadline)]
            try:
                done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env)
                lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
                record = json.loads(lines[-1]) if done.returncode == 0 and lines else {
                    "impl": impl, "seed": seed, "error": f"exit {done.returncode}: {done.stderr.strip()[-300:]}"}
            except subprocess.TimeoutExpired:
                record = {"impl": impl, "seed": seed, "error": f"killed after {timeout:.0f} s",
                          **saved_progress(args.state_dir, impl, seed)}
            records.append(record)
            print(f"[{impl} seed {seed}] {outcome(record)}", flush=True)
    print(f"\n| implementation | seeds at ≥ {args.target:g} | median wall s to it | median generations to it | "
          "median env steps to it | last evaluation (mean ± std over seeds) | best evaluation | generations run |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for impl in peers:
        print(summarize(impl, [r for r in records if r["impl"] == impl], args.target))
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"command": flags, "config": config, "target": args.target, "runs": records}, file, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
