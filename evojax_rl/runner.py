"""A training run with a run directory: resolved config, per-generation metrics, checkpoints, exact resume.

:func:`train` composes :mod:`evojax_rl.config` (what to run), :func:`evojax_rl.evolve` (running it) and
:mod:`evojax_rl.rundir` (the files: config.json, metrics.jsonl, checkpoint, TensorBoard, summary).

A checkpoint is written after every chunk of ``eval_every`` generations (after its metric lines, so a crash
between the two loses nothing); SIGINT and SIGTERM (:class:`StopRequest`, installed before anything else)
stop the run before it writes anything when they come during start-up, else at the end of the running chunk,
after its checkpoint. :func:`train` with ``resume=True`` reloads the checkpoint, drops metric lines written after it,
and continues: every key derives from the seed and the generation index, so the metrics equal those of an
uninterrupted run (wall times aside). With ``generations=N`` it also extends a run, finished or not, to N
generations in total: the metrics equal those of a run configured for N from the start, as long as its
chunks fell alike (``eval_every`` divides the generations it had).
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Mapping, NamedTuple

import jax
import numpy as np

from evojax_rl import across_seeds, checks, datasets, distributed, policies, rundir, solvers, tasks
from evojax_rl import config as config_lib
from evojax_rl.config import RunConfig, describe_policy, is_brax_task  # noqa: F401 (the runner's vocabulary)
from evojax_rl.suggest import closest_hint
from evojax_rl.evolve import GenerationMetrics, Result, evolve, make_generation, with_solver
from evojax_rl.config import format_seeds, parse_seeds  # noqa: F401 (re-exported for scripts)


class Interrupted(Exception):
    """Raised inside the run when SIGINT or SIGTERM arrived.

    ``generation``: the generations the checkpoint on disk holds, or None when the signal came during
    start-up and the run stopped before writing anything."""

    def __init__(self, message: str, generation: int | None = None):
        super().__init__(message)
        self.generation = generation


def resolve(values: Mapping[str, Any] | RunConfig) -> dict:
    """The checked flat config (every key, defaults filled): :func:`evojax_rl.config.resolve` as a dict."""
    return config_lib.resolve(values).to_dict()


class Prepared(NamedTuple):
    """What a config builds: the three layers and the generation's ``init`` (nothing compiled)."""

    config: RunConfig
    task: Any
    policy: Any
    solver: Any
    init: Callable
    rollout: Any      # config.rollout with what the solver decides filled in (evolve.with_solver)


def head_for(task):
    """The output head a run puts on its policy: argmax for discrete actions, tanh (continuous) otherwise."""
    return policies.argmax() if task.discrete else policies.continuous()


def build(config: Mapping[str, Any] | RunConfig):
    """``(task, policy, solver)`` for a config; errors are ValueError/TypeError naming the value."""
    config = config_lib.resolve(config)
    name = config.task
    if config_lib.is_classification_task(name):
        task, policy, solver = _classification(config)
        if solver is not None:
            return task, policy, solver
    else:
        if is_brax_task(name):
            body = {} if config.body is None else {"body": config.body, "randomize": config.randomize_body,
                                                   "smaller_body_bonus": config.smaller_body_bonus}
            task = tasks.make(name, backend=config.backend, **body)
        elif config_lib.is_gymnasium_task(name):
            try:
                body = {} if config.body is None else {"body": config.body}
                task = tasks.make(name, num_envs=config.num_envs, workers=config.workers, **body,
                                  **config.env_options)
            except TypeError as error:   # a keyword the environment's constructor does not take
                raise ValueError(f"env_options for {name}: {error}") from None
        else:
            task = tasks.make(name)
        head = head_for(task)
        if config.solver in solvers.SIZED:
            policy, solver = (build_wann if config.solver == "wann" else build_neat)(config, task, head)
            return task, policy, solver
        policy = _policy(config, head)
    factory = solvers.get(config.solver)
    # A key left unset is not passed: the factory's own default holds (openai_es's sigma is 0.1, cma_es's 1.0).
    options = {"pop_size": config.pop_size, **({} if config.sigma is None else {"sigma": config.sigma}),
               **config.solver_options}
    try:
        solver = factory(**options)
    except TypeError as error:
        if "unexpected keyword" not in str(error):
            raise
        allowed = [p for p in inspect.signature(factory).parameters if p not in ("pop_size", "sigma")]
        raise ValueError(f"solver_options for {config.solver}: {error}; allowed: {', '.join(allowed)}") from None
    return task, policy, solver


# NEAT's genome rows where solver_options leaves them out: room for NEAT_SPARE_NODES new nodes beyond the initial
# ones, and for each of them the two connections of its split and one more.
NEAT_SPARE_NODES = 10
# The solver_options of neat that are not neat-python settings (evojax_rl.solvers.neat.SETTINGS): the genome's
# rows, and the sizes a neat_config file gave (checked against the task's).
NEAT_SIZE_OPTIONS = ("max_nodes", "max_conns", "num_inputs", "num_outputs")


def neat_sizes(num_inputs: int, num_outputs: int, settings: Mapping[str, Any]) -> dict[str, int]:
    """The default ``max_nodes`` and ``max_conns`` of a NEAT run: the initial genome (``num_hidden`` hidden nodes,
    every connection of ``initial_connection="full_direct"``, self-loops when recurrent) and room for
    :data:`NEAT_SPARE_NODES` new nodes, three connections each."""
    neat_lib = importlib.import_module("evojax_rl.solvers.neat")
    hidden = settings["num_hidden"]
    initial = len(neat_lib.initial_pairs(num_inputs, num_outputs, hidden, direct=True,
                                         feed_forward=settings["feed_forward"]))
    return {"max_nodes": num_inputs + num_outputs + hidden + NEAT_SPARE_NODES,
            "max_conns": initial + 3 * NEAT_SPARE_NODES}


def build_neat(config: RunConfig, task, head):
    """``(policy, solver)`` of a NEAT run: ``solvers.neat`` with the task's sizes and ``solver_options``, and the
    ``policies.neat_network`` that runs its genomes, with the same rows (``max_nodes``, ``max_conns``), activation
    and aggregation sets, and feed-forward or recurrent evaluation. Errors name the key and what is allowed."""
    neat_lib = importlib.import_module("evojax_rl.solvers.neat")
    options = dict(config.solver_options)
    units = head.units(task.action_size)
    unknown = [key for key in options if key not in neat_lib.SETTINGS and key not in NEAT_SIZE_OPTIONS]
    if unknown:
        allowed = [*NEAT_SIZE_OPTIONS[:2], *neat_lib.SETTINGS]
        raise ValueError(f"solver_options for neat: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}"
                         f"{closest_hint(unknown[0], allowed)}")
    for key, actual, what in (("num_inputs", task.obs_size, f"the obs_size of task {config.task!r}"),
                              ("num_outputs", units, f"the units of head {head.name!r} for the action_size "
                                                     f"{task.action_size} of task {config.task!r}")):
        if key in options and options.pop(key) != actual:
            source = f"neat_config {config.neat_config!r}" if config.neat_config else "solver_options"
            raise ValueError(f"{source}: {key} = {config.solver_options[key]!r} does not fit: it must be {actual}, "
                             f"{what}")
    sizes = {key: options.pop(key) for key in NEAT_SIZE_OPTIONS[:2] if key in options}
    settings = neat_lib.check_settings(options, solver="solver_options for neat")
    sizes = {**neat_sizes(task.obs_size, units, settings), **sizes}
    least = task.obs_size + units + settings["num_hidden"]
    for key in ("max_nodes", "max_conns"):
        checks.positive_int(sizes[key], f"solver_options.{key}")
    if sizes["max_nodes"] < least:
        raise ValueError(f"solver_options.max_nodes must be >= num_inputs + num_outputs + num_hidden = "
                         f"{task.obs_size} + {units} + {settings['num_hidden']} = {least} (task {config.task!r}: "
                         f"obs_size {task.obs_size}, head {head.name!r} with {units} units; the input pins are node "
                         f"rows too), got {sizes['max_nodes']}")
    policy = policies.neat_network(task.obs_size, units, sizes["max_nodes"], sizes["max_conns"], head=head,
                                   recurrent=not settings["feed_forward"],
                                   activations=settings["activation_options"],
                                   aggregations=settings["aggregation_options"])
    try:
        solver = solvers.neat(config.pop_size, task.obs_size, units, **sizes, **options)
    except ValueError as error:
        raise ValueError(f"solver_options for neat: {str(error).removeprefix('neat: ')}") from None
    return policy, solver


def build_wann(config: RunConfig, task, head):
    """``(policy, solver)`` of a WANN run: ``solvers.wann`` with the task's sizes and ``solver_options`` (its
    keyword arguments; ``max_nodes`` and ``max_conns`` default to the pins and outputs with room for
    :data:`NEAT_SPARE_NODES` new nodes, three connections each), and the ``policies.wann_network`` that runs its
    members with the same rows, bias pin and activations. Errors name the key and what is allowed."""
    wann_lib = importlib.import_module("evojax_rl.solvers.wann")
    options = dict(config.solver_options)
    allowed = [p for p in inspect.signature(wann_lib.wann).parameters if p not in ("pop_size", "num_inputs",
                                                                                  "num_outputs")]
    unknown = [key for key in options if key not in allowed]
    if unknown:
        raise ValueError(f"solver_options for wann: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}"
                         f"{closest_hint(unknown[0], allowed)}")
    units = head.units(task.action_size)
    bias = options.get("bias", True)
    pins = task.obs_size + (bias is True)
    options.setdefault("max_nodes", pins + units + NEAT_SPARE_NODES)
    options.setdefault("max_conns", pins * units + 3 * NEAT_SPARE_NODES)
    try:
        solver = solvers.wann(config.pop_size, task.obs_size, units, **options)
    except ValueError as error:
        raise ValueError(f"solver_options for wann: {str(error).removeprefix('wann: ')}") from None
    activations = tuple(dict.fromkeys((*options.get("activation_options", wann_lib.ACTIVATIONS),
                                       options.get("output_activation", "identity"))))
    policy = policies.wann_network(task.obs_size, units, options["max_nodes"], options["max_conns"], head=head,
                                   bias=bias, activations=activations)
    return policy, solver


def _policy(config: RunConfig, head):
    if config.policy == "linear":
        return policies.linear(head=head)
    if config.policy == "constant":
        return policies.constant()
    if config.policy in ("gru", "lstm"):
        return policies.make(config.policy, hidden_size=config.hidden[0], head=head)
    return policies.mlp(hidden_sizes=config.hidden, activation=config.activation, head=head,
                        output_init_scale=config.output_init_scale)


def _classification(config: RunConfig):
    """A classification task and its network: the per-example MLP, linear map or the source's conv net
    (``policies.conv`` on the data set's image shape), or a NEAT or WANN network with its solver (sized for one
    example: the pixels in, one output per class), with logits out, mapped over the minibatch. Returns
    ``(task, policy, solver or None)``."""
    data = datasets.load(config.task.split(":", 1)[1], data_dir=config.data_dir)
    task = tasks.classification(data, batch_size=config.batch_size, reward=config.minibatch_fitness)
    solver = None
    if config.solver in solvers.SIZED:
        one_example = task._replace(obs_size=task.obs_size // config.batch_size,
                                    action_size=task.action_size // config.batch_size)
        inner, solver = (build_wann if config.solver == "wann" else build_neat)(config, one_example,
                                                                               policies.identity())
    elif config.policy == "conv":
        inner = policies.conv(input_shape=data.image_shape, activation=config.activation, head=policies.identity())
    else:
        inner = _policy(config, policies.identity())
    return task, policies.batched(inner, batch_size=config.batch_size), solver


def prepare(config: Mapping[str, Any] | RunConfig) -> Prepared:
    """:func:`build` and the generation's ``init``, with every check that needs the task, the policy and the
    devices (sizes, ``block_size`` against the batch and the device count) done, and nothing compiled."""
    config = config_lib.resolve(config)
    task, policy, solver = build(config)
    init, _ = make_generation(task, policy, solver, config.rollout)
    return Prepared(config, task, policy, solver, init, with_solver(config.rollout, solver))


def carry_template(prepared: Prepared):
    """Shapes and dtypes of the generation carry (a sweep's with a leading seed axis), for loading."""
    config = prepared.config
    if config.sweep:
        keys = jax.numpy.stack([jax.random.PRNGKey(k) for k in config.seeds])
        return jax.eval_shape(jax.vmap(prepared.init), keys)
    return jax.eval_shape(prepared.init, jax.random.PRNGKey(0))


def load_carry(run_dir: str, prepared: Prepared):
    """``(carry, metadata)`` of RUN_DIR's checkpoint for its config (raises CheckpointError)."""
    record = rundir.read_record(run_dir)["config"]
    return rundir.load_checkpoint(run_dir, carry_template(prepared), config_lib.identities(prepared.config, record))


def format_scores(scores: Mapping[str, float]) -> str:
    """``"train accuracy 95.1 %, test accuracy 87.0 %"``: a task's scores (Task.scores) for a progress line;
    a score named ``*accuracy`` is shown in per cent."""
    return ", ".join(f"{name.replace('_', ' ')} {100 * value:.1f} %" if name.endswith("accuracy")
                     else f"{name.replace('_', ' ')} {value:.4g}" for name, value in scores.items())


def progress_line(status: dict, eval_episodes: int) -> str:
    """One plain progress line (for logs and non-terminal output)."""
    seeds = f" (mean ± std across {status['seeds']} seeds)" if status["seeds"] > 1 else ""
    scores = format_scores(status.get("scores") or {})
    return (f"generation {status['generation']:>5}/{status['generations']}: max return {status['max_return']:9.1f}, "
            f"mean {status['mean_return']:9.1f}, centre on {eval_episodes} fresh episodes "
            f"{status['eval_mean']:9.1f} ± {status['eval_std']:.1f}{seeds}, " + (f"{scores}, " if scores else "")
            + f"{status['steps_per_s']:,.0f} steps/s, ETA {status['eta_s']:.0f} s   [{status['seconds']:.0f} s]")


def train(config: Mapping[str, Any] | RunConfig | None, run_dir: str | None = None, *, resume: bool = False,
          generations: int | None = None, log: Callable[[str], None] = print,
          progress: Callable[[dict], None] | None = None, live: Callable[[dict], None] | None = None,
          prepared: Prepared | None = None, stop: StopRequest | None = None) -> Result:
    """Runs (or, with ``resume``, continues) a training run, writing ``run_dir`` when given.

    With ``resume``, ``config`` is ignored (``run_dir``'s config.json is used) and ``generations``, when
    given, is the new total: it extends the run, finished or interrupted, and must exceed the generations its
    checkpoint has completed. Without it, a finished run cannot be resumed (the error says how to extend it).

    ``progress`` receives a status dict after every chunk (generation, returns, the evaluation and the
    generation it was made at, env steps per second, ETA: ``eta_s`` at the last chunk's pace, and
    ``steady_eta_s`` at the pace of the generations after this process's first chunk, or during it after its
    first generation, None until known: compilation excluded); without it a plain :func:`progress_line` goes
    to ``log``. ``live``, when given, receives the same dict after every generation while a chunk runs (the
    evaluation is the last chunk's; in a sweep, the mean over the seeds); it adds a host callback to the
    compiled program, so leave it out for benchmarks.
    ``prepared``: what :func:`prepare` built for this config, to build it only once.

    SIGINT/SIGTERM are noted from the first line on (or by ``stop``, a :class:`StopRequest` the caller
    installed earlier still): one arriving before the first generation raises :class:`Interrupted` before
    anything is written; later, once the running chunk's checkpoint is written. A resumed run directory that
    has its config.json but no checkpoint (a process killed before its first chunk ended) starts from
    generation 0 with its recorded config, its metric lines dropped.
    """
    with contextlib.ExitStack() as stack:
        if stop is None:   # installed before anything else, so that start-up is covered too
            stop = stack.enter_context(StopRequest())
        stop.phase = "start-up"
        return _train(config, run_dir, resume, generations, log, progress, live, prepared, stop)


def _train(config, run_dir, resume, generations, log, progress, live, prepared, stop: StopRequest) -> Result:
    # Across processes (evojax_rl.distributed) process 0 writes the run directory and prints; every process
    # reads it on resume and runs the same chunks. A per-generation host callback is left out there: it would
    # be one more thing each process's program must agree on, for a display only process 0 shows.
    main = distributed.is_main()
    if not main:
        log, progress = (lambda line: None), (lambda status: None)
    if distributed.process_count() > 1:
        live = None
    config = _run_config(config, run_dir, resume, generations)
    if run_dir is not None and not resume and main:
        rundir.check_new(run_dir)
    prepared = prepared if prepared is not None and prepared.config == config else prepare(config)
    stopped = _agreed_stop(stop, starting=True)
    if stopped:   # a signal during start-up: nothing written yet, nothing to keep
        raise Interrupted(f"stopped by {stopped} before training started; nothing was written", generation=None)
    seeds, sweep = config.seed_list, config.sweep
    written = run_dir if main else None   # where this process writes
    directories = [directory for _, directory in rundir.seed_dirs(written, seeds, sweep)] if written else []
    carry, elapsed_before, start = None, 0.0, 0
    if run_dir is not None and resume and not os.path.exists(os.path.join(run_dir, rundir.CHECKPOINT)):
        # Stopped before its first checkpoint (killed while compiling): it starts again from generation 0,
        # with the config its config.json recorded.
        if main:
            _restart(run_dir, config, seeds, sweep)
        log(f"resuming {run_dir}: no checkpoint yet (it stopped before its first), starting it from generation 0 "
            "with its config.json")
    elif run_dir is not None and resume:
        carry, meta = _resume(run_dir, prepared, generations, directories, write=main)
        elapsed_before, start = float(meta["extra"].get("wall_seconds", 0.0)), meta["generation"]
        log(f"resuming {run_dir} at generation {start}")
    elif written is not None:
        rundir.create(run_dir, config.to_dict(), _header(), seeds, sweep)
    clock = _Clock(config, elapsed_before, start)
    board = rundir.TensorBoard(directories)
    identity = config_lib.identity(config)
    saved = {"generation": start if carry is not None else None}   # what the checkpoint on disk holds

    def after_chunk(report):
        seconds = clock.now()
        if written is not None:
            _write_chunk(run_dir, directories, board, report, seconds, identity, sweep)
            _write_task_genome(prepared, directories, report, sweep)
        saved["generation"] = report["generation"]
        stop.phase = "training"
        status = clock.chunk_status(report, seconds)
        (progress or (lambda s: log(progress_line(s, config.eval_episodes))))(status)
        if report["generation"] < config.generations and (stopped := _agreed_stop(stop)):
            raise Interrupted(f"stopped by {stopped} after generation {report['generation']}",
                              generation=report["generation"])

    try:
        result = evolve(prepared.task, prepared.policy, prepared.solver, rollout=config.rollout,
                        generations=config.generations, seed=config.seed, seeds=config.seeds,
                        eval_every=config.eval_every, eval_episodes=config.eval_episodes, callback=after_chunk,
                        carry=carry, seeds_per_call=config.seeds_per_call,
                        on_generation=(lambda metrics: _live(stop, live, clock, metrics)) if live else None)
        _finish(result, config, written, resume, start, clock, log, prepared)
        return result
    except (ValueError, RuntimeError) as error:     # (jax.errors.JaxRuntimeError is a RuntimeError)
        if not distributed.is_peer_failure(error):
            raise
        raise _process_lost(error, run_dir, saved["generation"], main) from error
    finally:
        board.close()


def _live(stop: StopRequest, live: Callable[[dict], None], clock: "_Clock", metrics: GenerationMetrics) -> None:
    """A generation's live report: the run is past compiling once one has come (a signal from here on is
    acknowledged as stopping after the running chunk's checkpoint, not as one during the compilation)."""
    stop.phase = "training"
    live(clock.live_status(metrics))


def _agreed_stop(stop: StopRequest, starting: bool = False) -> str | None:
    """The signal that stops the run, or None: this process's (``"SIGINT"``) in a one-process run; across
    processes, agreed by all of them (``"SIGTERM on process 1 of 2"``), so that every process stops after the
    same chunk. ``starting``: at the start-up check, which also moves ``stop`` on to the compiling phase."""
    if distributed.process_count() == 1:
        if starting:
            return None if stop.begin() else stop.name
        return stop.name or None
    agreed = distributed.first_signal(stop.signal)
    if starting:
        stop.begin()     # a signal after the agreement is agreed on after the first chunk
    if agreed is None:
        return None
    process, number = agreed
    return f"{signal.Signals(number).name} on process {process} of {distributed.process_count()}"


def _process_lost(error: Exception, run_dir: str | None, generation: int | None,
                  main: bool) -> distributed.ProcessLost:
    """The error of a multi-process run whose collective failed: another process died or stopped answering."""
    first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    count = distributed.process_count()
    if run_dir is None:
        kept = "nothing was kept (no run directory)"
    elif generation is None:
        kept = "no checkpoint was written yet"
    else:
        kept = (f"its last checkpoint, generation {generation}, is intact" if main else
                f"the last checkpoint on disk is intact (process 0 writes one after every chunk; the last chunk "
                f"that ended here was generation {generation})")
    resume = (f"; continue with: evojax-rl train --distributed --resume {rundir.shown_path(run_dir)} in every "
              "process" if run_dir is not None and generation is not None else "")
    return distributed.ProcessLost(
        f"process {jax.process_index()} of {count}: a collective with the other processes failed, so one of "
        f"them died or stopped answering ({first}); the run stopped, {kept}{resume}", generation=generation)


def _run_config(config, run_dir, resume, generations) -> RunConfig:
    if not resume:
        if generations is not None:
            raise ValueError("generations= extends a resumed run; for a new run put generations in the config")
        return config_lib.resolve(config)
    if run_dir is None:
        raise ValueError("resume needs the run directory")
    record = rundir.read_record(run_dir)
    values = dict(record["config"])
    sweep = rundir.sweep_of(run_dir, record)
    if sweep is not None:
        raise ValueError(f"{run_dir} is seed {values.get('seed')} of the sweep {sweep}, whose checkpoint holds every "
                         f"seed: resume the sweep, --resume {sweep}")   # (sweep_of: a path from here)
    config = config_lib.from_record(values)
    if generations is not None:
        config = config.replace(generations=checks.integer(generations, "generations", minimum=1))
    return config


def _restart(run_dir: str, config: RunConfig, seeds: list[int], sweep: bool) -> None:
    """Makes a run directory that has its config.json but no checkpoint a new run's again: empty metric files
    (and a sweep's seed directories) under the recorded config (with a new generation total, when the resume
    gave one); the record's header (versions, device, command) is kept."""
    header = {key: value for key, value in rundir.read_record(run_dir).items() if key != "config"}
    rundir.create(run_dir, config.to_dict(), header, seeds, sweep)


def _resume(run_dir: str, prepared: Prepared, generations: int | None, directories: list[str], write: bool = True):
    config = prepared.config
    carry, meta = load_carry(run_dir, prepared)
    if meta["generation"] >= config.generations:
        raise ValueError(
            f"{run_dir} already has {meta['generation']} generations"
            + (f" (asked for {generations} in total)" if generations is not None else
               f", all of its config's {config.generations}")
            + f"; extend it with a larger total: evojax-rl train --resume {rundir.shown_path(run_dir)} --generations N "
            f"(N > {meta['generation']}; in Python, train(None, run_dir, resume=True, generations=N))")
    if generations is not None and write:   # the new total goes on record (the checkpoint's fingerprint omits it)
        rundir.set_generations(run_dir, config.seed_list, config.sweep, generations)
    for directory in directories:
        rundir.truncate_metrics(directory, meta["generation"])
    return carry, meta


def _header() -> dict:
    device = jax.devices()[0]
    header = {"versions": _versions(), "device": f"{device.platform} ({device.device_kind})",
              "devices": len(jax.devices()), "command": " ".join(sys.argv)}
    if distributed.process_count() > 1:   # (devices counts every process's)
        header["processes"] = distributed.process_count()
    if device.platform == "cpu":   # how each process split its CPU (evojax_rl.cpu): a resume splits it alike
        header["cpu_devices"] = len(jax.local_devices())
    return header


def _versions() -> dict:
    import importlib.metadata as metadata
    out = {}
    for package in ("evojax_rl", "jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "optax", "numpy", "gymnasium",
                    "box2d"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def _write_chunk(run_dir, directories, board, report, seconds, identity, sweep) -> None:
    """Metric lines (and TensorBoard scalars) of every seed, then the checkpoint: a process killed in between
    leaves metric lines ahead of the checkpoint, which a resume drops and recomputes."""
    metrics, evaluation = report["metrics"], report["evaluation"]
    for index, directory in enumerate(directories):
        pick = (lambda leaf: leaf[index]) if sweep else (lambda leaf: leaf)
        # (a dict comprehension, not tree_map, which would sort the scores' names out of the task's order)
        chosen = {k: pick(np.asarray(v)) for k, v in evaluation.items() if k not in ("generation", "scores")}
        chosen["scores"] = {k: pick(np.asarray(v)) for k, v in evaluation.get("scores", {}).items()}
        lines = _metric_lines(jax.tree_util.tree_map(pick, metrics), chosen, seconds)
        rundir.append_metrics(directory, lines)
        board.write(index, lines)
    rundir.save_checkpoint(run_dir, report["carry"], generation=report["generation"], identity=identity,
                           wall_seconds=seconds)


def task_genomes(prepared: Prepared, solver_state, sweep: bool) -> list[dict]:
    """The deployed centre's task genome in words (a body's scale factors, Task.genome.describe), one dict per
    seed; empty where the task has none."""
    genome = prepared.task.genome
    if genome is None or genome.describe is None:
        return []
    center = (jax.vmap(prepared.solver.center) if sweep else prepared.solver.center)(solver_state)
    part = np.asarray(center[genome.name])
    return [genome.describe(row) for row in (part if sweep else part[None])]


def _write_task_genome(prepared: Prepared, directories, report, sweep: bool) -> None:
    described = task_genomes(prepared, report["carry"].solver_state, sweep)
    for directory, values in zip(directories, described):
        rundir.write_task_genome(directory, prepared.task.genome.name, report["generation"], values)


def _metric_lines(metrics: GenerationMetrics, evaluation: dict, wall_seconds: float) -> list[dict]:
    lines = []
    count = len(np.atleast_1d(metrics.generation))
    for index in range(count):
        line = {field: np.atleast_1d(getattr(metrics, field))[index].item() for field in GenerationMetrics._fields}
        line["wall_seconds"] = round(wall_seconds, 3)
        if index == count - 1:
            line["eval_mean"] = float(evaluation["mean"])
            line["eval_std"] = float(evaluation["std"])
            for name, value in evaluation.get("scores", {}).items():   # the task's scores (Task.scores)
                line[name] = float(value)
        lines.append(line)
    return lines


class StopRequest(contextlib.AbstractContextManager):
    """SIGINT/SIGTERM noted (``signal``: the number, or None) instead of dying mid-run; the previous handlers
    come back on exit.

    Installed first thing (``evojax-rl train`` does so before parsing its config), it covers the whole start-up:
    :func:`train` stops before writing anything when a signal came before its first generation, and after the
    running chunk's checkpoint otherwise. A second SIGINT raises KeyboardInterrupt (stop at once: a run without
    a checkpoint then starts again from generation 0 on resume).

    ``notify``, when given, receives one line acknowledging the first signal at once, even while the main
    thread is inside XLA's compiler, where Python's signal handlers wait for it to return: the signal's wakeup
    byte (:func:`signal.set_wakeup_fd`) is read by a watcher thread. ``phase`` ("start-up", "compiling",
    "training"; :func:`train` sets it) picks the line.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    ACKNOWLEDGEMENTS = {
        "start-up": "stopping before the run starts",
        "compiling": "stopping after the first chunk's checkpoint (compiling now)",
        "training": "stopping after the running chunk's checkpoint",
    }

    def __init__(self, notify: Callable[[str], None] | None = None):
        self.notify, self.signal, self.phase = notify, None, "start-up"
        self._lock = threading.RLock()   # re-entrant: the handler may run while the main thread holds it
        self._acknowledged = False
        self._watcher = self._pipe = None

    def __enter__(self):
        self.signal, self._acknowledged = None, False
        self.previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        if self.notify is not None:
            read, write = os.pipe()
            os.set_blocking(write, False)
            self._pipe, self._previous_fd = (read, write), signal.set_wakeup_fd(write, warn_on_full_buffer=False)
            self._watcher = threading.Thread(target=self._watch, args=(read,), daemon=True)
            self._watcher.start()
        return self

    def _handle(self, number, frame):
        """The Python-level handler (main thread): the first signal is noted, a second SIGINT stops at once."""
        with self._lock:
            first = self.signal is None
            if first:
                self.signal = number
        if first:
            self._acknowledge(number)
        elif number == signal.SIGINT:
            raise KeyboardInterrupt

    def _acknowledge(self, number: int) -> None:
        with self._lock:
            if self._acknowledged or self.notify is None:
                return
            self._acknowledged = True
            phase = self.phase
        self.notify(f"evojax-rl: {signal.Signals(number).name} received: {self.ACKNOWLEDGEMENTS[phase]}"
                    + ("; Ctrl-C again stops at once" if phase != "start-up" else ""))

    def begin(self) -> bool:
        """Whether the run may start: False when a signal came during start-up; else the phase moves on to
        "compiling" (a signal from here on stops the run after the first chunk's checkpoint)."""
        with self._lock:
            if self.signal is not None:
                return False
            self.phase = "compiling"
            return True

    def _watch(self, read: int) -> None:
        """The watcher thread: acknowledges the first signal as it arrives (noting it is the handler's)."""
        while True:
            try:
                data = os.read(read, 64)
            except OSError:
                return
            if not data:    # the write end closed: the context is done
                return
            for number in data:
                if number in self.SIGNALS:
                    self._acknowledge(number)

    def __exit__(self, *exc):
        for number, handler in self.previous.items():
            signal.signal(number, handler)
        if self._pipe is not None:
            signal.set_wakeup_fd(self._previous_fd)
            os.close(self._pipe[1])
            self._watcher.join(timeout=1.0)
            os.close(self._pipe[0])
            self._pipe = self._watcher = None
        return False

    @property
    def name(self) -> str:
        """``"SIGINT"``: the signal noted (``""`` for none)."""
        return signal.Signals(self.signal).name if self.signal is not None else ""


class _Clock:
    """The run's wall clock (continued across resumes) and the status dicts of progress reports."""

    def __init__(self, config: RunConfig, elapsed_before: float, start_generation: int):
        self.config, self.elapsed_before, self.start_generation = config, elapsed_before, start_generation
        self.began = time.perf_counter() - elapsed_before
        self.previous, self.generation = elapsed_before, start_generation
        self.eval_mean = self.eval_std = float("nan")
        self.scores: dict[str, float] = {}
        self.eval_generation: int | None = None
        self.steps, self.first = 0, None
        # (seconds, generation) where the steady pace starts: this process's first chunk report, or until then
        # its first per-generation report (both come after the compilation)
        self.steady: tuple[float, int] | None = None
        self.first_live: tuple[float, int] | None = None

    def now(self) -> float:
        return time.perf_counter() - self.began

    def _steady_eta(self, generation: int, seconds: float) -> float | None:
        """The remaining generations at the pace of those after this process's first chunk (which carries the
        compilation of the generation and of the evaluation, and after a resume the reload); during the first
        chunk, of its generations after the first (per-generation reports only). None until one has reported."""
        anchor = self.steady or self.first_live
        if anchor is None or generation <= anchor[1]:
            return None
        since, generation_then = anchor
        return (self.config.generations - generation) * (seconds - since) / (generation - generation_then)

    def _status(self, generation, max_return, mean_return, steps_per_s, eta_s, seconds) -> dict:
        return {"generation": generation, "generations": self.config.generations, "max_return": max_return,
                "mean_return": mean_return, "eval_mean": self.eval_mean, "eval_std": self.eval_std,
                "eval_generation": self.eval_generation, "steps_per_s": steps_per_s, "eta_s": eta_s,
                "steady_eta_s": self._steady_eta(generation, seconds), "seconds": seconds,
                "seeds": len(self.config.seed_list) if self.config.sweep else 1, "scores": dict(self.scores)}

    def chunk_status(self, report: dict, seconds: float) -> dict:
        """After a chunk: its last generation's returns (mean over seeds), the evaluation, the chunk's rate."""
        metrics, evaluation = report["metrics"], report["evaluation"]
        last = lambda values: float(np.mean(np.asarray(values)[..., -1]))  # noqa: E731 (mean over seeds)
        chunk_seconds = max(seconds - self.previous, 1e-9)
        chunk_generations = report["generation"] - self.generation
        self.previous, self.generation = seconds, report["generation"]
        if self.config.sweep:   # across seeds, as every other figure of a sweep (evojax_rl.across_seeds)
            figure = across_seeds.summarize(evaluation["mean"])
            self.eval_mean, self.eval_std = figure.mean, figure.std
        else:
            self.eval_mean, self.eval_std = float(np.mean(evaluation["mean"])), float(np.mean(evaluation["std"]))
        self.eval_generation = report["generation"]
        self.scores = {name: float(np.mean(value)) for name, value in evaluation.get("scores", {}).items()}
        eta = (self.config.generations - report["generation"]) * chunk_seconds / max(chunk_generations, 1)
        status = self._status(report["generation"], last(metrics.max_return), last(metrics.mean_return),
                              float(np.sum(metrics.env_steps)) / chunk_seconds, eta, seconds)
        if self.steady is None:
            self.steady = (seconds, report["generation"])
        return status

    def live_status(self, metrics: GenerationMetrics) -> dict:
        """Between chunks: this generation's returns (in a sweep, the mean over its seeds), the last evaluation,
        and the env steps per second since the first report (compilation left out)."""
        seconds = self.now()
        steps = int(np.sum(metrics.env_steps))            # every seed of the generation
        self.steps += steps
        running = max(seconds - self.elapsed_before, 1e-9)
        if self.first is None:   # the first report's steps came with the compilation: the rate starts here
            self.first = (seconds, self.steps)
        since, steps_then = self.first
        rate = ((self.steps - steps_then) / (seconds - since) if seconds > since and self.steps > steps_then
                else steps / running)
        generation = int(np.max(metrics.generation)) + 1
        if self.first_live is None:
            self.first_live = (seconds, generation)
        eta = (self.config.generations - generation) * running / max(generation - self.start_generation, 1)
        return self._status(generation, float(np.mean(metrics.max_return)), float(np.mean(metrics.mean_return)),
                            rate, eta, seconds)


def _finish(result: Result, config: RunConfig, run_dir, resume: bool, start: int, clock: _Clock, log,
            prepared: Prepared) -> None:
    """The closing lines, and a sweep's summary.json."""
    if config.sweep and config.seeds_per_call is None and result.seeds_per_call < len(config.seeds):
        log(f"the {len(config.seeds)} seeds ran in groups of {result.seeds_per_call} per compiled call "
            "(all at once did not fit the device's memory)")
    final = result.evaluations[-1]
    if config.sweep:   # the figures across seeds (evojax_rl.across_seeds): the same as eval's and the report's
        figure = across_seeds.summarize(final["mean"], config.seeds)
        figures = (f"mean return {across_seeds.describe(figure)}, each seed's mean over {config.eval_episodes} "
                   "fresh episodes")
        if run_dir is not None:
            rundir.write_summary(run_dir, {
                "generation": final["generation"], "seeds": list(config.seeds),
                "eval_mean": list(figure.values), "eval_std": np.asarray(final["std"]).tolist(),
                "mean_over_seeds": figure.mean, "std_over_seeds": figure.std,
                "definition": across_seeds.DEFINITION})
    else:
        figures = (f"mean return {float(np.mean(final['mean'])):.1f} ± {float(np.mean(final['std'])):.1f} over "
                   f"{config.eval_episodes} "
                   "fresh episodes")
    shown = rundir.shown_path(run_dir) if run_dir is not None else None
    genome = prepared.task.genome
    for seed, described in zip(config.seed_list, task_genomes(prepared, result.carry.solver_state, config.sweep)):
        log(f"final {genome.name}" + (f" (seed {seed})" if config.sweep else "") + ": "
            + ", ".join(f"{name} {value:.3g}" for name, value in described.items()))
    log(f"evaluation: {figures} after {final['generation']} generations; "
        f"{result.env_steps:,} env steps in {result.wall_seconds:.0f} s (compilation included)"
        # evolve counts this process only: a resumed run says so, and gives the run's clock as well
        + (f" in this process, from generation {start}; {clock.now():.0f} s on the run's clock" if resume else "")
        + (f"; run directory {shown}, evaluate with: evojax-rl eval {shown}" if run_dir else "")
        + (f" (or report: evojax-rl report {os.path.join(shown, 'seed_*')} --out REPORT_DIR)"
           if run_dir and config.sweep else ""))
