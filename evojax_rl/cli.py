"""Command line: ``evojax-rl`` (or ``python -m evojax_rl``).

- ``evojax-rl`` / ``evojax-rl train``: evolve a policy on a task (default: brax inverted_pendulum on MJX with
  SNES, about a minute on a 2-core CPU) and print progress and the deployed policy's evaluation; the bare
  ``evojax-rl`` (the main job) also keeps its run in ``runs/main-job-<UTC time>/`` and writes its report there;
- ``evojax-rl functions``: optimise benchmark functions with every solver and print a results table.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import sys
import time
import warnings

import jax
import numpy as np

from evojax_rl import functions, solvers
from evojax_rl.checkpoint import CheckpointError
from evojax_rl.distributed import ProcessLost
from evojax_rl.tasks.gymnasium import WorkerError
from evojax_rl.optimize import optimize
from evojax_rl.render import FORMATS as RENDER_FORMATS, MP4_EXTRA as RENDER_EXTRA
from evojax_rl.suggest import closest_hint

DEFAULT_FUNCTIONS = ("sphere", "rosenbrock", "rastrigin")
# evojax_rl.world_models.pipeline.STAGES, spelled here so that --help does not import flax
WORLD_MODELS_STAGES = ("collect", "train-vae", "train-mdnrnn", "evolve", "eval", "dream", "iterate")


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
    _add_train_arguments(train)
    evaluate = commands.add_parser("eval", help="score a run's deployed parameters on fresh episodes",
                                   description="Score the centre (or, with --best, the best candidate) of the "
                                               "run's last checkpoint on fresh episodes; writes RUN_DIR/eval.json.")
    evaluate.add_argument("run_dir", metavar="RUN_DIR")
    evaluate.add_argument("--episodes", type=int, default=100, help="fresh episodes (default: 100)")
    evaluate.add_argument("--best", action="store_true", help="score the best candidate instead of the centre")
    evaluate.add_argument("--seed", type=int, default=12345, help="seed of the evaluation episodes")
    commands.add_parser("list", help="list solvers, tasks, policies and fitness variants")
    render = commands.add_parser(
        "render", help="replay the deployed policy: HTML, GIF or MP4 for brax, GIF or MP4 for classic control",
        description="Run one fresh episode of the run's deployed parameters and write RUN_DIR/replay.FORMAT: "
                    "html (brax's viewer page, which loads its scripts from brax's CDN), gif or mp4 (brax: drawn "
                    "offline by MuJoCo's renderer on the OpenGL backend MUJOCO_GL names, egl or osmesa, both "
                    "tried when unset; classic control: drawn with Pillow). mp4 needs the render extra: "
                    f"{RENDER_EXTRA}.")
    render.add_argument("run_dir", metavar="RUN_DIR")
    render.add_argument("--format", default=None, metavar="FORMAT",
                        help=f"one of {', '.join(RENDER_FORMATS)} (default: html for brax tasks, gif for classic "
                             "control)")
    render.add_argument("--best", action="store_true", help="replay the best candidate instead of the centre")
    render.add_argument("--seed", type=int, default=0, help="seed of the replayed episode")
    report = commands.add_parser("report", help="markdown table and PNG learning curves over run directories",
                                 description="Group run directories by task and solver (each one a seed) and "
                                             "write report.md and PNG learning curves to --out.")
    report.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    report.add_argument("--out", required=True, metavar="DIR", help="where report.md and the PNGs go")
    report.add_argument("--threshold", type=float, default=None,
                        help="evaluation return whose first crossing gives env steps and wall time to threshold")
    worldmodels = commands.add_parser(
        "worldmodels", help="World Models (Ha & Schmidhuber 2018): collect, train V and M, evolve C, evaluate",
        description="The World Models pipeline in RUN_DIR, stage by stage (evojax_rl.world_models.pipeline): "
                    "collect random rollouts into shards, train V (the VAE) and M (the MDN-RNN), evolve C in the "
                    "real environment or in M's dream, score it on fresh real episodes, and draw GIFs of a dreamed "
                    "and a real episode (dream). Each stage skips itself "
                    "when its outputs exist; 'run' does every stage still to do.")
    worldmodels.add_argument("stage", choices=("run", *WORLD_MODELS_STAGES), metavar="STAGE",
                             help="run (every stage), " + ", ".join(WORLD_MODELS_STAGES))
    worldmodels.add_argument("run_dir", metavar="RUN_DIR")
    worldmodels.add_argument("--config", default=None, metavar="FILE",
                             help="TOML file of world models keys (evojax_rl.world_models.pipeline.WorldModelsConfig); "
                                  "needed for a new RUN_DIR, else it must match RUN_DIR/config.json")
    worldmodels.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                             help="a key's value, read as TOML (e.g. --set temperature=1.15), over --config")
    functions_parser = commands.add_parser(
        "functions", help="optimise benchmark functions with every solver and print a table",
        description="Optimise benchmark functions with every evojax_rl solver and print a results table. "
                    "Each (solver, function) run is one jit-compiled lax.scan over generations.")
    _add_function_arguments(functions_parser)
    return parser


def _add_train_arguments(train: argparse.ArgumentParser) -> None:
    """One flag per config key (evojax_rl.config.flags), plus the run's own: --config, --set, --cpu-devices, --out
    and --resume. Defaults are None, so that a flag given can be told from one left out: given flags override
    --set, which overrides the --config file, which overrides the config's defaults."""
    from evojax_rl import config

    train.add_argument("--config", default=None, metavar="FILE",
                       help="TOML (or YAML, with pyyaml installed) file of config keys: " + ", ".join(config.KEYS))
    train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="a config key's value, read as TOML (e.g. --set sigma=0.02 --set hidden=[32,32] --set "
                            "solver_options.learning_rate=0.01); over --config, under the key's own flag")
    for entry in config.flags():
        default = entry["default"]
        shown = "absent" if default is None else ",".join(map(str, default)) if isinstance(default, list) else default
        text = f"{entry['help']} (default: {shown})"
        if entry["kind"] is bool:
            train.add_argument(entry["flag"], dest=entry["key"], action=argparse.BooleanOptionalAction,
                               default=None, help=text)
        elif entry["kind"] in ("ints", "seeds"):
            train.add_argument(entry["flag"], dest=entry["key"], default=None, help=text)
        else:
            train.add_argument(entry["flag"], dest=entry["key"], type=entry["kind"], default=None, help=text)
    train.add_argument("--cpu-devices", metavar="N",
                       help="on a CPU, split it into N JAX devices and shard the population over them (2-4x "
                            "faster brax generations on several cores); N must divide the population; 'auto': "
                            "the most usable cores that divide it. Default 1 (a resumed run keeps its recorded "
                            "count; evojax_rl.cpu says why it is opt-in). No effect on a GPU")
    train.add_argument("--distributed", action="store_true", default=False,
                       help="one process of a multi-process run (several hosts): join JAX's distributed runtime "
                            "(JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID, or a SLURM/Open MPI "
                            "launch) and shard the population over every process's devices; process 0 writes "
                            "the run directory. Every process runs the same command (and --resume)")
    train.add_argument("--out", default=None, metavar="RUN_DIR",
                       help="write config.json, metrics.jsonl and a checkpoint after every --eval-every "
                            "generations here; SIGINT/SIGTERM stop after the next checkpoint")
    train.add_argument("--resume", default=None, metavar="RUN_DIR",
                       help="continue the run in RUN_DIR from its checkpoint (its config.json is used; "
                            "--generations N extends it to N in total); the metrics equal those of an "
                            "uninterrupted run. A run stopped before its first checkpoint starts again from "
                            "generation 0")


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
    if not argv or argv[0] not in ("train", "functions", "eval", "list", "report", "render", "worldmodels", "-h",
                                   "--help"):
        argv = ["train", *argv]
    args = build_parser().parse_args(argv)
    # The bare `evojax-rl` (the README's main job) keeps its run and writes a report: see run_train.
    args.main_job = main_job
    commands = {"functions": run_functions, "eval": run_eval, "list": lambda args: run_list(), "report": run_report,
                "render": run_render, "train": run_train, "worldmodels": run_worldmodels}
    try:
        return commands[args.command](args)
    except KeyboardInterrupt:   # Ctrl-C where no handler notes it (train notes it from its first line on)
        print(INTERRUPTED.get(args.command, INTERRUPTED[None]).format(command=args.command), file=sys.stderr,
              flush=True)
        return 130


# The one line a command prints on Ctrl-C (exit code 130), instead of a traceback.
INTERRUPTED = {
    "functions": "evojax-rl functions: interrupted (Ctrl-C); the rows above are the runs that finished",
    None: "evojax-rl {command}: interrupted (Ctrl-C)",
}


def read_config_file(path: str) -> dict:
    """A TOML or YAML config file as a dict (its keys are checked by evojax_rl.config.resolve)."""
    from evojax_rl import config

    try:
        return config.read_file(path)
    except ValueError as error:
        _fail(str(error))


def _set_values(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as a dict, each value read as TOML (a bare word is a string)."""
    import tomllib

    values = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            _fail(f"--set takes KEY=VALUE, got {item!r}")
        try:
            values[key.strip()] = tomllib.loads(f"value = {text}")["value"]
        except tomllib.TOMLDecodeError:
            values[key.strip()] = text
    return values


def run_worldmodels(args) -> int:
    from evojax_rl.world_models import pipeline

    given = {}
    if args.config is not None:
        given.update(read_config_file(args.config))
    given.update(_set_values(args.set))
    try:
        config = pipeline.WorldModelsConfig.from_dict(given) if given else None
        stages = pipeline.STAGES if args.stage == "run" else (args.stage,)
        from evojax_rl.progress import StageBars
        with StageBars() as bars:
            config = pipeline.run(args.run_dir, config, stages=stages, log=bars.print, progress=bars.update)
    except (ValueError, FileNotFoundError, ImportError) as error:
        _fail(str(error))
    outputs = {"eval": "eval.json", "evolve": "evolve.json"}
    for stage, name in outputs.items():
        path = os.path.join(args.run_dir, name)
        if (args.stage in ("run", stage)) and os.path.exists(path):
            with open(path) as file:
                record = json.load(file)
            if stage == "eval":
                print(f"{args.run_dir}: C on {record['episodes']} real episodes: {record['mean']:.2f} +- "
                      f"{record['std']:.2f}")
            elif record["evaluations"]:
                last = record["evaluations"][-1]
                print(f"{args.run_dir}: C's centre after {last['generation']} generations ({record['train_in']}): "
                      f"{last['mean']:.2f} +- {last['std']:.2f}")
    return 0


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


# `evojax-rl list`'s lines on the task names no list holds.
LIST_GYMNAX = "gymnax:<id> (any gymnax id, e.g. gymnax:CartPole-v1; pure JAX, like the classic tasks)"
NO_GYMNAX = "gymnax is not installed: pip install 'evojax_rl[gymnax]'"
LIST_USER_TASK = ("MODULE:CALLABLE (a task of your own, e.g. my_tasks:make_task: a callable, in a module importable "
                  "from the working directory or sys.path, that returns an evojax_rl.tasks.Task)")


def gymnax_ids() -> list[str] | None:
    """The ids gymnax registers (each a task as ``gymnax:<id>``), or None when gymnax is not installed."""
    try:
        import gymnax
    except ImportError:
        return None
    return list(gymnax.registered_envs)


def run_list() -> int:
    from evojax_rl import policies, tasks
    from evojax_rl.rollout import FITNESS_VARIANTS

    print("solvers:  " + ", ".join(solvers.ALL_NAMES))
    print("tasks:    " + ", ".join(tasks.names()) + ", gymnasium:<id> (any Gymnasium id, e.g. "
          "gymnasium:LunarLander-v3; episodes on the host)")
    ids = gymnax_ids()
    print(f"          {LIST_GYMNAX}" + ("" if ids is not None else f" ({NO_GYMNAX})"))
    if ids is not None:
        print(f"          gymnax ids: {', '.join(ids)}")
    print(f"          {LIST_USER_TASK}")
    print("backends: " + ", ".join(tasks.BACKENDS) + " (brax tasks)")
    print("policies: " + ", ".join(policies.NAMES) + ", " + ", ".join(
        f"{name} (with solver {name}, its default there)" for name in policies.SIZED))
    print("fitness:  " + ", ".join(FITNESS_VARIANTS))
    from evojax_rl.tasks import biped_body
    from evojax_rl.tasks.bodies import PRESETS

    def envs_of(name):
        bipeds = list(biped_body.TASK_NAMES) if name in biped_body.PRESETS else []
        return ", ".join([*PRESETS[name], *bipeds])
    print("bodies:   " + "; ".join(f"{name} ({envs_of(name)})" for name in PRESETS)
          + " — --body NAME puts the body in the genome, with --randomize-body (brax) draws one per episode")
    return 0


def load_run(run_dir: str):
    """(config, prepared layers, carry, metadata) of a run directory's last checkpoint; bad input stops with
    one line naming the directory or the file."""
    from evojax_rl import checkpoint, config as config_lib, rundir, runner

    try:
        record = rundir.read_record(run_dir)
        config = config_lib.from_record(record["config"])
    except ValueError as error:
        _fail(str(error))
    sweep = rundir.sweep_of(run_dir, record)
    if sweep is not None:
        # One seed of a sweep: its carry is in the sweep's checkpoint, with every other seed's.
        _fail(f"{run_dir} is seed {config.seed} of the sweep {sweep}, whose checkpoint holds every seed: "
              f"run the command on {sweep} (eval scores each seed; render replays its first)")
    if not os.path.exists(os.path.join(run_dir, rundir.CHECKPOINT)):
        _fail(f"{run_dir} has no checkpoint yet (its run stopped before the first one, or has not reached it): "
              f"evojax-rl train --resume {rundir.shown_path(run_dir)} trains it from generation 0")
    quiet_start_up(config.task)
    try:
        prepared = runner.prepare(config)
    except (ValueError, FileNotFoundError) as error:   # e.g. a classification run's data_dir gone since
        _fail(f"{run_dir}: {error}")
    try:
        carry, meta = runner.load_carry(run_dir, prepared)
    except checkpoint.CheckpointError as error:
        _fail(str(error))
    return config, prepared, carry, meta


def run_render(args) -> int:
    if args.format is not None and args.format not in RENDER_FORMATS:
        _fail(f"--format must be one of {', '.join(RENDER_FORMATS)}, got {args.format!r}"
              f"{closest_hint(args.format, RENDER_FORMATS)}")
    from evojax_rl import config as config_lib, render

    config, prepared, carry, meta = load_run(args.run_dir)
    task, policy, solver = prepared.task, prepared.policy, prepared.solver
    if task.host_rollout is not None:
        _fail(f"no replay for task {task.name!r}: its episodes run in Gymnasium, on the host; brax and "
              "classic-control tasks can be rendered (evojax_rl.load(RUN_DIR).act drives a Gymnasium env made with "
              "render_mode='rgb_array')")
    which = ""
    if config.sweep:   # a sweep: replay its first seed
        carry = jax.tree_util.tree_map(lambda leaf: leaf[0], carry)
        which = f" (seed {config.seeds[0]}, the first of the sweep's {len(config.seeds)})"
    classic, brax = task.name in render.CLASSIC_DRAWN, config_lib.is_brax_task(config.task)
    if not (classic or brax):
        _fail(f"no replay for task {task.name!r}: brax and classic-control tasks can be rendered")
    fmt = args.format or ("gif" if classic else "html")
    if classic and fmt == "html":
        _fail(f"--format html is brax's viewer page, for brax tasks; task {task.name!r} is classic control: "
              f"choose --format gif or --format mp4")
    params = solver.best(carry.solver_state)[0] if args.best else solver.center(carry.solver_state)
    states, steps, total = render.record_episode(task, policy, params, carry.obs_stats,
                                                 jax.random.PRNGKey(args.seed), prepared.rollout)
    path = os.path.join(args.run_dir, f"replay.{fmt}")
    try:
        if classic:
            render.classic_video(task.name, states, steps, path, fmt=fmt)
        elif fmt == "html":
            with open(path, "w") as file:
                file.write(render.brax_html(config.task.split(":")[-1], config.backend, states))
        else:
            render.brax_video(config.task.split(":")[-1], config.backend, states, steps, path, fmt=fmt)
    except (render.RenderError, ImportError) as error:      # no OpenGL for MuJoCo; mp4 without imageio
        _fail(str(error))
    print(f"{args.run_dir}{which}: replayed one episode of {steps} steps, return {total:.1f}; wrote {path}")
    return 0


def run_eval(args) -> int:
    from evojax_rl import across_seeds
    from evojax_rl.evolve import compiled, make_evaluation
    from evojax_rl.runner import format_scores
    from evojax_rl.tasks.base import evaluation_task, score_tasks

    if args.episodes < 1:
        _fail(f"--episodes must be >= 1, got {args.episodes}")
    config, prepared, carry, meta = load_run(args.run_dir)
    pick = prepared.solver.best if args.best else prepared.solver.center
    evaluate = make_evaluation(evaluation_task(prepared.task), prepared.policy, episodes=args.episodes,
                               rollout=prepared.rollout)
    key = jax.random.PRNGKey(args.seed)
    # The task's scores (a classification task's train and test accuracy): one pass each, as in training.
    scorers = {name: make_evaluation(scorer, prepared.policy, episodes=1,
                                     rollout=prepared.rollout.replace(episode_length=None))
               for name, scorer in score_tasks(prepared.task)}
    if not config.sweep:
        params = pick(carry.solver_state)
        params = params[0] if args.best else params
        run = lambda function: np.asarray(compiled(function, prepared.task)(params, carry.obs_stats, key))[None]  # noqa: E731
    else:                             # every seed of a sweep, on the same fresh episodes
        chosen = jax.vmap(pick)(carry.solver_state)
        chosen = chosen[0] if args.best else chosen
        run = lambda function: np.asarray(compiled(function, prepared.task, batched=True,  # noqa: E731
                                                   in_axes=(0, 0, None))(chosen, carry.obs_stats, key))
    returns = run(evaluate)
    scores = {name: run(scorer)[:, 0] for name, scorer in scorers.items()}   # [seeds]
    report = {"generation": meta["generation"], "parameters": "best" if args.best else "center",
              "episodes": args.episodes, "seed": args.seed}
    if config.sweep:   # across seeds (evojax_rl.across_seeds), as the sweep's final line and the report
        figure = across_seeds.summarize(returns.mean(axis=1), config.seeds)
        report.update(mean=figure.mean, std=figure.std, std_across="seeds", definition=across_seeds.DEFINITION,
                      per_seed_mean=dict(zip(map(str, figure.seeds), figure.values)))
        figures = f"mean return {across_seeds.describe(figure)}, each seed's mean over {args.episodes} fresh episodes"
    else:
        report.update(mean=float(returns.mean()), std=float(returns.std()), std_across="episodes")
        figures = f"mean return {report['mean']:.1f} ± {report['std']:.1f} over {args.episodes} fresh episodes"
    report.update({name: float(values.mean()) for name, values in scores.items()})   # a sweep: mean over seeds
    with open(os.path.join(args.run_dir, "eval.json"), "w") as file:
        json.dump(report, file, indent=1)
    shown = format_scores({name: report[name] for name in scores})
    print(f"{args.run_dir}: {report['parameters']} after generation {meta['generation']}: {figures}"
          + (f"; {shown}" if shown else "") + " (eval.json)")
    return 0


def block_size_hint(config, platform: str, devices: int) -> str | None:
    """A suggestion to simulate the episodes in blocks, where experiments/RESULTS.md measured it to pay: a
    CPU split into several devices, more than 256 episodes per device and no ``block_size`` given."""
    from evojax_rl import config as config_lib

    config = config_lib.resolve(config)
    episodes = config.pop_size * config.rollout.episodes_per_candidate
    block = 128 * devices
    physics = config_lib.is_brax_task(config.task)   # where blocks were measured (a host task has none at all)
    if (not physics or platform != "cpu" or devices < 2 or config.rollout.block_size is not None
            or episodes <= 256 * devices or episodes % block):
        return None
    return (f"hint: {episodes} episodes over {devices} CPU devices; --block-size {block} (128 episodes per device "
            "at a time) ran such brax generations 1.6-1.9x faster on spring, 1.2x on mjx (experiments/RESULTS.md); "
            "results then agree with the unblocked run up to float rounding")


def _fail(message: str):
    raise SystemExit(f"evojax-rl: error: {message}")


def _run_record(run_dir: str) -> dict:
    """RUN_DIR/config.json of a run being resumed: its "config" plus versions, device and CPU split; a
    missing, unreadable or config-less file stops the command with a message naming it."""
    from evojax_rl import rundir

    try:
        return rundir.read_record(run_dir)
    except ValueError as error:
        _fail(f"--resume {error}")


# Known start-up noise of the physics packages, silenced in the CLI only (a library user keeps every message):
# mujoco.mjx prints why its optional warp backend (NVIDIA Warp, which we do not use) did not import; brax
# warns on every environment it builds that its pipelines are no longer maintained (we use them as they are),
# and its MJX pipeline reads a field that mujoco deprecates (shown where DeprecationWarnings are, e.g. -W default).
WARP_IMPORT_NOISE = re.compile(r"Failed to import (warp|mujoco_warp): .*")
BRAX_WARNINGS = (
    (r"Brax System, piplines and environments are not actively being maintained", UserWarning, r"brax\.io\.mjcf"),
    (r"Accessing `contact` directly from `Data` is deprecated", DeprecationWarning, r"brax\.mjx\.pipeline"),
)


def quiet_start_up(task: str | None) -> None:
    """Drops the known start-up messages of a brax task (and nothing else); a no-op for other tasks.

    Call it after the CPU split, where the task is about to be built: importing mujoco.mjx may initialise JAX."""
    from evojax_rl.config import is_brax_task

    if not isinstance(task, str) or not is_brax_task(task):
        return
    for message, category, module in BRAX_WARNINGS:
        warnings.filterwarnings("ignore", message=message, category=category, module=module)
    if "mujoco.mjx" in sys.modules:
        return
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            import mujoco.mjx  # noqa: F401
    except ImportError:
        pass                    # the task's own import says what is missing, with the installed versions
    finally:
        for line in printed.getvalue().splitlines():
            if not WARP_IMPORT_NOISE.fullmatch(line):
                print(line, flush=True)


def _split_cpu(requested: str | None, pop_size: int | None, resumed_dir: str | None) -> None:
    """Splits the CPU into devices before anything runs on JAX (see :mod:`evojax_rl.cpu`).

    A resumed run takes the count its config.json recorded, so that it continues bit for bit."""
    from evojax_rl import cpu

    recorded = None
    if resumed_dir is not None:
        saved = _run_record(resumed_dir)
        pop_size, recorded = saved["config"].get("pop_size"), saved.get("cpu_devices")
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


def _join_processes(config) -> None:
    """``--distributed``: joins JAX's distributed runtime (:func:`evojax_rl.distributed.initialize`); a missing
    or malformed launch, or a host task, fails here, before anything compiles."""
    from evojax_rl import distributed
    from evojax_rl.config import is_gymnasium_task

    if config is not None and is_gymnasium_task(config.task):
        _fail(f"--distributed: task {config.task!r} runs its episodes on this host's Gymnasium workers, which a "
              "multi-process run cannot share out; run it in one process (--workers sets its worker count)")
    try:
        distributed.initialize()
    except (ValueError, RuntimeError) as error:
        _fail(f"--distributed: {error}")


def _config_from_flags(args):
    """The run's config from --config, --set and the key flags, every check done (nothing compiled): errors
    name the flag for a value given as a flag and the key for one from the file or --set."""
    from evojax_rl import config as config_lib

    flagged = {}
    for entry in config_lib.flags():
        value = getattr(args, entry["key"])
        if value is None:
            continue
        try:
            if entry["kind"] == "ints":
                value = [int(h) for h in value.split(",") if h.strip()]
            elif entry["kind"] == "seeds":
                value = config_lib.parse_seeds(value)
        except ValueError:
            _fail(f"--seeds must look like 0-9 or 0,3,5, got {value!r}" if entry["kind"] == "seeds" else
                  f"{entry['flag']} must be comma-separated positive ints, got {value!r}")
        flagged[entry["key"]] = value
    if args.seeds is not None and args.seed is not None:
        _fail(f"--seed {args.seed} and --seeds {args.seeds} exclude each other: a sweep runs the seeds of "
              "--seeds; drop --seed")
    try:
        settings = config_lib.parse_settings(args.set)
        base = config_lib.MAIN_JOB if args.main_job else {}
        values = config_lib.merge(base, read_config_file(args.config) if args.config else {}, settings, flagged)
        return config_lib.resolve(values, names=config_lib.Names(flags=flagged, cli=True))
    except (ValueError, TypeError) as error:
        _fail(str(error))


def _refuse_changes_on_resume(args) -> None:
    """A resumed run takes its settings from its config.json: a flag that would change them is an error, not
    silently ignored (--generations extends; --cpu-devices must match the record, checked by the split)."""
    from evojax_rl import config as config_lib

    given = [("--config", args.config), ("--set", args.set or None)] + [
        (entry["flag"] if not (entry["kind"] is bool and getattr(args, entry["key"]) is False)
         else "--no-" + entry["flag"][2:], getattr(args, entry["key"]))
        for entry in config_lib.flags() if entry["key"] != "generations"] + [("--out", args.out)]
    ignored = [flag for flag, value in given if value is not None]
    if ignored:
        _fail(f"--resume {args.resume} continues the run as its config.json says; {', '.join(ignored)} cannot "
              "change it (only --generations N, to extend the run to N generations in total)")
    if args.generations is not None and args.generations < 1:
        _fail(f"--generations must be an int >= 1, got {args.generations}")


def run_train(args) -> int:
    """Resolves the flags into a config (every check before anything compiles) and runs it.

    SIGINT/SIGTERM are noted from here on (:class:`evojax_rl.runner.StopRequest`), start-up and compilation
    included, and acknowledged with one line at once; the run stops before writing anything when one came
    during start-up, else after the running chunk's checkpoint (exit code 130 either way)."""
    from evojax_rl import runner

    with runner.StopRequest(notify=_print_line) as stop:
        return _run_train(args, stop)


def _print_line(line: str) -> None:
    print(line, flush=True)


def _run_train(args, stop) -> int:
    from evojax_rl import rundir, runner

    prepared = None
    if args.resume is None:
        config = _config_from_flags(args)
        run_dir = main_job_dir() if args.main_job else args.out
        if run_dir is not None:
            try:
                rundir.check_new(run_dir)
            except ValueError as error:
                _fail(str(error))
    else:
        config, run_dir = None, args.resume
        if not os.path.isdir(run_dir):
            _fail(f"--resume {run_dir}: no such run directory")
        _refuse_changes_on_resume(args)
    # The split must come before anything runs on JAX, and building a brax task does (MJX puts its model on
    # the device): split first, then build.
    _split_cpu(args.cpu_devices, config.pop_size if config is not None else None,
               run_dir if args.resume is not None else None)
    if args.distributed:   # after the split (it sets this process's device count), before anything runs on JAX
        _join_processes(config)
    recorded = _run_record(run_dir).get("config") if config is None else None
    quiet_start_up(config.task if config is not None else recorded.get("task") if isinstance(recorded, dict) else None)
    if config is not None:
        try:
            prepared = runner.prepare(config)     # compiles nothing: a bad task or size fails here
        except (ValueError, TypeError, FileNotFoundError) as error:   # the last: a data set's missing file
            _fail(str(error))

    device = jax.devices()[0]
    # A resumed run is described by its config.json (with the new total of --generations N, if given).
    shown = config.to_dict() if config is not None else _run_record(run_dir).get("config", {})
    if config is None and args.generations is not None and shown:
        shown = {**shown, "generations": args.generations}
    try:
        seeds = (f"seeds {runner.format_seeds(shown['seeds'])}" if shown.get("seeds") is not None
                 else f"seed {shown['seed']}")
        header = (f"{shown['task']}, {shown['solver']} pop {shown['pop_size']}, {runner.describe_policy(shown)}, "
                  f"{shown['generations']} generations, {seeds}")
    except (KeyError, TypeError, IndexError):
        header = None              # an unreadable record: train's own checks say what is wrong with it
    main = jax.process_index() == 0        # across processes, process 0 speaks for the run
    processes = f" over {jax.process_count()} processes" if jax.process_count() > 1 else ""
    if header is not None and main:
        print(f"evojax_rl train: {header}, on {device.platform} ({device.device_kind})"
              + (f" x{len(jax.devices())}{processes}, population sharded" if len(jax.devices()) > 1 else "")
              + (f", run directory {run_dir}" if run_dir else ""),
              flush=True)
    if config is not None and main:
        hint = block_size_hint(config, device.platform, len(jax.devices()))
        if hint:
            print(hint, flush=True)
    eval_episodes = shown.get("eval_episodes", 0)

    from evojax_rl.progress import Display

    try:
        with Display(eval_episodes) as display:      # stopped before any message below: each has its own line
            # While the bar is drawn, the signal's acknowledgement goes through the display, above the bar on a
            # line of its own (a plain print reaches it through rich's redirection of sys.stdout, which holds
            # only while sys.stdout is not already someone's proxy: this does not rely on it).
            stop.notify = display.print
            try:
                runner.train(config, run_dir, resume=args.resume is not None,
                             generations=args.generations if args.resume is not None else None,
                             log=display.print, prepared=prepared, stop=stop, progress=display.chunk,
                             live=display.live if display.live_wanted else None)
            finally:
                stop.notify = _print_line
    except runner.Interrupted as stopped:
        if main:
            print(f"evojax-rl: {stopped}{_after_interruption(stopped, run_dir, args.resume is not None)}",
                  flush=True)
        return 130
    except ProcessLost as error:   # every process says it: any of them may be the one whose log is read
        print(f"evojax-rl: error: {error}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        # Exit now: JAX's exit handler would wait for the lost process at its shutdown barrier, then abort
        # with a page of runtime logs below this message. Everything of the run is written and closed.
        os._exit(1)
    except KeyboardInterrupt:   # a second Ctrl-C (runner.StopRequest): stopped at once, mid-chunk
        kept = run_dir is not None and os.path.exists(os.path.join(run_dir, rundir.CONFIG))
        print("evojax-rl: stopped at once by a second Ctrl-C"
              + (f"; continue with: evojax-rl train --resume {rundir.shown_path(run_dir)} (from its last checkpoint, "
                 "or from generation 0 if it has none)" if kept else ""), flush=True)
        return 130
    except CheckpointError as error:
        _fail(str(error))
    except WorkerError as error:   # a Gymnasium environment raised or its worker died: the checkpoint stands
        _fail(f"{error}\nthe run stopped; its last checkpoint is intact"
              + (f": continue with evojax-rl train --resume {rundir.shown_path(run_dir)}" if run_dir else ""))
    except (ValueError, FileNotFoundError) as error:   # a resumed run's config is checked inside train (e.g.
        if args.resume is None:                         # --generations 0), its data set read there
            raise
        _fail(str(error))
    if args.main_job:
        print(write_main_job_report(run_dir), flush=True)
    return 0


def _after_interruption(stopped, run_dir: str | None, resumed: bool) -> str:
    """What the line on a stopped run adds: where it stands and the ``--resume`` that continues it, with a
    path that works from the current directory."""
    from evojax_rl.rundir import shown_path

    if run_dir is None:
        return " (no --out: nothing was kept)"
    distributed = jax.process_count() > 1
    resume = f"evojax-rl train{' --distributed' if distributed else ''} --resume {shown_path(run_dir)}" + (
        " in every process" if distributed else "")
    if stopped.generation is not None:
        return f"; checkpoint written, continue with: {resume}"
    return f"; continue with: {resume}" if resumed else ""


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
