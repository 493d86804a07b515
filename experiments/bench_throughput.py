"""Throughput of the compiled generation on brax, side by side with the physics ceiling and evosax.

For every (environment, backend, population) it runs, each in its own process so that peak device memory
is measured per program:

- ``ours``: one full generation of evojax_rl (OpenAI-ES ask, every 1000-step rollout of an MLP 64-64 tanh
  policy, or ``--hidden 32,32`` for evosax's network, with observation normalisation, tell, statistics), fixed-length scan (``early_exit=False``, the
  same work as the baselines); on a CPU with the population sharded over the CPU split into devices
  (``--cpu-devices``, default 1; ``auto``: the most cores dividing the population, :mod:`evojax_rl.cpu`;
  ``--cpu-devices 1,auto`` measures both, side by side), and with the rollout's episodes in blocks
  (``--block-sizes none,256``: ``make_generation(block_size=...)``);
- ``raw``: the physics ceiling, ``../shared/peers/bench_brax.py raw``'s program (brax stepping of the same
  batch with a cheap deterministic action pattern, nothing else) with the batch sharded over the same
  devices as ours (plain brax and ``jax.sharding``, none of evojax_rl), one measurement per device count;
- ``evosax``: ``bench_brax.py evosax``'s program, evosax 0.3.2 Open_ES + BraxProblem (MLP 32-32) on the
  same settings, the nearest peer, on one device as a user runs it (it does not shard).

Every side times ``--gens`` generations one by one after a first call, and :mod:`compile_watch` records
whether JAX traced or compiled inside each timed call. evosax's generation retraces on its second call (the
first call's output carry has strong dtypes where the initial carry had weak ones), so its first timed
generation is a compile: the timed calls that compiled, which must come first, are counted with the first
call as that side's compile (its own column: a one-off cost, not a per-generation one), and the
per-generation time is the median of the timed calls after them. ``--gens`` must therefore be >= 3 when
evosax is among the peers. A compile after a clean timed call fails the measurement. The script prints a
markdown table with env steps per second, the ratios ours/raw (same devices) and ours/evosax, and a
second table with every timed generation of every side, and the load average around each measurement.

``--early-exit ENV`` instead trains ENV for ``--gens`` generations twice, with the early-exit rollout and with
the fixed-length scan, and reports per generation the env steps actually simulated and the wall time.

``--stream ENVS`` trains each of ENVS for ``--gens`` generations from the same seed with the fixed-length scan,
the early-exit batch and the episode-streaming rollout (``rollout_mode="stream"``; ``--stream-variants`` lists
pool sizes and :mod:`evojax_rl.streaming`'s knobs to compare), and reports per generation the steps simulated
against the steps alive, the wall time, and the mean returns of every side (equal: the stream's episodes are
the batch's).

``--interleave`` runs every side in one process on one device instead, their timed generations interleaved round
by round (the order rotated each round), so that a CPU whose speed drifts over minutes slows every side alike;
``--hidden 64,64/32,32`` then measures ours with both networks beside evosax's 32-32.

``--host`` measures the Gymnasium host rollout instead (:func:`evojax_rl.tasks.gymnasium`, ``--envs`` are
Gymnasium ids): env steps per second of whole generations of ours (OpenAI-ES ask, every episode of an MLP
64-64 policy on ``--num-envs`` environments over ``--workers`` processes, one policy call per step, tell),
timed after a first generation that compiles, beside two host ceilings with random actions and no policy:
the same environment groups and worker processes stepped by ``--gens``-generations' worth of random commands
(``groups``), and Gymnasium's own vector environment of as many environments (``gymnasium.make_vec``, async
with one process per environment, or sync for ``--workers 1``; ``vector``), both with resets as episodes end.

Usage (CPU here, GPU through the device tool with ``. .whl/prelude.sh`` first; same command on both):

    python experiments/bench_throughput.py --envs ant --backends mjx --pops 256 --steps 1000 --gens 3
    python experiments/bench_throughput.py --envs ant --backends spring --pops 256 --gens 3 --cpu-devices 1,2
    python experiments/bench_throughput.py --early-exit hopper --pops 1024 --gens 30
    python experiments/bench_throughput.py --stream hopper,walker2d,humanoid --backends spring --pops 64 --gens 10
    python experiments/bench_throughput.py --host --envs CartPole-v1,LunarLander-v3 --pops 64 --gens 3
    python experiments/bench_throughput.py --interleave --envs ant --backends spring --pops 256 --gens 5 --hidden 64,64/32,32
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)  # benchmark this checkout, installed or not
sys.path.insert(0, HERE)  # compile_watch


def peak_gib():
    import jax
    stats = jax.devices()[0].memory_stats() or {}
    return round(stats["peak_bytes_in_use"] / 2**30, 2) if "peak_bytes_in_use" in stats else None


MIN_GENS_WITH_EVOSAX = 3


def split_cpu(devices: int) -> None:
    """Plain JAX's CPU split (no library code), for the peers: ``devices`` CPU devices, before JAX starts."""
    import jax
    if devices != 1:
        jax.config.update("jax_num_cpu_devices", devices)


def timed_calls(call, state, keys, label: str):
    """Calls ``call(state, key) -> (state, out)`` once untimed-but-clocked (the compile), then once per key in
    ``keys``, timing each call to ``block_until_ready`` and recording what JAX traced or compiled inside it.

    Returns ``(first_s, seconds [len(keys)], compiled [len(keys)] (bool), outs [len(keys)])``.
    """
    import jax
    from compile_watch import watch

    began = time.perf_counter()
    state, out = call(state, keys[0])
    jax.block_until_ready(out)
    first_s = time.perf_counter() - began
    seconds, compiled, outs = [], [], []
    for key in keys:
        with watch() as seen:
            began = time.perf_counter()
            state, out = call(state, key)
            jax.block_until_ready(out)
            seconds.append(time.perf_counter() - began)
        compiled.append(bool(seen))
        outs.append(out)
    return first_s, seconds, compiled, outs


def steady_state(first_s: float, seconds: list[float], compiled: list[bool], label: str) -> dict:
    """Splits timed calls into the one-off compile and the per-generation time.

    Timed calls that traced or compiled (a retrace: evosax's second call) must come first; their time and
    the first call's are the compile (``compile_s``, with ``retraces`` counting them); the per-generation time
    is the median of the calls after them. A compile after a clean call, or no clean call at all, raises
    :class:`compile_watch.CompiledInTimedRegion`: no per-generation figure would then be free of a compile.
    """
    import numpy as np
    from compile_watch import CompiledInTimedRegion

    retraces = 0
    while retraces < len(compiled) and compiled[retraces]:
        retraces += 1
    late = [i for i, did in enumerate(compiled) if did and i >= retraces]
    if late:
        raise CompiledInTimedRegion(f"{label}: timed generation {late[0]} compiled after a generation that did "
                                    "not; no steady state to report")
    if retraces == len(seconds):
        raise CompiledInTimedRegion(f"{label}: every one of the {len(seconds)} timed generations compiled; "
                                    "time more generations (--gens)")
    return {"compile_s": round(first_s + sum(seconds[:retraces]), 2), "retraces": retraces,
            "sec_per_gen": round(float(np.median(seconds[retraces:])), 4),
            "times": [round(t, 4) for t in seconds], "compiled": compiled}


def generation_keys(gens: int):
    """``gens`` generation keys, made (and their ``fold_in`` compiled) before any timing starts."""
    import jax
    key = jax.random.PRNGKey(0)
    return jax.block_until_ready([jax.random.fold_in(key, g) for g in range(gens)])


def worker(env: str, backend: str, pop: int, steps: int, gens: int, early_exit: bool,
           cpu_devices: str = "1", block_size: int | None = None, hidden: tuple[int, ...] = (64, 64)) -> dict:
    """One configuration of ours, in this process: compile once, time ``gens`` generations.

    ``cpu_devices``: ``"auto"`` (the most cores dividing ``pop``) or a count; on a CPU the population is
    sharded over that many devices (:mod:`evojax_rl.cpu`), on a GPU it changes nothing. ``block_size``: the
    rollout's episodes per block (``make_generation(block_size=...)``), None for the whole population at once.
    ``hidden``: the MLP's hidden sizes (64-64 by default; 32-32 is evosax's network in ``evosax_worker``)."""
    from evojax_rl import cpu
    cpu.split(cpu.devices_for(pop) if cpu_devices == "auto" else int(cpu_devices))

    import jax

    chunk, carry = build_ours(env, backend, pop, steps, early_exit, block_size, hidden)
    keys = generation_keys(gens)
    first_s, times, compiled, outs = timed_calls(chunk, carry, keys, "ours")
    per_generation = [jax.tree_util.tree_map(lambda leaf: leaf[0], metrics) for metrics in outs]
    steady = steady_state(first_s, times, compiled, "ours")
    return {"mode": "ours", "env": env, "backend": backend, "pop": pop, "steps": steps,
            "device": str(jax.devices()[0].device_kind), "devices": len(jax.devices()), "block_size": block_size,
            "hidden": list(hidden), **steady, "env_steps_per_s": round(pop * steps / steady["sec_per_gen"]),
            "simulated_steps_per_gen": [float(m.steps_simulated) for m in per_generation],
            "alive_steps_per_gen": [int(m.env_steps) for m in per_generation],
            "max_return": [float(m.max_return) for m in per_generation], "peak_gib": peak_gib()}


def build_ours(env: str, backend: str, pop: int, steps: int, early_exit: bool = False, block_size: int | None = None,
               hidden: tuple[int, ...] = (64, 64)):
    """Ours' generation as ``(call, carry)``, ``call(carry, key) -> (carry, metrics)`` (one jitted chunk of one
    generation): OpenAI-ES (sigma 0.05, Adam 0.01), MLP ``hidden`` tanh, observation normalisation."""
    import jax

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import make_chunk, make_generation

    task = tasks.brax(env, backend=backend, episode_length=steps)
    policy = policies.mlp(hidden_sizes=tuple(hidden))
    solver = solvers.openai_es(pop, sigma=0.05, learning_rate=0.01)
    init, step = make_generation(task, policy, solver, early_exit=early_exit, block_size=block_size)
    carry = jax.block_until_ready(jax.jit(init)(jax.random.PRNGKey(0)))
    return make_chunk(step, 1), carry


def raw_worker(env_name: str, backend: str, pop: int, steps: int, gens: int, devices: int = 1) -> dict:
    """The physics ceiling on ``devices`` devices: plain brax and ``jax.sharding``, none of evojax_rl.

    ``../shared/peers/bench_brax.py raw``'s program (``envs.create(..., auto_reset=False)``, no policy, a
    deterministic action pattern ``sin(0.1 t + phase)`` per environment, the reward summed in a
    ``lax.scan``), with the batch sharded over a one-axis mesh of ``devices`` devices (on a CPU split into that
    many by ``jax_num_cpu_devices``; on a GPU the devices there are) by sharding constraints on the keys and
    phases, so that XLA partitions the whole scan. One device is bench_brax.py's program as it is.
    """
    split_cpu(devices)
    import jax

    mesh_devices = jax.devices()[:devices] if jax.devices()[0].platform == "cpu" else jax.devices()
    built = build_raw(env_name, backend, pop, steps, mesh_devices)
    if isinstance(built, str):
        return {"mode": "raw", "env": env_name, "backend": backend, "pop": pop, "steps": steps,
                "devices": len(mesh_devices), "error": built}
    roll, _ = built
    keys = generation_keys(gens)
    first_s, times, compiled, _ = timed_calls(roll, None, keys, "raw")
    steady = steady_state(first_s, times, compiled, "raw")
    return {"mode": "raw", "env": env_name, "backend": backend, "pop": pop, "steps": steps,
            "device": str(mesh_devices[0].device_kind), "devices": len(mesh_devices), **steady,
            "env_steps_per_s": round(pop * steps / steady["sec_per_gen"]), "peak_gib": peak_gib()}


def build_raw(env_name: str, backend: str, pop: int, steps: int, mesh_devices):
    """The raw stepper of :func:`raw_worker` on ``mesh_devices`` as ``(call, None)``, ``call(None, key) ->
    (None, returns [pop])``; or, where it cannot run, the reason (a str)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from brax import envs
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    if pop % len(mesh_devices):
        raise SystemExit(f"raw: pop {pop} must be divisible by the {len(mesh_devices)} devices")
    if backend == "mjx" and mesh_devices[0].platform == "cpu" and len(mesh_devices) > 1:
        # jaxlib 0.10.2's batched LAPACK Cholesky (MJX's solver) waits on the intra-op pool that the device
        # executions occupy: this program hangs at 0 % CPU (RESULTS.md, "Physics throughput with the CPU
        # split"). Plain brax has no way around it; evojax_rl routes MJX's Cholesky, which a raw stepper must not.
        import jaxlib
        if tuple(int(part) for part in jaxlib.__version__.split(".")[:2]) < (0, 11):
            return ("not run: MJX on a split CPU deadlocks in jaxlib "
                    f"{jaxlib.__version__}'s batched LAPACK Cholesky (no raw ceiling on {len(mesh_devices)} devices)")
    batch = NamedSharding(Mesh(np.asarray(mesh_devices), ("population",)), PartitionSpec("population"))
    env = envs.create(env_name, backend=backend, episode_length=steps, auto_reset=False)

    @jax.jit
    def roll(_, key):
        keys = jax.lax.with_sharding_constraint(jax.random.split(key, pop), batch)
        s = jax.vmap(env.reset)(keys)
        phase = jax.lax.with_sharding_constraint(
            jax.random.uniform(key, (pop, env.action_size), maxval=6.28), batch)

        def body(c, t):
            s, r = c
            s = jax.vmap(env.step)(s, jnp.sin(0.1 * t + phase))
            return (s, r + s.reward), None

        (s, r), _ = jax.lax.scan(body, (s, jnp.zeros(pop)), jnp.arange(steps, dtype=jnp.float32))
        return None, jax.lax.with_sharding_constraint(r, batch)

    return roll, None


def evosax_worker(env_name: str, backend: str, pop: int, steps: int, gens: int) -> dict:
    """evosax as a user runs it, on one device: ``bench_brax.py evosax``'s program.

    evosax 0.3.2 ``Open_ES`` (Adam 0.01, sigma 0.05) with ``BraxProblem`` (MLP 32-32 tanh, one rollout per
    candidate, observation normalisation), ask-eval-tell in one ``jax.jit``. Its generation retraces on its
    second call (the carry's weak dtypes become strong), which :func:`steady_state` counts as compile.
    """
    import jax

    gen, carry, keys = build_evosax(env_name, backend, pop, steps, gens)
    first_s, times, compiled, outs = timed_calls(gen, carry, keys, "evosax")
    steady = steady_state(first_s, times, compiled, "evosax")
    best = [float(f) for f in outs]
    return {"mode": "evosax", "env": env_name, "backend": backend, "pop": pop, "steps": steps,
            "device": str(jax.devices()[0].device_kind), "devices": 1, **steady,
            "env_steps_per_s": round(pop * steps / steady["sec_per_gen"]), "best_last": best[-1],
            "best_max": max(best), "peak_gib": peak_gib()}


def build_evosax(env_name: str, backend: str, pop: int, steps: int, gens: int):
    """:func:`evosax_worker`'s generation as ``(call, carry, keys)``: ``call(carry, key) -> (carry, best)``
    and ``gens`` of evosax's own (new-style) generation keys."""
    import jax
    import optax
    from brax import envs
    from evosax.algorithms import Open_ES
    from evosax.problems.networks import MLP, tanh_output_fn
    from evosax.problems.rl.brax import BraxProblem

    e = envs.create(env_name, backend=backend)
    policy = MLP(layer_sizes=(32, 32, e.action_size), output_fn=tanh_output_fn)
    problem = BraxProblem(env_name, policy, episode_length=steps, num_rollouts=1,
                          use_normalize_obs=True, env_kwargs={"backend": backend})
    key = jax.random.key(0)
    sol = problem.sample(key)
    es = Open_ES(population_size=pop, solution=sol, optimizer=optax.adam(0.01),
                 std_schedule=optax.constant_schedule(0.05))
    params = es.default_params
    carry = (es.init(key, sol, params), problem.init(key))

    @jax.jit
    def gen(carry, key):
        state, pstate = carry
        k1, k2, k3 = jax.random.split(key, 3)
        population, state = es.ask(k1, state, params)
        fitness, pstate, _ = problem.eval(k2, population, pstate)
        state, _ = es.tell(k3, population, -fitness, state, params)
        return (state, pstate), fitness.max()

    return gen, carry, jax.block_until_ready([jax.random.fold_in(key, g) for g in range(gens)])


def interleaved_worker(env: str, backend: str, pop: int, steps: int, gens: int, sides: list[str]) -> list[dict]:
    """Every side of ``sides`` in this one process on one device, their timed generations interleaved.

    ``sides``: ``"raw"``, ``"evosax"`` and ``"ours:H1,H2"`` (ours with MLP hidden sizes H1-H2). Each side is
    built and called once (its compile), then round ``g`` of ``gens`` times one generation of every side, the
    order rotated by one side per round, so that a machine whose speed drifts over minutes (a shared or
    throttled CPU) slows every side alike instead of whichever ran during the slow minutes. Returns one row per
    side as the one-process workers do (``env_steps_per_s`` from the median of the clean timed calls)."""
    import jax
    from compile_watch import watch

    built = {}
    for side in sides:
        if side == "raw":
            made = build_raw(env, backend, pop, steps, jax.devices()[:1])
            if isinstance(made, str):
                raise SystemExit(made)
            built[side] = (*made, generation_keys(gens + 1))
        elif side == "evosax":
            built[side] = build_evosax(env, backend, pop, steps, gens + 1)
        else:
            hidden = tuple(int(part) for part in side.split(":", 1)[1].split(","))
            built[side] = (*build_ours(env, backend, pop, steps, hidden=hidden), generation_keys(gens + 1))
    state, first_s, seconds, compiled = {}, {}, {side: [] for side in sides}, {side: [] for side in sides}
    for side, (call, carry, keys) in built.items():
        began = time.perf_counter()
        carry, out = call(carry, keys[0])
        jax.block_until_ready(out)
        first_s[side], state[side] = time.perf_counter() - began, carry
    for g in range(gens):
        for i in range(len(sides)):
            side = sides[(g + i) % len(sides)]
            call, _, keys = built[side]
            with watch() as seen:
                began = time.perf_counter()
                state[side], out = call(state[side], keys[g + 1])
                jax.block_until_ready(out)
                seconds[side].append(time.perf_counter() - began)
            compiled[side].append(bool(seen))
    rows = []
    for side in sides:
        steady = steady_state(first_s[side], seconds[side], compiled[side], side)
        mode, _, hidden = side.partition(":")
        rows.append({"mode": mode, "side": side, "hidden": hidden or None, "env": env, "backend": backend,
                     "pop": pop, "steps": steps, "device": str(jax.devices()[0].device_kind), "devices": 1,
                     **steady, "env_steps_per_s": round(pop * steps / steady["sec_per_gen"])})
    return rows


def training_layers(env: str, backend: str, pop: int, steps: int):
    """``(task, policy, solver)`` of the early-exit and streaming runs: cartpole (argmax head) or a brax
    environment, MLP 64-64, OpenAI-ES."""
    from evojax_rl import policies, solvers, tasks

    if env in ("cartpole",):
        return (tasks.make(env), policies.mlp(hidden_sizes=(64, 64), head=policies.argmax()),
                solvers.openai_es(pop, sigma=0.05, learning_rate=0.01))
    return (tasks.brax(env, backend=backend, episode_length=steps), policies.mlp(hidden_sizes=(64, 64)),
            solvers.openai_es(pop, sigma=0.05, learning_rate=0.01))


def early_exit_run(env: str, backend: str, pop: int, steps: int, gens: int) -> list[dict]:
    """Trains twice from the same seed (identical trajectories): early-exit rollout vs fixed-length scan."""
    import jax
    import numpy as np

    from evojax_rl.evolve import make_chunk, make_generation

    task, policy, solver = training_layers(env, backend, pop, steps)
    rows = []
    for early in (True, False):
        init, step = make_generation(task, policy, solver, early_exit=early)
        chunk = make_chunk(step, 1)
        key = jax.random.PRNGKey(0)
        # The same key every generation, as before: both runs follow one trajectory.
        first_s, times, compiled, outs = timed_calls(chunk, jax.jit(init)(key), [key] * gens,
                                                     f"early_exit={early}")
        compile_s = steady_state(first_s, times, compiled, f"early_exit={early}")["compile_s"]
        per_generation = [jax.tree_util.tree_map(lambda leaf: leaf[0], metrics) for metrics in outs]
        per_gen = [{"seconds": round(t, 4), "simulated": float(m.steps_simulated), "alive": int(m.env_steps),
                    "mean_length": round(float(m.mean_length), 1), "max_return": round(float(m.max_return), 1)}
                   for t, m in zip(times, per_generation)]
        rows.append({"early_exit": early, "compile_s": round(compile_s, 2), "generations": per_gen,
                     "episode_length": task.episode_length,
                     "device": str(jax.devices()[0].device_kind), "total_seconds":
                     round(float(np.sum([g["seconds"] for g in per_gen])), 2)})
    return rows


STREAM_KNOBS = {"slots": "slots", "factor": "SLOT_FACTOR", "tail": "TAIL_FACTOR", "smallest": "SMALLEST_POOL",
                "chunk": "CHUNK_SIZE", "lookup": "LOOKUP"}


def parse_variant(spec: str) -> dict:
    """A streaming variant: ``"default"`` or comma-free ``key=value`` pairs joined by ``/`` (``slots=16/tail=1``):
    ``slots`` (the rollout's), ``factor``, ``tail``, ``smallest``, ``chunk``, ``lookup``
    (:mod:`evojax_rl.streaming`'s SLOT_FACTOR, TAIL_FACTOR, SMALLEST_POOL, CHUNK_SIZE, LOOKUP)."""
    if spec == "default":
        return {}
    variant = {}
    for part in spec.split("/"):
        key, _, value = part.partition("=")
        if key not in STREAM_KNOBS or not value:
            raise SystemExit(f"--stream-variants: {part!r} is not KEY=VALUE with KEY one of {', '.join(STREAM_KNOBS)}")
        variant[key] = value if key == "lookup" else int(value)
    return variant


def stream_run(env: str, backend: str, pop: int, steps: int, gens: int, variants: list[str]) -> list[dict]:
    """Trains ``env`` from the same seed with the fixed-length scan, the early-exit batch and the stream (once per
    variant, :func:`parse_variant`): per generation the steps simulated and alive, the wall time and the returns.

    Every side gets the same populations while the rollouts' returns agree (they are the batch rollout's), so
    the rows compare the same episodes. Each side's first call compiles and is not timed. The timed generations
    are interleaved, generation g of every side before generation g + 1 of any, so that a change in the
    machine's load reaches every side alike; every timed call is checked for compiles (:func:`steady_state`)."""
    import jax
    import numpy as np
    from compile_watch import watch

    from evojax_rl import streaming
    from evojax_rl.evolve import make_chunk, make_generation

    task, policy, solver = training_layers(env, backend, pop, steps)
    sides = [("fixed", {"early_exit": False}, {}), ("early", {}, {})]
    sides += [(f"stream {spec}", {"rollout_mode": "stream"}, parse_variant(spec)) for spec in variants]
    key = jax.random.PRNGKey(0)
    runs = []
    for label, fields, knobs in sides:
        saved = {name: getattr(streaming, name) for name in STREAM_KNOBS.values() if name != "slots"}
        for name, value in knobs.items():
            if name == "slots":
                fields = {**fields, "slots": value}
            else:
                setattr(streaming, STREAM_KNOBS[name], value)
        try:
            init, step = make_generation(task, policy, solver, **fields)
        finally:
            for name, value in saved.items():
                setattr(streaming, name, value)
        chunk = make_chunk(step, 1)
        began = time.perf_counter()
        carry, out = chunk(jax.jit(init)(key), key)     # the compile, with generation 0
        jax.block_until_ready(out)
        runs.append({"label": label, "chunk": chunk, "carry": carry, "first_s": time.perf_counter() - began,
                     "times": [], "compiled": [], "outs": []})
        print(f"  {env} {label}: compile + generation 0 {runs[-1]['first_s']:.1f} s", file=sys.stderr, flush=True)
    for _ in range(gens):
        for run in runs:
            with watch() as seen:
                began = time.perf_counter()
                run["carry"], out = run["chunk"](run["carry"], key)
                jax.block_until_ready(out)
                run["times"].append(time.perf_counter() - began)
            run["compiled"].append(bool(seen))
            run["outs"].append(out)
    rows = []
    for run in runs:
        compile_s = steady_state(run["first_s"], run["times"], run["compiled"], run["label"])["compile_s"]
        per_generation = [jax.tree_util.tree_map(lambda leaf: leaf[0], metrics) for metrics in run["outs"]]
        rows.append({"side": run["label"], "env": env, "backend": backend, "pop": pop,
                     "episode_length": task.episode_length, "compile_s": compile_s,
                     "device": str(jax.devices()[0].device_kind),
                     "generations": [{"generation": int(m.generation), "seconds": round(t, 4),
                                      "simulated": float(m.steps_simulated), "alive": int(m.env_steps),
                                      "mean_length": round(float(m.mean_length), 1),
                                      "mean_return": float(m.mean_return), "max_return": float(m.max_return)}
                                     for t, m in zip(run["times"], per_generation)],
                     "total_seconds": round(float(np.sum(run["times"])), 3)})
    return rows


def stream_tables(rows: list[dict], after: int = 3, long_limit: float = 200.0) -> list[str]:
    """Markdown: per generation the three rollouts side by side (the first stream variant), then one line per
    side of totals: simulated / alive from generation ``after`` on, and the generation rate against early exit
    over the generations whose mean episode length is at most ``long_limit``."""
    by_side = {row["side"]: row for row in rows}
    fixed, early = by_side["fixed"], by_side["early"]
    streams = [row for row in rows if row["side"].startswith("stream")]
    first = streams[0]
    lines = [f"| gen | mean length | alive steps | simulated: fixed / early / {first['side']} | early sim/alive | "
             "stream sim/alive | s/gen fixed | s/gen early | s/gen stream | stream vs early | mean return, max "
             "abs. difference over the sides |",
             "| ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for index, (f, e, s) in enumerate(zip(fixed["generations"], early["generations"], first["generations"])):
        returns = [row["generations"][index]["mean_return"] for row in rows]
        lines.append(f"| {e['generation']} | {e['mean_length']} | {e['alive']:,} | {f['simulated']:,.0f} / "
                     f"{e['simulated']:,.0f} / {s['simulated']:,.0f} | {e['simulated'] / e['alive']:.2f} | "
                     f"{s['simulated'] / s['alive']:.2f} | {f['seconds']} | {e['seconds']} | {s['seconds']} | "
                     f"{e['seconds'] / s['seconds']:.2f}x | {e['mean_return']:.2f}, "
                     f"{max(returns) - min(returns):.2g} |")
    lines += ["", f"| side | compile s | timed s (all) | simulated / alive, gen >= {after} | worst generation, gen >= "
              f"{after} | rate vs early, gens with mean length <= {long_limit:g} | rate vs early, all gens | "
              "max abs. mean-return difference vs early |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for row in rows:
        late = [(g, e) for g, e in zip(row["generations"], early["generations"]) if g["generation"] >= after]
        short = [(g, e) for g, e in zip(row["generations"], early["generations"]) if e["mean_length"] <= long_limit]
        ratio = sum(g["simulated"] for g, _ in late) / max(1, sum(g["alive"] for g, _ in late))
        worst = max((g["simulated"] / g["alive"] for g, _ in late), default=float("nan"))
        rate_short = (sum(e["seconds"] for _, e in short) / sum(g["seconds"] for g, _ in short)) if short else None
        rate_all = early["total_seconds"] / row["total_seconds"]
        diff = max(abs(g["mean_return"] - e["mean_return"]) for g, e in zip(row["generations"], early["generations"]))
        lines.append(f"| {row['side']} | {row['compile_s']} | {row['total_seconds']} | {ratio:.2f} | {worst:.2f} | "
                     f"{cell(rate_short, '{:.2f}x')} ({len(short)} gens) | {rate_all:.2f}x | {diff:.3g} |")
    return lines


def host_run(env_id: str, pop: int, gens: int, workers: int | None, num_envs: int | None) -> dict:
    """Ours on a Gymnasium id (whole generations, timed after the first) and the two random-action ceilings."""
    import gymnasium
    import jax
    import numpy as np

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import make_chunk, make_generation
    from evojax_rl.tasks.gymnasium import RESET, STEP

    task = tasks.gymnasium(env_id, num_envs=num_envs, workers=workers)
    workers, num_envs = task.host_rollout.workers, task.host_rollout.num_envs
    head = policies.argmax() if task.discrete else policies.continuous()
    init, step = make_generation(task, policies.mlp((64, 64), head=head), solvers.openai_es(pop))
    chunk = make_chunk(step, 1)
    run_key = jax.random.PRNGKey(0)
    carry = jax.jit(init)(run_key)
    began = time.perf_counter()
    carry, _ = chunk(carry, run_key)
    first_s = time.perf_counter() - began
    times, steps = [], 0
    for _ in range(gens):
        began = time.perf_counter()
        carry, metrics = chunk(carry, run_key)
        steps += int(np.sum(np.asarray(metrics.env_steps)))
        times.append(round(time.perf_counter() - began, 3))
    ours = steps / sum(times)
    task.host_rollout.close()

    # The same groups and processes, random actions, each environment reset as its episode ends.
    envs = task.host_rollout._vector_env(task.episode_length)
    space, rng = task.host_rollout.space, np.random.default_rng(0)
    commands = np.zeros((num_envs, space.action_width + 2))
    commands[:, -2], commands[:, -1] = RESET, np.arange(num_envs)
    task.host_rollout._step(envs, commands)
    commands[:, -2], commands[:, -1] = STEP, np.arange(num_envs)   # reset with a seed when an episode ends
    iterations = max(1, steps // num_envs)
    began = time.perf_counter()
    for _ in range(iterations):
        if space.discrete:
            commands[:, 0] = rng.integers(space.action_size, size=num_envs)
        else:
            commands[:, :space.action_size] = rng.uniform(-1, 1, (num_envs, space.action_size))
        task.host_rollout._step(envs, commands)
    groups = iterations * num_envs / (time.perf_counter() - began)
    task.host_rollout.close()

    # Gymnasium's own vector environment of num_envs environments (one process each when workers > 1).
    vector = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="async" if workers > 1 else "sync",
                                **({"vector_kwargs": {"context": "forkserver"}} if workers > 1 else {}))
    vector.reset(seed=0)
    vector.action_space.seed(0)
    began = time.perf_counter()
    for _ in range(iterations):
        vector.step(vector.action_space.sample())
    bare = iterations * num_envs / (time.perf_counter() - began)
    vector.close()
    return {"env": env_id, "pop": pop, "workers": workers, "num_envs": num_envs, "ours": ours, "groups": groups,
            "vector": bare, "first_s": round(first_s, 2), "times": times, "steps": steps}


def run_json(command: list[str], timeout: float) -> dict:
    """Runs a measurement in a fresh process; returns its last JSON line (or the error)."""
    try:
        done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=timeout,
                              env=dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")))
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        return {"error": (done.stderr or done.stdout)[-600:]}
    return json.loads(lines[-1])


def versions() -> str:
    import importlib.metadata as md
    names = ["jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "evosax", "numpy", "gymnasium", "box2d"]
    found = []
    for name in names:
        try:
            found.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            found.append(f"{name} -")
    return ", ".join(found)


PEERS = ("ours", "raw", "evosax")


def parse_args(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="ant,humanoid,hopper,halfcheetah")
    parser.add_argument("--backends", default="mjx,spring")
    parser.add_argument("--pops", default="256,1024,4096")
    parser.add_argument("--steps", type=int, default=1000, help="episode length (default 1000)")
    parser.add_argument("--gens", type=int, default=3,
                        help=f"timed generations after the first call (default 3; >= {MIN_GENS_WITH_EVOSAX} with "
                             "evosax, whose second call retraces)")
    parser.add_argument("--peers", default="ours,raw,evosax", help="comma list of ours, raw, evosax")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds per measurement process")
    parser.add_argument("--early-exit", metavar="ENV", default=None,
                        help="instead: per-generation simulated steps and wall time, early exit vs fixed length")
    parser.add_argument("--stream", metavar="ENVS", default=None,
                        help="instead: train each of ENVS (comma list) with the fixed scan, early exit and the "
                             "episode-streaming rollout; per generation simulated and alive steps, wall time, returns")
    parser.add_argument("--stream-variants", default="default",
                        help="--stream: comma list of streaming variants, each 'default' or KEY=VALUE pairs joined "
                             "by '/' with KEY slots, factor, tail, smallest, chunk or lookup, e.g. default,slots=8,"
                             "slots=16/tail=1 (default: default)")
    parser.add_argument("--json", metavar="PATH", default=None, help="also write every raw row here")
    parser.add_argument("--cpu-devices", default="1",
                        help="comma list of CPU splits to measure ours and raw with: 'auto' (the most cores "
                             "dividing the population, evojax_rl.cpu) and/or counts, e.g. 1,auto; raw shards the "
                             "same batch over the same devices, evosax runs on one device as it comes. No effect "
                             "on a GPU (default: 1)")
    parser.add_argument("--block-sizes", default="none",
                        help="comma list of rollout block sizes to measure ours with (make_generation's "
                             "block_size): 'none' (the whole population at once) and/or ints, e.g. none,256; "
                             "each must divide the population (default: none)")
    parser.add_argument("--host", action="store_true",
                        help="instead: the Gymnasium host rollout on the --envs ids (Gymnasium ids) against bare "
                             "vector-env loops with random actions")
    parser.add_argument("--workers", type=int, default=None,
                        help="--host: worker processes (default: the task's, the usable cores)")
    parser.add_argument("--num-envs", type=int, default=None,
                        help="--host: environments stepped together (default: the task's, 8 per worker)")
    parser.add_argument("--hidden", default="64,64",
                        help="ours' MLP hidden sizes, comma list (default 64,64; evosax's network is 32,32, so "
                             "--hidden 32,32 compares the same policy on both sides); with --interleave several "
                             "networks joined by '/', e.g. 64,64/32,32")
    parser.add_argument("--interleave", action="store_true",
                        help="instead: every side in one process on one device, their timed generations "
                             "interleaved round by round (a CPU whose speed drifts then slows every side alike)")
    # MODE ENV BACKEND POP STEPS GENS EARLY CPUS BLOCK [HIDDEN]
    parser.add_argument("--worker", nargs="+", help=argparse.SUPPRESS)
    parser.add_argument("--interleave-worker", metavar="JSON", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        if len(args.worker) not in (9, 10):
            parser.error(f"--worker takes 9 or 10 values, got {len(args.worker)}")
        return args
    if args.interleave_worker:
        return args
    args.hidden_variants = []
    for spec in args.hidden.split("/"):
        try:
            sizes = tuple(int(part) for part in spec.split(",") if part.strip())
        except ValueError:
            sizes = ()
        if not sizes or min(sizes) < 1:
            parser.error(f"--hidden takes a comma list of ints >= 1, e.g. 64,64 or 32,32; got {args.hidden!r}")
        args.hidden_variants.append(sizes)
    args.hidden_sizes = args.hidden_variants[0]
    if len(args.hidden_variants) > 1 and not args.interleave:
        parser.error(f"--hidden {args.hidden!r} names several networks; that needs --interleave (one network per "
                     "side otherwise)")
    if args.interleave and (args.host or args.stream or args.early_exit):
        parser.error("--interleave measures the brax generation of ours, raw and evosax; it does not combine "
                     "with --host, --stream or --early-exit")
    if args.interleave and args.cpu_devices != "1":
        parser.error(f"--interleave runs every side on one device; --cpu-devices must be 1, got {args.cpu_devices!r}")
    if args.gens < 1:
        parser.error(f"--gens must be >= 1, got {args.gens}")
    args.peers = [part.strip() for part in args.peers.split(",") if part.strip()]
    for peer in args.peers:
        if peer not in PEERS:
            parser.error(f"unknown peer {peer!r} in --peers; choose from {', '.join(PEERS)}")
    if "evosax" in args.peers and not (args.early_exit or args.stream) and args.gens < MIN_GENS_WITH_EVOSAX:
        parser.error(f"--gens must be >= {MIN_GENS_WITH_EVOSAX} when evosax is among --peers, got {args.gens}: "
                     "evosax's jitted generation retraces on its second call, so its first timed generation is "
                     "a compile, not a generation; its steady state is the median of the timed generations "
                     "after the retrace, and that needs at least two")
    args.splits = [part.strip() for part in args.cpu_devices.split(",") if part.strip()]
    for part in args.splits:
        if part != "auto" and not (part.isdigit() and int(part) >= 1):
            parser.error(f"--cpu-devices takes 'auto' or ints >= 1, got {part!r}")
    args.blocks = [part.strip() for part in args.block_sizes.split(",") if part.strip()]
    for part in args.blocks:
        if part != "none" and not (part.isdigit() and int(part) >= 1):
            parser.error(f"--block-sizes takes 'none' or ints >= 1, got {part!r}")
    return args


def run_worker(mode: str, env: str, backend: str, pop: str, steps: str, gens: str, early: str, cpus: str,
               block: str, hidden: str = "64,64") -> dict:
    """The ``--worker`` entry: one measurement of one side in this process."""
    pop, steps, gens = int(pop), int(steps), int(gens)
    if mode == "ours":
        return worker(env, backend, pop, steps, gens, early == "1", cpus, None if block == "none" else int(block),
                      tuple(int(part) for part in hidden.split(",")))
    if mode == "raw":
        return raw_worker(env, backend, pop, steps, gens, int(cpus))
    return evosax_worker(env, backend, pop, steps, gens)


def interleaved_main(args) -> int:
    """``--interleave``: one process per (env, backend, pop) runs every side; prints a table per side with the
    ratios to raw and to evosax, and every timed generation in the order they ran."""
    sides = (["raw"] if "raw" in args.peers else []) + (["evosax"] if "evosax" in args.peers else []) + \
        ([f"ours:{','.join(map(str, h))}" for h in args.hidden_variants] if "ours" in args.peers else [])
    print(f"\ninterleaved: every side in one process on one device; after each side's first call (its compile), "
          f"{args.gens} rounds of one timed generation per side, the order rotated each round; steps/s from the "
          "median of each side's clean timed generations (evosax's retrace counted as its compile)")
    print("\n| env | backend | pop | side | MLP | steps/s | / raw | / evosax | compile s | timed generations s |")
    print("| --- | --- | ---: | --- | --- | ---: | ---: | ---: | ---: | --- |", flush=True)
    every = []
    for env in args.envs.split(","):
        for backend in args.backends.split(","):
            for pop in [int(p) for p in args.pops.split(",")]:
                spec = {"env": env, "backend": backend, "pop": pop, "steps": args.steps, "gens": args.gens,
                        "sides": sides}
                began = time.perf_counter()
                found = run_json([sys.executable, os.path.abspath(__file__), "--interleave-worker", json.dumps(spec)],
                                 args.timeout)
                if "error" in found:
                    print(f"<!-- {env} {backend} {pop} interleaved failed: {found['error'][-300:]!r} -->", flush=True)
                    continue
                rows = found["rows"]
                for row in rows:
                    row["wall_s"] = round(time.perf_counter() - began, 1)
                every += rows
                if args.json:
                    with open(args.json, "w") as f:
                        json.dump(every, f, indent=1)
                rate = {row["side"]: row["env_steps_per_s"] for row in rows}
                for row in rows:
                    mine = row["env_steps_per_s"]
                    net = f"{row['hidden'].replace(',', '-')}" if row["hidden"] else \
                        ("32-32" if row["mode"] == "evosax" else "—")
                    print(f"| {env} | {backend} | {pop} | {row['mode']} | {net} | {mine:,} | "
                          f"{cell(mine / rate['raw'] if 'raw' in rate else None, '{:.2f}')} | "
                          f"{cell(mine / rate['evosax'] if 'evosax' in rate else None, '{:.2f}')} | "
                          f"{row['compile_s']} | {times_cell(row)} |", flush=True)
    print("\nload: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) at the end", flush=True)
    return 0


def cell(value, fmt="{:,}"):
    return "—" if value is None else fmt.format(value)


def times_cell(result: dict) -> str:
    """Every timed generation, those that compiled (a retrace, counted as compile) marked with ``*``."""
    if "times" not in result:
        return "—"
    return ", ".join(f"{t}{'*' * did}" for t, did in zip(result["times"], result.get("compiled", [])))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.worker:
        print(json.dumps(run_worker(*args.worker)), flush=True)
        return 0
    if args.interleave_worker:
        spec = json.loads(args.interleave_worker)
        print(json.dumps({"rows": interleaved_worker(**spec)}), flush=True)
        return 0

    import jax

    from evojax_rl.cpu import devices_for
    device = jax.devices()[0]
    on_cpu = device.platform == "cpu"
    print(f"# bench_throughput {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"device: {device.platform} / {device.device_kind} x{len(jax.devices())}; {versions()}")
    print("load: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) at the start")
    print("command: python " + " ".join(sys.argv))

    if args.host:
        rows = [host_run(env_id, int(args.pops.split(",")[0]), args.gens, args.workers, args.num_envs)
                for env_id in args.envs.split(",")]
        if args.json:
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=1)
        print("\n| env | pop | workers x envs | ours steps/s | groups (random) steps/s | vector (random) steps/s "
              "| ours / groups | ours / vector | compile + first generation s | timed generations s |")
        print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
        for row in rows:
            print(f"| {row['env']} | {row['pop']} | {row['workers']} x {row['num_envs'] // row['workers']} | "
                  f"{row['ours']:,.0f} | {row['groups']:,.0f} | {row['vector']:,.0f} | "
                  f"{row['ours'] / row['groups']:.2f} | {row['ours'] / row['vector']:.2f} | {row['first_s']} | "
                  f"{', '.join(map(str, row['times']))} |")
        print("load: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) at the end")
        return 0

    if args.stream:
        backend = args.backends.split(",")[0]
        pop = int(args.pops.split(",")[0])
        variants = [part.strip() for part in args.stream_variants.split(",") if part.strip()]
        for spec in variants:
            parse_variant(spec)
        every = []
        for env in args.stream.split(","):
            rows = stream_run(env, backend, pop, args.steps, args.gens, variants)
            every += rows
            if args.json:
                with open(args.json, "w") as f:
                    json.dump(every, f, indent=1)
            where = backend if env != "cartpole" else "pure JAX"
            print(f"\n{env} ({where}), pop {pop}, {rows[0]['episode_length']}-step limit, {args.gens} timed "
                  "generations after a first (compiling) one, the sides interleaved generation by generation; load "
                  + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) after it\n")
            print("\n".join(stream_tables(rows)), flush=True)
        print("\nload: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) at the end", flush=True)
        return 0

    if args.early_exit:
        backend = args.backends.split(",")[0]
        pop = int(args.pops.split(",")[0])
        rows = early_exit_run(args.early_exit, backend, pop, args.steps, args.gens)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=1)
        early, fixed = rows
        where = backend if args.early_exit != "cartpole" else "pure JAX"
        print(f"\n{args.early_exit} ({where}), pop {pop}, {early['episode_length']}-step limit, {args.gens} "
              f"generations; compile early {early['compile_s']} s, fixed {fixed['compile_s']} s\n")
        print("| gen | mean length | steps simulated (early) | steps simulated (fixed) | s/gen early | s/gen fixed "
              "| speed-up |")
        print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for g, (a, b) in enumerate(zip(early["generations"], fixed["generations"])):
            print(f"| {g} | {a['mean_length']} | {a['simulated']:.0f} | {b['simulated']:.0f} | {a['seconds']} | "
                  f"{b['seconds']} | {b['seconds'] / a['seconds']:.1f}x |")
        print(f"\ntotal wall time: early {early['total_seconds']} s, fixed {fixed['total_seconds']} s "
              f"({fixed['total_seconds'] / early['total_seconds']:.2f}x)")
        return 0

    if args.interleave:
        return interleaved_main(args)

    peers = args.peers
    rows = []
    print(f"\nsteps/s: pop x steps over the median timed generation after any retrace ({args.gens} timed); "
          "compile s: the first call plus any timed call that traced or compiled (a retrace); raw shards the "
          "same batch over ours' devices (plain brax + jax.sharding); evosax runs on one device, as a user runs it; "
          f"ours: MLP {'-'.join(map(str, args.hidden_sizes))} tanh, evosax: MLP 32-32 tanh")
    print("\n| env | backend | pop | ours devices | ours block | ours steps/s | raw devices | raw steps/s | "
          "evosax steps/s (1 device) | ours/raw | ours/evosax | ours peak GiB | evosax peak GiB | ours compile s | "
          "evosax compile s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
          flush=True)
    timings = []

    for env in args.envs.split(","):
        for backend in args.backends.split(","):
            for pop in [int(p) for p in args.pops.split(",")]:
                # Each split as a device count; on a GPU every split is the GPU.
                counts = {split: (devices_for(pop) if split == "auto" else int(split)) if on_cpu else 1
                          for split in args.splits}
                variants = [(split, block) for split in args.splits for block in args.blocks]
                # The peers first, then ours for each variant: every row of one (env, backend, pop) compares
                # against the same evosax measurement and the raw one on its own device count.
                runs = [("raw", count, "none") for count in dict.fromkeys(counts.values())] if "raw" in peers else []
                runs += [("evosax", 1, "none")] if "evosax" in peers else []
                runs += [("ours", split, block) for split, block in variants] if "ours" in peers else []
                found = {}
                for mode, cpus, block in runs:
                    label = (mode, str(cpus), block)
                    command = [sys.executable, os.path.abspath(__file__), "--worker", mode, env, backend, str(pop),
                               str(args.steps), str(args.gens), "0", str(cpus), block,
                               ",".join(map(str, args.hidden_sizes))]
                    began, load_before = time.perf_counter(), os.getloadavg()[0]
                    found[label] = run_json(command, args.timeout)
                    found[label].update(mode=mode, env=env, backend=backend, pop=pop, label_devices=str(cpus),
                                        block=block, wall_s=round(time.perf_counter() - began, 1),
                                        load=f"{load_before:.2f}→{os.getloadavg()[0]:.2f}")
                    rows.append(found[label])
                    timings.append(found[label])
                    print(f"  {mode} devices={cpus} block={block}: {times_cell(found[label])} "
                          f"({found[label]['wall_s']} s)", file=sys.stderr, flush=True)
                    if args.json:   # after every measurement: a run cut short keeps what it measured
                        with open(args.json, "w") as f:
                            json.dump(rows, f, indent=1)

                evo = found.get(("evosax", "1", "none"), {})
                for split, block in (variants if "ours" in peers else [(None, "none")]):
                    mine = found.get(("ours", split, block), {}) if split is not None else {}
                    raw = found.get(("raw", str(counts[split]), "none"), {}) if split is not None else \
                        next((r for key, r in found.items() if key[0] == "raw"), {})
                    ours, raw_rate = mine.get("env_steps_per_s"), raw.get("env_steps_per_s")
                    evo_rate = evo.get("env_steps_per_s")
                    print(f"| {env} | {backend} | {pop} | {cell(mine.get('devices'), '{}')} | "
                          f"{'—' if split is None else block} | {cell(ours)} | {cell(raw.get('devices'), '{}')} | "
                          f"{cell(raw_rate)} | {cell(evo_rate)} | "
                          f"{cell(ours / raw_rate if ours and raw_rate else None, '{:.2f}')} | "
                          f"{cell(ours / evo_rate if ours and evo_rate else None, '{:.2f}')} | "
                          f"{cell(mine.get('peak_gib'), '{}')} | {cell(evo.get('peak_gib'), '{}')} | "
                          f"{cell(mine.get('compile_s'), '{}')} | {cell(evo.get('compile_s'), '{}')} |", flush=True)
                for label, result in found.items():
                    if "error" in result:
                        print(f"<!-- {env} {backend} {pop} {'@'.join(label)} failed: {result['error'][-160:]!r} -->",
                              flush=True)

    print("\nEvery timed generation, seconds (* : it traced or compiled, counted as compile, not as a generation):\n")
    print("| env | backend | pop | side | devices | block | compile s (first call + retraces) | timed generations s "
          "| median s | load (1 min) before→after |")
    print("| --- | --- | ---: | --- | ---: | ---: | ---: | --- | ---: | --- |")
    for result in timings:
        print(f"| {result['env']} | {result['backend']} | {result['pop']} | {result['mode']} | "
              f"{result.get('devices', result['label_devices'])} | {result['block']} | "
              f"{cell(result.get('compile_s'), '{}')} | {times_cell(result)} | "
              f"{cell(result.get('sec_per_gen'), '{}')} | {result.get('load', '')} |")
    print("\nload: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (1, 5, 15 min) at the end", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
