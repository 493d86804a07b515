"""A training run with a run directory: resolved config, per-generation metrics, checkpoints, exact resume.

``RUN_DIR/config.json``   the resolved configuration plus library versions, device and command line;
``RUN_DIR/metrics.jsonl`` one JSON line per generation (fitness statistics, env steps, wall time, and the
                          evaluation of the deployed centre on the generations where it is due);
``RUN_DIR/checkpoint.msgpack`` the generation carry after the last completed chunk (see
                          :mod:`evojax_rl.checkpoint`), written atomically;
``RUN_DIR/events.out.tfevents.*`` the same metrics for TensorBoard, when tensorboardX is installed.

A checkpoint is written after every chunk of ``eval_every`` generations (after its metric lines, so a crash
between the two loses nothing); SIGINT and SIGTERM stop the run at
the end of the running chunk, after its checkpoint. :func:`train` with ``resume=True`` reloads the
checkpoint, drops metric lines written after it, and continues: every key derives from the seed and the
generation index, so the metrics equal those of an uninterrupted run (wall times aside). With
``generations=N`` it also extends a run, finished or not, to N generations in total: the metrics equal those
of a run configured for N from the start, as long as its chunks fell alike (``eval_every`` divides the
generations it had).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from typing import Any, Callable

import jax

from evojax_rl.suggest import closest_hint
import numpy as np

from evojax_rl import checkpoint, policies, solvers, tasks
from evojax_rl.evolve import GenerationMetrics, Result, evolve, make_generation
from evojax_rl.rollout import check_discount, check_fitness_variant, check_survival_bonus

DEFAULTS: dict[str, Any] = {
    "task": "inverted_pendulum", "backend": "mjx", "episode_length": None, "solver": "snes", "pop_size": 32,
    "sigma": 0.5,
    # The policy: "mlp" (tanh hidden layers of the sizes in hidden), "linear" (no hidden layer, all-zero start
    # as in ARS; hidden must be absent or []), "gru" or "lstm" (one recurrent layer of hidden[0] units).
    "policy": "mlp", "hidden": [16],
    # Factor on the MLP output layer's initial weights; 0 starts the policy at ARS's zero policy (policies.mlp).
    "output_init_scale": 1.0, "generations": 20, "episodes_per_candidate": 1, "normalize_obs": True,
    "eval_every": 5, "eval_episodes": 20, "seed": 0, "seeds": None,
    # Seeds per compiled call of a sweep; None: all at once when the program fits the device's memory.
    "seeds_per_call": None,
    # Episodes per rollout block (evolve's block_size); None: the whole population at once.
    "block_size": None,
    # Reward per alive step removed from the fitness the solver sees (ARS's removal of a locomotion task's
    # survival bonus, e.g. 1.0 for ant, 5.0 for humanoid); the reported returns keep it. 0: the plain reward.
    "survival_bonus": 0.0,
    # The fitness the solver maximises (evojax_rl.rollout.FITNESS_VARIANTS) and the "discounted" variant's gamma.
    "fitness": "return", "discount": 0.99,
    # Further keyword arguments of the solver's factory, e.g. {"learning_rate": 0.05} for openai_es.
    "solver_options": {},
}
# Keys that came after the first checkpoints, with their defaults (see without_later_defaults).
LATER_KEYS = {key: DEFAULTS[key] for key in ("survival_bonus", "policy", "fitness", "discount", "output_init_scale")}
# The policies a config can name (constant, whose parameters are the action, only for benchmark functions, where
# it is the default; from_flax needs Python).
RUNNER_POLICIES = ("mlp", "linear", "gru", "lstm", "constant")
CHECKPOINT = "checkpoint.msgpack"
METRICS = "metrics.jsonl"
CONFIG = "config.json"


class Interrupted(Exception):
    """Raised inside the run when SIGINT or SIGTERM arrived; the checkpoint of the last chunk is on disk."""


def resolve(config: dict) -> dict:
    """Fills defaults and checks every key and value, naming the key and the allowed values."""
    unknown = sorted(set(config) - set(DEFAULTS))
    if unknown:
        key = unknown[0]
        raise ValueError(f"unknown config key {key!r}: allowed keys are {', '.join(DEFAULTS)}"
                         + closest_hint(key, DEFAULTS, cutoff=0.5))
    resolved = {**DEFAULTS, **config}
    if not isinstance(resolved["task"], str) or not resolved["task"]:
        raise ValueError(f"task must be a task name (evojax-rl list names them), got {resolved['task']!r}")
    function_task = resolved["task"].startswith("function:")
    if function_task and not {"policy", "hidden", "output_init_scale"} & set(config):
        # A benchmark function's action is the point itself, unbounded: the constant policy, whose parameters
        # are the action, searches it directly (an MLP's tanh head would confine it to [-1, 1]). A config that
        # sizes an MLP keeps it.
        resolved["policy"] = "constant"
    if resolved["backend"] not in tasks.BACKENDS:   # checked for every task: a typo must not pass silently
        raise ValueError(f"backend must be one of {tasks.BACKENDS}, got {resolved['backend']!r}"
                         + closest_hint(str(resolved["backend"]), tasks.BACKENDS))
    if resolved["solver"] not in solvers.NAMES:
        raise ValueError(f"unknown solver {resolved['solver']!r}: choose from {', '.join(solvers.NAMES)}"
                         + closest_hint(resolved["solver"], solvers.NAMES))
    for key, low in (("pop_size", 2), ("generations", 1), ("eval_every", 1), ("eval_episodes", 1),
                     ("episodes_per_candidate", 1)):
        value = resolved[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{key} must be an int >= {low}, got {value!r}")
    if not isinstance(resolved["normalize_obs"], bool):
        raise ValueError(f"normalize_obs must be true or false, got {resolved['normalize_obs']!r}")
    seed = resolved["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if resolved["policy"] not in RUNNER_POLICIES:
        raise ValueError(f"unknown policy {resolved['policy']!r}: choose from {', '.join(RUNNER_POLICIES)}"
                         + closest_hint(str(resolved["policy"]), RUNNER_POLICIES))
    if resolved["policy"] == "constant" and not function_task:
        raise ValueError(f"policy 'constant' ignores the observation (its parameters are the action): it is for "
                         f"function:* tasks, got task {resolved['task']!r}; choose from "
                         f"{', '.join(p for p in RUNNER_POLICIES if p != 'constant')}")
    hidden = resolved["hidden"]
    if resolved["policy"] in ("linear", "constant"):
        if config.get("hidden", []) not in ([], ()):
            raise ValueError(f"policy {resolved['policy']!r} has no hidden layers, got hidden {config['hidden']!r}; "
                             "drop hidden or set hidden = []")
        hidden = []
    if isinstance(hidden, int):
        hidden = [hidden]
    if not isinstance(hidden, (list, tuple)) or not all(isinstance(h, int) and h > 0 for h in hidden):
        raise ValueError(f"hidden must be a list of positive ints, got {resolved['hidden']!r}")
    resolved["hidden"] = list(hidden)
    if resolved["policy"] in ("gru", "lstm") and len(hidden) != 1:
        raise ValueError(f"policy {resolved['policy']!r} takes one recurrent layer: hidden must be one size, e.g. "
                         f"[32], got {resolved['hidden']!r}")
    scale = resolved["output_init_scale"]
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0.0 <= scale < float("inf"):
        raise ValueError(f"output_init_scale must be a finite number >= 0, got {scale!r}")
    resolved["output_init_scale"] = float(scale)
    if scale != 1.0 and resolved["policy"] != "mlp":
        raise ValueError(f"output_init_scale applies to policy 'mlp' only, got policy {resolved['policy']!r} with "
                         f"output_init_scale {scale!r}; drop output_init_scale or set it to 1")
    resolved["fitness"] = check_fitness_variant(resolved["fitness"])
    resolved["discount"] = check_discount(resolved["discount"])
    if resolved["discount"] != DEFAULTS["discount"] and resolved["fitness"] != "discounted":
        raise ValueError(f"discount applies to fitness 'discounted' only, got fitness {resolved['fitness']!r} with "
                         f"discount {resolved['discount']!r}; drop discount or choose fitness 'discounted'")
    if not isinstance(resolved["solver_options"], dict):
        raise ValueError(f"solver_options must be a table of the solver's keyword arguments, got "
                         f"{resolved['solver_options']!r}")
    seeds = resolved["seeds"]
    if seeds is not None:
        valid = isinstance(seeds, (list, tuple)) and len(seeds) > 0 and all(
            isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in seeds) and len(set(seeds)) == len(seeds)
        if not valid:
            raise ValueError(f"seeds must be a non-empty list of distinct ints >= 0, got {seeds!r}")
        if seed != DEFAULTS["seed"]:
            raise ValueError(f"seed {seed!r} and seeds {list(seeds)!r} exclude each other: a sweep runs the seeds in "
                             "seeds; drop seed")
        resolved["seeds"] = list(seeds)
    per_call = resolved["seeds_per_call"]
    if per_call is not None and (isinstance(per_call, bool) or not isinstance(per_call, int) or per_call < 1):
        raise ValueError(f"seeds_per_call must be an int >= 1 (or absent for automatic), got {per_call!r}")
    resolved["survival_bonus"] = check_survival_bonus(resolved["survival_bonus"])
    block = resolved["block_size"]
    if block is not None and (isinstance(block, bool) or not isinstance(block, int) or block < 1):
        raise ValueError("block_size must be an int >= 1 (or absent for the whole population at once), "
                         f"got {block!r}")
    return resolved


def describe_policy(config: dict) -> str:
    """``"MLP (64, 64)"``, ``"linear"``, ``"GRU 32"``: the policy of a resolved config, for headers and reports."""
    kind = config.get("policy", "mlp")
    if kind in ("linear", "constant"):
        return kind
    if kind in ("gru", "lstm"):
        return f"{kind.upper()} {config['hidden'][0]}"
    scale = config.get("output_init_scale", 1.0)
    return f"MLP {tuple(config['hidden'])}" + ("" if scale == 1.0 else f", output layer started at {scale:g}×")


def without_later_defaults(config: dict) -> dict:
    """``config`` less the keys added after the first checkpoints were written, where they hold their
    defaults: identities computed from it match those of checkpoints written before the keys existed."""
    return {key: value for key, value in config.items() if not (key in LATER_KEYS and value == LATER_KEYS[key])}


def checkpoint_config(config: dict) -> dict:
    """The part of a config that decides a run's numbers: a checkpoint resumes under another seeds_per_call
    (a memory setting) or generation count (keys derive from the generation index, not from the total; a run
    can be extended), never under another task, solver or seed. Keys added after the first checkpoints were
    written are left out at their defaults, so that those checkpoints still resume."""
    return {key: value for key, value in without_later_defaults(config).items()
            if key not in ("seeds_per_call", "generations")}


def _extend_recorded_generations(run_dir: str, seed_dirs: list[str], generations: int) -> None:
    """Rewrites the generation count in the config.json of a run (and of each seed of a sweep)."""
    for directory in [run_dir, *seed_dirs]:
        path = os.path.join(directory, CONFIG)
        with open(path) as file:
            recorded = json.load(file)
        recorded["config"]["generations"] = generations
        _write_atomically(path, json.dumps(recorded, indent=1))


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"`` or ``"0-3,8"`` -> a list of seeds."""
    seeds = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                low, high = (int(x) for x in part.split("-", 1))
                if high < low:
                    raise ValueError
                seeds.extend(range(low, high + 1))
            elif part:
                seeds.append(int(part))
        except ValueError:
            raise ValueError(f"seeds must look like 0-9 or 0,3,5, got {text!r}") from None
    return seeds


def format_seeds(seeds: list[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2,5"``: the inverse of :func:`parse_seeds`, for headers."""
    parts, start = [], None
    for index, seed in enumerate(seeds):
        if start is None:
            start = seed
        if index + 1 < len(seeds) and seeds[index + 1] == seed + 1:
            continue
        parts.append(str(seed) if seed == start else f"{start}-{seed}")
        start = None
    return ",".join(parts)


def is_brax_task(name: str) -> bool:
    """Whether a config's ``task`` names a brax environment (which takes a ``backend``)."""
    return name in tasks.BRAX_ENVIRONMENTS or name.startswith("brax:")


def read_run_config(run_dir: str) -> dict:
    """RUN_DIR/config.json as written by :func:`train`: ``{"config": {...}, "versions", "device", ...}``.

    Raises ValueError naming the file when it is missing, is not JSON or holds no config table."""
    path = os.path.join(run_dir, CONFIG)
    if not os.path.exists(path):
        raise ValueError(f"{run_dir}: no {CONFIG}; is it a run directory written by evojax-rl train --out?")
    try:
        with open(path) as file:
            record = json.load(file)
    except (OSError, ValueError) as error:
        raise ValueError(f"{path}: not a readable JSON file ({error})") from None
    if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
        raise ValueError(f'{path}: no "config" table; it is not a config.json written by evojax-rl train')
    return record


def read_metrics(path: str) -> list[dict]:
    """The lines of a metrics.jsonl. A last line cut short (a process killed while appending a chunk's lines,
    or a run still writing) is left out: it lies after the last checkpoint, whose resume recomputes it. A
    broken line before the last raises ValueError naming the file and the line."""
    with open(path) as file:
        raw = [(number, line) for number, line in enumerate(file, 1) if line.strip()]
    lines = []
    for index, (number, line) in enumerate(raw):
        try:
            lines.append(json.loads(line))
        except ValueError as error:
            if index == len(raw) - 1 and not line.endswith("\n"):
                break
            raise ValueError(f"{path}, line {number}: not a JSON line ({error})") from None
    return lines


def check_new_run_dir(run_dir: str) -> None:
    """Raises ValueError when ``run_dir`` cannot take a new run: a file of that name, or a run already there."""
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise ValueError(f"--out {run_dir}: a file of that name exists; give a directory for the run")
    if os.path.exists(os.path.join(run_dir, CHECKPOINT)):
        raise ValueError(f"{run_dir} already holds a run; resume it with --resume {run_dir} or choose another --out")


def build(config: dict):
    """``(task, policy, solver)`` for a resolved config; errors are ValueError/TypeError naming the value."""
    task_kwargs = {} if config["episode_length"] is None else {"episode_length": config["episode_length"]}
    name = config["task"]
    if is_brax_task(name):
        task = tasks.make(name, backend=config["backend"], **task_kwargs)
    else:
        task = tasks.make(name, **task_kwargs)
    head = policies.argmax() if task.discrete else policies.continuous()
    kind = config.get("policy", "mlp")
    if kind == "linear":
        policy = policies.linear(head=head)
    elif kind == "constant":
        policy = policies.constant()
    elif kind in ("gru", "lstm"):
        policy = policies.make(kind, hidden_size=config["hidden"][0], head=head)
    else:
        policy = policies.mlp(hidden_sizes=tuple(config["hidden"]), head=head,
                              output_init_scale=config.get("output_init_scale", 1.0))
    factory = solvers.get(config["solver"])
    options = {"pop_size": config["pop_size"], "sigma": config["sigma"], **config["solver_options"]}
    try:
        solver = factory(**options)
    except TypeError as error:
        if "unexpected keyword" not in str(error):
            raise
        import inspect
        allowed = [p for p in inspect.signature(factory).parameters if p not in ("pop_size", "sigma")]
        raise ValueError(f"solver_options for {config['solver']}: {error}; allowed: {', '.join(allowed)}") from None
    return task, policy, solver


def prepare(config: dict):
    """``(task, policy, solver, init)`` for a resolved config: :func:`build` and the generation's ``init``,
    with every check that needs the task, the policy and the devices (sizes, block_size against the batch and
    the device count) done, and nothing compiled."""
    task, policy, solver = build(config)
    init, _ = make_generation(task, policy, solver, episodes_per_candidate=config["episodes_per_candidate"],
                              normalize_obs=config["normalize_obs"], block_size=config["block_size"])
    return task, policy, solver, init


def _versions() -> dict:
    import importlib.metadata as metadata
    out = {}
    for package in ("evojax_rl", "jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "optax", "numpy"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def _metric_lines(metrics: GenerationMetrics, evaluation: dict, wall_seconds: float) -> list[dict]:
    lines = []
    count = len(np.atleast_1d(metrics.generation))
    for index in range(count):
        line = {field: np.atleast_1d(getattr(metrics, field))[index].item() for field in GenerationMetrics._fields}
        line["wall_seconds"] = round(wall_seconds, 3)
        if index == count - 1:
            line["eval_mean"] = float(evaluation["mean"])
            line["eval_std"] = float(evaluation["std"])
        lines.append(line)
    return lines


def _write_atomically(path: str, text: str) -> None:
    temporary = path + ".tmp"
    with open(temporary, "w") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())
    os.replace(temporary, path)


def progress_line(status: dict, eval_episodes: int) -> str:
    """One plain progress line (for logs and non-terminal output)."""
    seeds = f" (mean of {status['seeds']} seeds)" if status["seeds"] > 1 else ""
    return (f"generation {status['generation']:>5}/{status['generations']}: max return {status['max_return']:9.1f}, "
            f"mean {status['mean_return']:9.1f}, centre on {eval_episodes} fresh episodes "
            f"{status['eval_mean']:9.1f} ± {status['eval_std']:.1f}{seeds}, {status['steps_per_s']:,.0f} steps/s, "
            f"ETA {status['eta_s']:.0f} s   [{status['seconds']:.0f} s]")


def train(config: dict, run_dir: str | None = None, *, resume: bool = False, generations: int | None = None,
          log: Callable[[str], None] = print, progress: Callable[[dict], None] | None = None,
          live: Callable[[dict], None] | None = None) -> Result:
    """Runs (or, with ``resume``, continues) a training run, writing ``run_dir`` when given.

    With ``resume``, ``config`` is ignored (``run_dir``'s config.json is used) and ``generations``, when
    given, is the new total: it extends the run, finished or interrupted, and must exceed the generations its
    checkpoint has completed. Without it, a finished run cannot be resumed (the error says how to extend it).

    ``progress`` receives a status dict after every chunk (generation, returns, evaluation, env steps per
    second, ETA); without it a plain :func:`progress_line` goes to ``log``. ``live``, when given, receives
    the same dict after every generation while a chunk runs (the evaluation is the last chunk's; in a sweep,
    once per seed); it adds a host callback to the compiled program, so leave it out for benchmarks.
    Raises :class:`Interrupted` after SIGINT/SIGTERM, once the running chunk's checkpoint is written.
    """
    if resume:
        if run_dir is None:
            raise ValueError("resume needs the run directory")
        record = read_run_config(run_dir)
        config = record["config"]
        if "sweep" in record and not os.path.exists(os.path.join(run_dir, CHECKPOINT)):
            raise ValueError(f"{run_dir} is seed {config.get('seed')} of the sweep {record['sweep']}, whose "
                             f"checkpoint holds every seed: resume the sweep, --resume {record['sweep']}")
        if generations is not None:
            if isinstance(generations, bool) or not isinstance(generations, int) or generations < 1:
                raise ValueError(f"generations must be an int >= 1, got {generations!r}")
            config["generations"] = generations
    elif generations is not None:
        raise ValueError("generations= extends a resumed run; for a new run put generations in the config")
    config = resolve(config)
    if run_dir is not None and not resume:
        check_new_run_dir(run_dir)
    task, policy, solver, init = prepare(config)
    sweep = config["seeds"] is not None
    carry = None
    elapsed_before = 0.0          # wall time of the run before this process (resumed runs continue the clock)
    # One metrics file per seed: a sweep keeps RUN_DIR/seed_<k>/ (each a run directory of its own, for the
    # report), and its checkpoint holds every seed's carry in one file at RUN_DIR.
    seed_dirs = []
    if run_dir is not None:
        seed_dirs = ([(k, os.path.join(run_dir, f"seed_{k}")) for k in config["seeds"]] if sweep
                     else [(config["seed"], run_dir)])
        checkpoint_path = os.path.join(run_dir, CHECKPOINT)
        if resume:
            keys = jax.numpy.stack([jax.random.PRNGKey(k) for k in config["seeds"]]) if sweep else jax.random.PRNGKey(0)
            template = jax.eval_shape(jax.vmap(init) if sweep else init, keys)
            carry, meta = checkpoint.load(checkpoint_path, template, config=checkpoint_config(config))
            if meta["generation"] >= config["generations"]:
                raise ValueError(
                    f"{run_dir} already has {meta['generation']} generations"
                    + (f" (asked for {generations} in total)" if generations is not None else
                       f", all of its config's {config['generations']}")
                    + f"; extend it with a larger total: evojax-rl train --resume {run_dir} --generations N "
                    f"(N > {meta['generation']}; in Python, train(None, run_dir, resume=True, generations=N))")
            if generations is not None:   # the new total goes on record (the checkpoint's fingerprint omits it)
                _extend_recorded_generations(run_dir, [directory for _, directory in seed_dirs] if sweep else [],
                                             generations)
            for _, directory in seed_dirs:
                path = os.path.join(directory, METRICS)
                kept = []
                if os.path.exists(path):
                    kept = [json.dumps(line) + "\n" for line in read_metrics(path)
                            if line["generation"] < meta["generation"]]
                _write_atomically(path, "".join(kept))
            elapsed_before = float(meta["extra"].get("wall_seconds", 0.0))
            log(f"resuming {run_dir} at generation {meta['generation']}")
        else:
            device = jax.devices()[0]
            header = {"versions": _versions(), "device": f"{device.platform} ({device.device_kind})",
                      "devices": len(jax.devices()), "command": " ".join(sys.argv)}
            if device.platform == "cpu":   # how the CPU was split (evojax_rl.cpu): a resume splits it alike
                header["cpu_devices"] = len(jax.devices())
            os.makedirs(run_dir, exist_ok=True)
            _write_atomically(os.path.join(run_dir, CONFIG), json.dumps({"config": config, **header}, indent=1))
            for seed, directory in seed_dirs:
                os.makedirs(directory, exist_ok=True)
                if sweep:
                    single = {**config, "seed": seed, "seeds": None}
                    _write_atomically(os.path.join(directory, CONFIG),
                                      json.dumps({"config": single, "sweep": run_dir, **header}, indent=1))
                _write_atomically(os.path.join(directory, METRICS), "")

    writers = []
    if run_dir is not None:
        try:  # TensorBoard event files beside metrics.jsonl, when tensorboardX is installed
            from tensorboardX import SummaryWriter
            writers = [SummaryWriter(logdir=directory) for _, directory in seed_dirs]
        except ImportError:
            pass
    stop = {"signal": None}

    def on_signal(number, frame):
        stop["signal"] = number

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    began = time.perf_counter() - elapsed_before
    clock = {"previous": elapsed_before, "generation": int(np.max(np.asarray(carry.generation))) if carry else 0}

    def after_chunk(report):
        seconds = time.perf_counter() - began
        metrics, evaluation = report["metrics"], report["evaluation"]
        if run_dir is not None:
            # Metrics first, then the checkpoint: a process killed in between leaves metric lines ahead of
            # the checkpoint, which a resume drops and recomputes, never a checkpoint ahead of lost lines.
            for index, (_, directory) in enumerate(seed_dirs):
                pick = (lambda leaf: leaf[index]) if sweep else (lambda leaf: leaf)
                lines = _metric_lines(jax.tree_util.tree_map(pick, metrics),
                                      {k: pick(np.asarray(v)) for k, v in evaluation.items() if k != "generation"},
                                      seconds)
                with open(os.path.join(directory, METRICS), "a") as file:
                    for line in lines:
                        file.write(json.dumps(line) + "\n")
                if writers:
                    for line in lines:
                        for key, value in line.items():
                            if key != "generation":
                                writers[index].add_scalar(key, value, line["generation"])
                    writers[index].flush()
            checkpoint.save(checkpoint_path, report["carry"], generation=report["generation"],
                            config=checkpoint_config(config),
                            extra={"wall_seconds": seconds})
        last = lambda values: float(np.mean(np.asarray(values)[..., -1]))  # noqa: E731 (mean over seeds)
        chunk_seconds = max(seconds - clock["previous"], 1e-9)
        chunk_generations = report["generation"] - clock["generation"]
        clock.update(previous=seconds, generation=report["generation"])
        status = {
            "generation": report["generation"], "generations": config["generations"],
            "max_return": last(metrics.max_return), "mean_return": last(metrics.mean_return),
            "eval_mean": float(np.mean(evaluation["mean"])), "eval_std": float(np.mean(evaluation["std"])),
            "steps_per_s": float(np.sum(metrics.env_steps)) / chunk_seconds,
            "eta_s": (config["generations"] - report["generation"]) * chunk_seconds / max(chunk_generations, 1),
            "seconds": seconds, "seeds": len(config["seeds"]) if sweep else 1,
        }
        latest.update(eval_mean=status["eval_mean"], eval_std=status["eval_std"])
        if progress is not None:
            progress(status)
        else:
            log(progress_line(status, config["eval_episodes"]))
        if stop["signal"] is not None and report["generation"] < config["generations"]:
            raise Interrupted(f"stopped by signal {stop['signal']} after generation {report['generation']}")

    latest = {"eval_mean": float("nan"), "eval_std": float("nan"), "steps": 0, "first": None}

    def on_generation(metrics):
        """Live status between chunks: this generation's returns (in a sweep, the mean over its seeds), the
        last evaluation, and the env steps per second since the first report (compilation left out)."""
        seconds = time.perf_counter() - began
        steps = int(np.sum(metrics.env_steps))            # every seed of the generation
        latest["steps"] += steps
        running = max(seconds - elapsed_before, 1e-9)
        if latest["first"] is None:   # the first report's steps came with the compilation: the rate starts here
            latest["first"] = (seconds, latest["steps"])
        since, steps_then = latest["first"]
        rate = ((latest["steps"] - steps_then) / (seconds - since) if seconds > since and latest["steps"] > steps_then
                else steps / running)
        generation = int(np.max(metrics.generation)) + 1
        live({"generation": generation, "generations": config["generations"],
              "max_return": float(np.mean(metrics.max_return)), "mean_return": float(np.mean(metrics.mean_return)),
              "eval_mean": latest["eval_mean"], "eval_std": latest["eval_std"], "steps_per_s": rate,
              "eta_s": (config["generations"] - generation) * running / max(generation - start_generation, 1),
              "seconds": seconds, "seeds": len(config["seeds"]) if sweep else 1})

    start_generation = clock["generation"]
    try:
        result = evolve(task, policy, solver, generations=config["generations"], seed=config["seed"],
                        seeds=config["seeds"],
                        episodes_per_candidate=config["episodes_per_candidate"],
                        normalize_obs=config["normalize_obs"], survival_bonus=config["survival_bonus"],
                        fitness=config["fitness"], discount=config["discount"],
                        eval_every=config["eval_every"],
                        eval_episodes=config["eval_episodes"], callback=after_chunk, carry=carry,
                        seeds_per_call=config["seeds_per_call"], block_size=config["block_size"],
                        on_generation=on_generation if live is not None else None)
        if sweep and config["seeds_per_call"] is None and result.seeds_per_call < len(config["seeds"]):
            log(f"the {len(config['seeds'])} seeds ran in groups of {result.seeds_per_call} per compiled call "
                "(all at once did not fit the device's memory)")
        final = result.evaluations[-1]
        if sweep:
            per_seed = np.asarray(final["mean"])
            log("per seed: " + ", ".join(f"{k}: {v:.1f}" for k, v in zip(config["seeds"], per_seed)))
            if run_dir is not None:
                _write_atomically(os.path.join(run_dir, "summary.json"), json.dumps({
                    "generation": final["generation"], "seeds": config["seeds"],
                    "eval_mean": per_seed.tolist(), "eval_std": np.asarray(final["std"]).tolist(),
                    "mean_over_seeds": float(per_seed.mean()), "std_over_seeds": float(per_seed.std())}, indent=1))
        log(f"evaluation: mean return {float(np.mean(final['mean'])):.1f} ± {float(np.mean(final['std'])):.1f} over "
            f"{config['eval_episodes']} fresh episodes after {final['generation']} generations; "
            f"{result.env_steps:,} env steps in {result.wall_seconds:.0f} s (compilation included)"
            # evolve counts this process only: a resumed run says so, and gives the run's clock as well
            + (f" in this process, from generation {start_generation}; "
               f"{time.perf_counter() - began:.0f} s on the run's clock" if resume else "")
            + (f"; run directory {run_dir}, evaluate with: evojax-rl eval {run_dir}" if run_dir else "")
            + (f" (or report: evojax-rl report {run_dir}/seed_* --out REPORT_DIR)" if run_dir and sweep else ""))
        return result
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        for writer in writers:
            writer.close()
