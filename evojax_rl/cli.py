"""Command line: ``evojax-rl`` (or ``python -m evojax_rl``).

- ``evojax-rl`` / ``evojax-rl train``: evolve a policy on a task (default: brax inverted_pendulum on MJX with
  SNES, about a minute on a 2-core CPU) and print progress and the deployed policy's evaluation; the bare
  ``evojax-rl`` (the main job) also keeps its run in ``runs/main-job-<UTC time>/`` and writes its report there;
- ``evojax-rl functions``: optimise benchmark functions with every solver and print a results table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

from evojax_rl import functions, solvers
from evojax_rl.checkpoint import CheckpointError
from evojax_rl.optimize import optimize
from evojax_rl.suggest import closest_hint

DEFAULT_FUNCTIONS = ("sphere", "rosenbrock", "rastrigin")


def solver_for_function(name: str, objective: functions.Objective) -> solvers.Solver:
    """Each solver with hyperparameters scaled to the function's search box (width ``w``).

    Distribution-based solvers start with a step size of a quarter of the box; gradient-style ES use a
    tenth with a decaying schedule; the population is 64 where the solver has no default of its own.
    """
    low, high = objective.bounds
    width = high - low
    n = objective.dimension
    settings = {
        "openai_es": dict(pop_size=64, sigma=0.1 * width, sigma_decay=0.99, sigma_limit=1e-4 * width,
                          learning_rate=0.02 * width),
        "pepg": dict(pop_size=64, sigma=0.1 * width, sigma_limit=1e-4 * width, learning_rate=0.02 * width),
        "cma_es": dict(dimension=n, sigma=0.25 * width),
        "sep_cma_es": dict(dimension=n, sigma=0.25 * width),
        "simple_ga": dict(pop_size=64, sigma=0.1 * width, sigma_decay=0.99, sigma_limit=1e-4 * width),
        "ars": dict(pop_size=64, sigma=0.02 * width, learning_rate=0.02 * width, top_directions=8),
        "one_plus_one_es": dict(sigma=0.25 * width),
        "snes": dict(dimension=n, sigma=0.25 * width),
    }
    return solvers.get(name)(**settings[name])


def _names(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    names = [item.strip() for item in text.split(",") if item.strip()]
    for item in names:
        if item not in allowed:
            raise SystemExit(f"evojax-rl: error: unknown {what} {item!r}: choose from {', '.join(allowed)}"
                             f"{closest_hint(item, allowed)}")
    if not names:
        raise SystemExit(f"evojax-rl: error: no {what} given: choose from {', '.join(allowed)}")
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evojax-rl",
        description="Neuroevolution on JAX physics. Without a subcommand, runs `train` with its defaults.",
    )
    commands = parser.add_subparsers(dest="command")
    train = commands.add_parser("train", help="evolve a policy on a task (default: brax inverted_pendulum)",
                                description="Evolve a policy on a task; every generation is one compiled "
                                            "ask -> rollouts -> tell step.")
    # Defaults are None so that a flag given on the command line can be told from one left out: given flags
    # override the --config file, which overrides evojax_rl.runner.DEFAULTS.
    train.add_argument("--config", default=None, metavar="FILE",
                       help="TOML (or YAML, with pyyaml installed) file of config keys: "
                            + ", ".join(runner_defaults()))
    train.add_argument("--task", help="task name: classic control, a brax environment or function:<name> "
                                      "(default: inverted_pendulum); `evojax-rl list` lists them")
    train.add_argument("--backend", help="brax backend: mjx, spring, positional, generalized "
                                         "(default: mjx; ignored by non-brax tasks)")
    train.add_argument("--episode-length", type=int, help="steps per episode (default: the task's)")
    train.add_argument("--solver", help=f"one of {', '.join(solvers.NAMES)} (default: snes)")
    train.add_argument("--pop-size", type=int, help="population size (default: 32)")
    train.add_argument("--sigma", type=float, help="initial noise scale (default: 0.5)")
    train.add_argument("--policy", help="mlp, linear (zero start, as ARS; no --hidden), gru or lstm (one layer of "
                                        "--hidden units), or constant (the parameters are the action: function:* "
                                        "tasks) (default: mlp; constant for function:* tasks)")
    train.add_argument("--hidden", help="comma-separated hidden sizes of the MLP (default: 16)")
    train.add_argument("--output-init-scale", type=float,
                       help="factor on the MLP output layer's initial weights; 0 starts at the zero policy, as ARS "
                            "(default: 1)")
    train.add_argument("--generations", type=int, help="generations (default: 20); with --resume, the new total: "
                                                      "extends the run, finished or not")
    train.add_argument("--episodes-per-candidate", type=int, help="episodes averaged per candidate (default: 1)")
    train.add_argument("--eval-every", type=int,
                       help="evaluate the deployed centre (and checkpoint) every N generations (default: 5)")
    train.add_argument("--eval-episodes", type=int, help="fresh episodes per evaluation (default: 20)")
    train.add_argument("--no-normalize-obs", action="store_const", const=False, dest="normalize_obs",
                       help="turn observation normalisation off")
    train.add_argument("--fitness", help="what the solver maximises: return, discounted, reward_to_go or "
                                         "standardized (default: return; the plain return is always reported)")
    train.add_argument("--discount", type=float, help="gamma of --fitness discounted, in (0, 1] (default: 0.99)")
    train.add_argument("--survival-bonus", type=float,
                       help="reward per alive step to remove from the fitness the solver sees, not from the reported "
                            "returns (ARS's removal of the survival bonus: 1 for ant, hopper, walker2d, 5 for "
                            "humanoid; default: 0)")
    train.add_argument("--seed", type=int, help="PRNG seed (default: 0)")
    train.add_argument("--seeds", help="a seed sweep, e.g. 0-9 or 0,3,5: the seeds run vmapped in one compiled "
                                       "program; --out gets one seed_<k>/ run directory per seed and summary.json")
    train.add_argument("--seeds-per-call", type=int,
                       help="seeds vmapped per compiled call of a sweep; the groups run one after the other "
                            "(default: all seeds when they fit the device's memory, else the largest group that does)")
    train.add_argument("--block-size", type=int,
                       help="simulate the population's episodes in consecutive blocks of this many (a multiple of "
                            "the device count dividing pop x episodes per candidate): on a split CPU, blocks of "
                            "~128 episodes per device run large populations faster (default: all at once)")
    train.add_argument("--cpu-devices", metavar="N",
                       help="on a CPU, split it into N JAX devices and shard the population over them (2-4x "
                            "faster brax generations on several cores); N must divide the population; 'auto': "
                            "the most usable cores that divide it. Default 1 (a resumed run keeps its recorded "
                            "count; evojax_rl.cpu says why it is opt-in). No effect on a GPU")
    train.add_argument("--out", default=None, metavar="RUN_DIR",
                       help="write config.json, metrics.jsonl and a checkpoint after every --eval-every "
                            "generations here; SIGINT/SIGTERM stop after the next checkpoint")
    train.add_argument("--resume", default=None, metavar="RUN_DIR",
                       help="continue the run in RUN_DIR from its checkpoint (its config.json is used; "
                            "--generations N extends it to N in total); the metrics equal those of an "
                            "uninterrupted run")
    evaluate = commands.add_parser("eval", help="score a run's deployed parameters on fresh episodes",
                                   description="Score the centre (or, with --best, the best candidate) of the "
                                               "run's last checkpoint on fresh episodes; writes RUN_DIR/eval.json.")
    evaluate.add_argument("run_dir", metavar="RUN_DIR")
    evaluate.add_argument("--episodes", type=int, default=100, help="fresh episodes (default: 100)")
    evaluate.add_argument("--best", action="store_true", help="score the best candidate instead of the centre")
    evaluate.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes")
    commands.add_parser("list", help="list solvers, tasks, policies and fitness variants")
    render = commands.add_parser("render", help="replay the deployed policy: HTML for brax, GIF for classic control",
                                 description="Run one fresh episode of the run's deployed parameters and write "
                                             "RUN_DIR/replay.html (brax) or RUN_DIR/replay.gif (classic control).")
    render.add_argument("run_dir", metavar="RUN_DIR")
    render.add_argument("--best", action="store_true", help="replay the best candidate instead of the centre")
    render.add_argument("--seed", type=int, default=0, help="seed of the replayed episode")
    report = commands.add_parser("report", help="markdown table and PNG learning curves over run directories",
                                 description="Group run directories by task and solver (each one a seed) and "
                                             "write report.md and PNG learning curves to --out.")
    report.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    report.add_argument("--out", required=True, metavar="DIR", help="where report.md and the PNGs go")
    report.add_argument("--threshold", type=float, default=None,
                        help="evaluation return whose first crossing gives env steps and wall time to threshold")
    functions_parser = commands.add_parser(
        "functions", help="optimise benchmark functions with every solver and print a table",
        description="Optimise benchmark functions with every evojax_rl solver and print a results table. "
                    "Each (solver, function) run is one jit-compiled lax.scan over generations.")
    _add_function_arguments(functions_parser)
    return parser


def _add_function_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--solvers", default=",".join(solvers.NAMES),
                        help=f"comma-separated solver names (default: all): {', '.join(solvers.NAMES)}")
    parser.add_argument("--functions", default=",".join(DEFAULT_FUNCTIONS),
                        help=f"comma-separated functions (default: {','.join(DEFAULT_FUNCTIONS)}); "
                             f"available: {', '.join(functions.NAMES)}")
    parser.add_argument("--dimension", type=int, default=10, help="search-space dimension (default: 10)")
    parser.add_argument("--generations", type=int, default=500, help="generations per run (default: 500)")
    parser.add_argument("--shift", type=float, default=None,
                        help="place every function's optimum at this value in each coordinate (default: none)")
    parser.add_argument("--rotate", action="store_true", help="rotate each function by a random orthogonal matrix")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed (default: 0)")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    main_job = not argv
    if not argv or argv[0] not in ("train", "functions", "eval", "list", "report", "render", "-h", "--help"):
        argv = ["train", *argv]
    args = build_parser().parse_args(argv)
    # The bare `evojax-rl` (the README's main job) keeps its run and writes a report: see run_train.
    args.main_job = main_job
    if args.command == "functions":
        return run_functions(args)
    if args.command == "eval":
        return run_eval(args)
    if args.command == "list":
        return run_list()
    if args.command == "report":
        return run_report(args)
    if args.command == "render":
        return run_render(args)
    return run_train(args)


def runner_defaults():
    from evojax_rl.runner import DEFAULTS
    return DEFAULTS


def read_config_file(path: str) -> dict:
    """A TOML or YAML config file as a dict (unknown keys are reported by runner.resolve)."""
    if not os.path.exists(path):
        _fail(f"--config {path}: no such file")
    if path.endswith((".yaml", ".yml")):
        try:
            import yaml
        except ImportError:
            _fail("YAML configs need pyyaml (pip install pyyaml); or write the config as TOML")
        with open(path) as file:
            loaded = yaml.safe_load(file) or {}
    else:
        import tomllib
        try:
            with open(path, "rb") as file:
                loaded = tomllib.load(file)
        except tomllib.TOMLDecodeError as error:
            _fail(f"--config {path}: not valid TOML ({error})")
    if not isinstance(loaded, dict):
        _fail(f"--config {path}: expected a table of keys, got {type(loaded).__name__}")
    return loaded


def run_report(args) -> int:
    from evojax_rl.report import matplotlib_available, write_report

    if not matplotlib_available():
        _fail("evojax-rl report draws with matplotlib: pip install matplotlib (or the test extra)")
    try:
        text = write_report(args.run_dirs, args.out, threshold=args.threshold)
    except ValueError as error:
        _fail(str(error))
    print(text)
    print(f"report written to {os.path.join(args.out, 'report.md')}")
    return 0


def run_list() -> int:
    from evojax_rl import policies, tasks
    from evojax_rl.rollout import FITNESS_VARIANTS

    print("solvers:  " + ", ".join(solvers.NAMES))
    print("tasks:    " + ", ".join(tasks.names()))
    print("backends: " + ", ".join(tasks.BACKENDS) + " (brax tasks)")
    print("policies: " + ", ".join(policies.NAMES))
    print("fitness:  " + ", ".join(FITNESS_VARIANTS))
    return 0


def load_run(run_dir: str):
    """(config, task, policy, solver, carry, metadata) of a run directory's last checkpoint."""
    from evojax_rl import checkpoint, runner
    from evojax_rl.evolve import make_generation

    try:
        record = runner.read_run_config(run_dir)
        config = runner.resolve(record["config"])
    except ValueError as error:
        _fail(str(error))
    checkpoint_path = os.path.join(run_dir, runner.CHECKPOINT)
    sweep = record.get("sweep")
    if sweep is not None and not os.path.exists(checkpoint_path):
        # One seed of a sweep: its carry is in the sweep's checkpoint, with every other seed's.
        _fail(f"{run_dir} is seed {config['seed']} of the sweep {sweep}, whose checkpoint holds every seed: "
              f"run the command on {sweep} (eval scores each seed; render replays its first)")
    task, policy, solver = runner.build(config)
    init, _ = make_generation(task, policy, solver, episodes_per_candidate=config["episodes_per_candidate"],
                              normalize_obs=config["normalize_obs"])
    if config["seeds"] is not None:   # a sweep's checkpoint holds every seed's carry
        keys = jax.numpy.stack([jax.random.PRNGKey(k) for k in config["seeds"]])
        template = jax.eval_shape(jax.vmap(init), keys)
    else:
        template = jax.eval_shape(init, jax.random.PRNGKey(0))
    try:
        carry, meta = checkpoint.load(checkpoint_path, template, config=runner.checkpoint_config(config))
    except checkpoint.CheckpointError as error:
        _fail(str(error))
    return config, task, policy, solver, carry, meta


def run_render(args) -> int:
    from evojax_rl import render

    config, task, policy, solver, carry, meta = load_run(args.run_dir)
    which = ""
    if config["seeds"] is not None:   # a sweep: replay its first seed
        carry = jax.tree_util.tree_map(lambda leaf: leaf[0], carry)
        which = f" (seed {config['seeds'][0]}, the first of the sweep's {len(config['seeds'])})"
    params = solver.best(carry.solver_state)[0] if args.best else solver.center(carry.solver_state)
    states, steps, total = render.record_episode(task, policy, params, carry.obs_stats,
                                                 jax.random.PRNGKey(args.seed), normalize_obs=config["normalize_obs"])
    if task.name in render.CLASSIC_DRAWN:
        path = os.path.join(args.run_dir, "replay.gif")
        render.classic_gif(task.name, states, steps, path)
    elif hasattr(states.env, "pipeline_state"):
        path = os.path.join(args.run_dir, "replay.html")
        with open(path, "w") as file:
            file.write(render.brax_html(config["task"].split(":")[-1], config["backend"], states))
    else:
        _fail(f"no replay for task {task.name!r}: brax and classic-control tasks can be rendered")
    print(f"{args.run_dir}{which}: replayed one episode of {steps} steps, return {total:.1f}; wrote {path}")
    return 0


def run_eval(args) -> int:
    from evojax_rl.evolve import make_evaluation

    if args.episodes < 1:
        _fail(f"--episodes must be >= 1, got {args.episodes}")
    config, task, policy, solver, carry, meta = load_run(args.run_dir)
    pick = solver.best if args.best else solver.center
    evaluate = make_evaluation(task, policy, episodes=args.episodes, normalize_obs=config["normalize_obs"])
    key = jax.random.PRNGKey(args.seed)
    if config["seeds"] is None:
        params = pick(carry.solver_state)
        params = params[0] if args.best else params
        returns = np.asarray(jax.jit(evaluate)(params, carry.obs_stats, key))[None]
    else:                             # every seed of a sweep, on the same fresh episodes
        chosen = jax.vmap(pick)(carry.solver_state)
        chosen = chosen[0] if args.best else chosen
        returns = np.asarray(jax.jit(jax.vmap(evaluate, in_axes=(0, 0, None)))(chosen, carry.obs_stats, key))
    report = {"generation": meta["generation"], "parameters": "best" if args.best else "center",
              "episodes": args.episodes, "mean": float(returns.mean(axis=1).mean()),
              "std": float(returns.std(axis=1).mean()), "seed": args.seed}
    if config["seeds"] is not None:
        report["per_seed_mean"] = dict(zip(map(str, config["seeds"]), returns.mean(axis=1).tolist()))
    with open(os.path.join(args.run_dir, "eval.json"), "w") as file:
        json.dump(report, file, indent=1)
    print(f"{args.run_dir}: {report['parameters']} after generation {meta['generation']}: mean return "
          f"{report['mean']:.1f} ± {report['std']:.1f} over {args.episodes} fresh episodes (eval.json)")
    return 0


def block_size_hint(config: dict, platform: str, devices: int) -> str | None:
    """A suggestion to simulate the episodes in blocks, where experiments/RESULTS.md measured it to pay: a
    CPU split into several devices, more than 256 episodes per device and no ``block_size`` given (ant, hopper,
    halfcheetah and humanoid on spring, pop 4096 over 2 devices: 1.6-1.9x faster with blocks of 128 per
    device)."""
    from evojax_rl.tasks import classic

    episodes = config["pop_size"] * config["episodes_per_candidate"]
    block = 128 * devices
    physics = config["task"] not in classic.NAMES and not config["task"].startswith("function:")
    if (not physics or platform != "cpu" or devices < 2 or config["block_size"] is not None
            or episodes <= 256 * devices or episodes % block):
        return None
    return (f"hint: {episodes} episodes over {devices} CPU devices; --block-size {block} (128 episodes per device "
            "at a time) ran such brax generations 1.6-1.9x faster on spring, 1.2x on mjx (experiments/RESULTS.md); "
            "results then agree with the unblocked run up to float rounding")


def _as_flags(error: Exception, flag_keys=()) -> str:
    """A runner config error in the words of the command line, for the keys whose values came from flags
    (``flag_keys``; a value from ``--config`` keeps its key's name): ``pop_size must be ...`` becomes
    ``--pop-size must be ...``, and ``drop hidden`` ``drop --hidden``."""
    import re

    message = str(error)
    for key in flag_keys:
        flag = "--" + key.replace("_", "-")
        # The key as the subject of the error ("block_size 3 must divide ...") and in its advice ("drop hidden").
        message = re.sub(rf"^{key}(?=( \S+)? (must|applies|and) )", flag, message)
        message = message.replace(f" or set {key} = []", "")
        message = re.sub(rf"\bdrop {key}\b", f"drop {flag}", message)
    if "hidden" not in flag_keys:
        # hidden came from --config: the command line can still empty it, without editing the file.
        message = message.replace("or set hidden = []", "or set hidden = [] (or give --hidden '')")
    return message


def _fail(message: str):
    raise SystemExit(f"evojax-rl: error: {message}")


def _run_record(run_dir: str) -> dict:
    """RUN_DIR/config.json of a run being resumed: its "config" plus versions, device and CPU split; a
    missing, unreadable or config-less file stops the command with a message naming it."""
    from evojax_rl import runner

    try:
        return runner.read_run_config(run_dir)
    except ValueError as error:
        _fail(f"--resume {error}")


def _split_cpu(requested: str | None, config: dict | None, resumed_dir: str | None) -> None:
    """Splits the CPU into devices before anything runs on JAX (see :mod:`evojax_rl.cpu`).

    A resumed run takes the count its config.json recorded, so that it continues bit for bit."""
    from evojax_rl import cpu

    recorded = None
    if resumed_dir is not None:
        saved = _run_record(resumed_dir)
        config, recorded = saved["config"], saved.get("cpu_devices")
    pop_size = config.get("pop_size")
    if isinstance(pop_size, bool) or not isinstance(pop_size, int) or pop_size < 1:
        return  # a broken record: runner.resolve names the bad value
    if requested is not None:
        if requested == "auto":
            count = cpu.devices_for(pop_size)
        elif not requested.isdigit() or int(requested) < 1 or pop_size % int(requested):
            divisors = [str(d) for d in range(1, pop_size + 1) if pop_size % d == 0][:8]
            _fail(f"--cpu-devices must be 'auto' or an int >= 1 that divides the population ({pop_size}), got "
                  f"{requested!r}; choose one of {', '.join(divisors)}{', ...' if len(divisors) == 8 else ''}")
        else:
            count = int(requested)
    elif isinstance(recorded, int) and recorded >= 1 and pop_size % recorded == 0:
        count = recorded
    else:
        count = 1   # opt-in: evojax_rl.cpu says why
    try:
        cpu.split(count)
    except RuntimeError as error:
        if requested is not None:
            _fail(f"--cpu-devices {requested}: {error}")
        # main() called from a process whose JAX already runs (a notebook, a test): keep its devices.


def run_train(args) -> int:
    """Resolves the flags into a config (every check before anything compiles) and runs it."""
    from evojax_rl import runner

    if args.resume is None:
        config = read_config_file(args.config) if args.config else {}
        flags = {"task": args.task, "backend": args.backend, "episode_length": args.episode_length,
                 "solver": args.solver, "pop_size": args.pop_size, "sigma": args.sigma,
                 "generations": args.generations, "episodes_per_candidate": args.episodes_per_candidate,
                 "normalize_obs": args.normalize_obs, "eval_every": args.eval_every,
                 "eval_episodes": args.eval_episodes, "seed": args.seed, "seeds_per_call": args.seeds_per_call,
                 "block_size": args.block_size, "survival_bonus": args.survival_bonus, "policy": args.policy,
                 "fitness": args.fitness, "discount": args.discount, "output_init_scale": args.output_init_scale}
        if args.hidden is not None:
            try:
                flags["hidden"] = [int(h) for h in args.hidden.split(",") if h.strip()]
            except ValueError:
                _fail(f"--hidden must be comma-separated positive ints, got {args.hidden!r}")
        if args.seeds is not None:
            try:
                flags["seeds"] = runner.parse_seeds(args.seeds)
            except ValueError as error:
                _fail(f"--{error}")
        if args.seeds is not None and args.seed is not None:
            _fail(f"--seed {args.seed} and --seeds {args.seeds} exclude each other: a sweep runs the seeds of "
                  "--seeds; drop --seed")
        given = {key: value for key, value in flags.items() if value is not None}
        flag_keys = set(given)
        config.update(given)
        try:
            config = runner.resolve(config)
        except (ValueError, TypeError) as error:
            _fail(_as_flags(error, flag_keys))
        run_dir = args.out
        if args.main_job:
            run_dir = main_job_dir()
        if run_dir is not None:
            try:
                runner.check_new_run_dir(run_dir)
            except ValueError as error:
                _fail(str(error))
    else:
        config, run_dir, flag_keys = None, args.resume, set()
        if not os.path.isdir(run_dir):
            _fail(f"--resume {run_dir}: no such run directory")
        # A resumed run takes its settings from its config.json: a flag that would change them is an error,
        # not silently ignored. (--generations extends; --cpu-devices must match the record, checked below.)
        ignored = [flag for flag, value in (
            ("--config", args.config), ("--task", args.task), ("--backend", args.backend),
            ("--episode-length", args.episode_length), ("--solver", args.solver), ("--pop-size", args.pop_size),
            ("--sigma", args.sigma), ("--hidden", args.hidden), ("--output-init-scale", args.output_init_scale),
            ("--episodes-per-candidate", args.episodes_per_candidate), ("--eval-every", args.eval_every),
            ("--eval-episodes", args.eval_episodes), ("--no-normalize-obs", args.normalize_obs),
            ("--seed", args.seed), ("--seeds", args.seeds), ("--seeds-per-call", args.seeds_per_call),
            ("--block-size", args.block_size), ("--survival-bonus", args.survival_bonus),
            ("--policy", args.policy), ("--fitness", args.fitness), ("--discount", args.discount),
            ("--out", args.out)) if value is not None]
        if ignored:
            _fail(f"--resume {run_dir} continues the run as its config.json says; {', '.join(ignored)} cannot "
                  "change it (only --generations N, to extend the run to N generations in total)")
        if args.generations is not None and args.generations < 1:
            _fail(f"--generations must be an int >= 1, got {args.generations}")
    # The split must come before anything runs on JAX, and building a brax task does (MJX puts its model on
    # the device): split first, then build.
    _split_cpu(args.cpu_devices, config, run_dir if args.resume is not None else None)
    if config is not None:
        try:
            runner.prepare(config)     # compiles nothing: a bad task, backend, size or block size fails here
        except (ValueError, TypeError) as error:
            _fail(_as_flags(error, flag_keys))

    device = jax.devices()[0]
    # A resumed run is described by its config.json (with the new total of --generations N, if given).
    shown = config if config is not None else _run_record(run_dir).get("config", {})
    if config is None and args.generations is not None and shown:
        shown = {**shown, "generations": args.generations}
    try:
        seeds = (f"seeds {runner.format_seeds(shown['seeds'])}" if shown.get("seeds") is not None
                 else f"seed {shown['seed']}")
        header = (f"{shown['task']}, {shown['solver']} pop {shown['pop_size']}, {runner.describe_policy(shown)}, "
                  f"{shown['generations']} generations, {seeds}")
    except (KeyError, TypeError, IndexError):
        header = None              # an unreadable record: train's own checks say what is wrong with it
    if header is not None:
        print(f"evojax_rl train: {header}, on {device.platform} ({device.device_kind})"
              + (f" x{len(jax.devices())}, population sharded" if len(jax.devices()) > 1 else "")
              + (f", run directory {run_dir}" if run_dir else ""),
              flush=True)
    if config is not None:
        hint = block_size_hint(config, device.platform, len(jax.devices()))
        if hint:
            print(hint, flush=True)
    eval_episodes = shown.get("eval_episodes", 0)

    def bar(status, chunk_done=True):
        """On a terminal: one line redrawn in place, with a bar; elsewhere plain lines."""
        if not sys.stdout.isatty():
            print(runner.progress_line(status, eval_episodes), flush=True)
            return
        done = status["generation"] / status["generations"]
        filled = int(30 * done)
        centre = "—" if status["eval_mean"] != status["eval_mean"] else f"{status['eval_mean']:.1f}"  # NaN: none yet
        print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {status['generation']}/{status['generations']} "
              f"best {status['max_return']:.1f} mean {status['mean_return']:.1f} centre {centre} "
              f"| {status['steps_per_s']:,.0f} steps/s | ETA {status['eta_s']:.0f} s ", end="", flush=True)
        if chunk_done and status["generation"] >= status["generations"]:
            print()

    try:
        runner.train(config, run_dir, resume=args.resume is not None,
                     generations=args.generations if args.resume is not None else None,
                     log=lambda line: print(line, flush=True),
                     progress=bar, live=(lambda status: bar(status, chunk_done=False)) if sys.stdout.isatty() else None)
    except runner.Interrupted as stopped:
        print(f"evojax-rl: {stopped}; checkpoint written, continue with: evojax-rl train --resume {run_dir}",
              flush=True)
        return 130
    except CheckpointError as error:
        _fail(str(error))
    except ValueError as error:   # a resumed run's config is checked inside train (e.g. --generations 0)
        if args.resume is None:
            raise
        _fail(_as_flags(error, {"generations"} if args.generations is not None else ()))
    if args.main_job:
        print(write_main_job_report(run_dir), flush=True)
    return 0


MAIN_JOB_RUNS = "runs"


def main_job_dir() -> str:
    """A fresh ``runs/main-job-<UTC time>`` for the bare ``evojax-rl`` (suffixed if that second is taken)."""
    base = os.path.join(MAIN_JOB_RUNS, time.strftime("main-job-%Y%m%d-%H%M%S", time.gmtime()))
    run_dir, suffix = base, 1
    while os.path.exists(run_dir):
        suffix += 1
        run_dir = f"{base}-{suffix}"
    return run_dir


def write_main_job_report(run_dir: str) -> str:
    """Writes RUN_DIR/report (table, and learning curves when matplotlib is installed); returns the line."""
    from evojax_rl.report import matplotlib_available, write_report

    out = os.path.join(run_dir, "report")
    plots = matplotlib_available()
    write_report([run_dir], out, plots=plots)
    where = os.path.join(out, "report.md")
    if plots:
        return f"report: {where} (table and learning curves)"
    return (f"report: {where} (table; for the learning curves install matplotlib, pip install matplotlib, "
            f"then: evojax-rl report {run_dir} --out {out})")


def run_functions(args) -> int:
    solver_names = _names(args.solvers, solvers.NAMES, "solver")
    function_names = _names(args.functions, functions.NAMES, "function")
    if args.dimension < 1:
        raise SystemExit(f"evojax-rl: error: --dimension must be >= 1, got {args.dimension}")
    if args.generations < 1:
        raise SystemExit(f"evojax-rl: error: --generations must be >= 1, got {args.generations}")

    objectives = []
    for function_name in function_names:   # every input is checked before anything is compiled
        try:
            objectives.append(functions.make(function_name, args.dimension, shift=args.shift,
                                             rotation=args.seed if args.rotate else None))
        except ValueError as error:
            raise SystemExit(f"evojax-rl: error: {error}") from None

    device = jax.devices()[0]
    print(f"evojax_rl on {device.platform} ({device.device_kind}), jax {jax.__version__}; "
          f"d={args.dimension}, {args.generations} generations, seed {args.seed}")
    print("f - f* is the gap to the known optimum (lower is better); 'center' is what a solver would deploy.\n")
    header = ("| solver | function | pop | evaluations | best f - f* | center f - f* | seconds (with compile) |\n"
              "| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    print(header, flush=True)
    key = jax.random.PRNGKey(args.seed)
    below = []   # functions on which a solver went below the known minimum (left a box outside which f drops)
    for objective in objectives:
        low, high = objective.bounds
        # The start is drawn from the function's usual box; a --shift moves the optimum, not the box.
        start = jax.random.uniform(jax.random.fold_in(key, 1), (args.dimension,), minval=low, maxval=high)
        fitness = functions.as_fitness(objective)
        for solver_name in solver_names:
            solver = solver_for_function(solver_name, objective)
            began = time.perf_counter()
            result = optimize(solver, fitness, start, generations=args.generations, key=key)
            best = -float(result.metrics.best_fitness[-1]) - objective.optimum_value
            center = -float(result.metrics.center_fitness[-1]) - objective.optimum_value
            seconds = time.perf_counter() - began
            # f - f* < 0 is no gap: the solver found points below the box's minimum, outside the box.
            mark = lambda gap: f"{gap:.3g}" + ("†" if gap < 0 else "")  # noqa: E731
            if min(best, center) < 0 and objective.name not in below:
                below.append(objective.name)
            print(f"| {solver_name} | {objective.name} | {solver.pop_size} | {solver.pop_size * args.generations} | "
                  f"{mark(best)} | {mark(center)} | {seconds:.1f} |", flush=True)
    for name in below:
        low, high = next(o.bounds for o in objectives if o.name == name)
        print(f"\n† below {name}'s known minimum: the solver left its box [{low:g}, {high:g}] (per coordinate), "
              f"outside which {name} is lower still (schwefel is unbounded below there); not a gap to the optimum")
    return 0


if __name__ == "__main__":
    sys.exit(main())
