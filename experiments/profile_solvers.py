#!/usr/bin/env python
"""Where a compiled generation spends its device time: ours against evosax's same algorithm, kernel by kernel.

``bench_solvers.py`` says how fast a generation is; this script says why, for one (solver, function,
dimension, population) cell. It compiles the same ``lax.scan`` of ``--generations`` generations that the
benchmark times (ask -> ``jax.vmap`` of the objective -> tell; ``bench_solvers.compile_scan``), for ours and
for the peer, runs it once untimed (every later call starts from the state that call ended in, as in the
benchmark), a few times untraced, then ``--traced`` times under ``jax.profiler.trace``, and reads
the trace back with ``jax.profiler.ProfileData``. It prints, per implementation, the best untraced wall time
per generation and, for every timeline of the device (on a GPU its streams and its "XLA Ops" line; on the CPU
XLA's thread pool), the total time per generation and the ``--top`` most expensive kernels or ops by name
(time per generation and launches per generation). Optimised HLO of each program goes to ``--hlo-dir`` if
given, for reading side by side.

Example (the CMA-ES cell of issue #2 on the GPU; see experiments/RESULTS.md):

    python experiments/profile_solvers.py --solver cma_es --function sphere --dimension 1000 --pop-size 256

Times under the profiler are a little higher than untraced ones; compare the two implementations' lines with
each other, not with the benchmark's table. evosax is imported only here and in bench_solvers.py.
"""
from __future__ import annotations

import argparse
import collections
import glob
import importlib.util
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_solvers  # noqa: E402  (the programs and the compiled scan are the benchmark's own)

from evojax_rl import functions, solvers  # noqa: E402

IMPLEMENTATIONS = ("ours", "evosax")


def build(label: str, spec, pop: int, objective, x0):
    """The benchmark's program for ``label`` (ours or evosax)."""
    if label == "ours":
        return bench_solvers.ours_program(spec, pop, objective.fn)
    return bench_solvers.evosax_program(spec, pop, objective.fn, x0)


def device_timelines(profile, backend: str):
    """Yields ``(plane name, line name, events)`` for the device's timelines in a trace.

    On a GPU the device planes are named ``/device:GPU:<i>``; on the CPU, XLA's kernels run on the host
    plane's ``tf_XLA...`` thread-pool lines (the ``python`` line is the host side and is skipped).
    """
    for plane in profile.planes:
        if "/device:GPU" in plane.name or "/device:TPU" in plane.name:
            for line in plane.lines:
                yield plane.name, line.name, list(line.events)
        elif backend == "cpu" and plane.name == "/host:CPU":
            for line in plane.lines:
                if line.name.startswith("tf_XLA"):
                    yield plane.name, line.name, list(line.events)


def summarize(events, per: int, top: int) -> tuple[float, list[tuple[float, float, str]]]:
    """Total microseconds per generation and the ``top`` names by time: ``(us/gen, launches/gen, name)``."""
    totals: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    for event in events:
        entry = totals[event.name]
        entry[0] += event.duration_ns
        entry[1] += 1
    total_us = sum(ns for ns, _ in totals.values()) / per / 1e3
    ranked = sorted(totals.items(), key=lambda item: -item[1][0])[:top]
    return total_us, [(ns / per / 1e3, count / per, name) for name, (ns, count) in ranked]


def profile_one(label: str, args, spec, objective, x0) -> list[str]:
    """Compiles, times and traces one implementation; returns its report lines."""
    key = jax.random.key(0)
    program = build(label, spec, args.pop_size, objective, x0)
    carry = program.init(key, x0)
    compiled, compile_s = bench_solvers.compile_scan(program, carry, key, args.generations)
    if args.hlo_dir:
        os.makedirs(args.hlo_dir, exist_ok=True)
        with open(os.path.join(args.hlo_dir, f"{args.solver}_{label}.hlo.txt"), "w") as file:
            file.write(compiled.as_text())
    # Like the benchmark, every call starts where an untimed first call ended: the start-up is not traced.
    carry = bench_solvers.warmed_carry(compiled, carry, key)
    start = jnp.asarray(args.generations, jnp.int32)
    best = float("inf")
    for repeat in range(args.repeats):
        # The benchmark's guard: a timed call that traced or compiled would time the compiler.
        with bench_solvers.no_compile(f"{args.solver} {label}, untraced call {repeat}"):
            began = time.perf_counter()
            jax.block_until_ready(compiled(carry, key, start))
            best = min(best, time.perf_counter() - began)
    lines = [f"### {label}: {best / args.generations * 1e3:.3f} ms per generation untraced "
             f"(best of {args.repeats} calls of {args.generations}; compile {compile_s:.1f} s)", ""]
    with tempfile.TemporaryDirectory() as trace_dir:
        with jax.profiler.trace(trace_dir):
            for _ in range(args.traced):
                jax.block_until_ready(compiled(carry, key, start))
        paths = glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True)
        if not paths:
            return lines + ["(the profiler wrote no trace)", ""]
        profile = jax.profiler.ProfileData.from_file(paths[0])
        per = args.traced * args.generations
        for plane, line, events in device_timelines(profile, jax.default_backend()):
            if not events:
                continue
            total_us, ranked = summarize(events, per, args.top)
            lines.append(f"{plane} · {line}: {total_us:,.1f} µs per generation, "
                         f"{len(events) / per:,.1f} events per generation")
            lines += [f"    {us:10,.1f} µs  x{count:6.2f}  {name[:100]}" for us, count, name in ranked]
            lines.append("")
    return lines


def parse_args(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--solver", default="cma_es", help="solver name (default: cma_es)")
    parser.add_argument("--function", default="sphere", help="objective (default: sphere)")
    parser.add_argument("--dimension", type=int, default=1000, help="default: 1000")
    parser.add_argument("--pop-size", type=int, default=256, help="default: 256")
    parser.add_argument("--generations", type=int, default=20, help="generations per compiled call (default: 20)")
    parser.add_argument("--repeats", type=int, default=5, help="untraced timed calls, best kept (default: 5)")
    parser.add_argument("--traced", type=int, default=3, help="calls under the profiler (default: 3)")
    parser.add_argument("--top", type=int, default=20, help="kernels listed per timeline (default: 20)")
    parser.add_argument("--peers", default=",".join(IMPLEMENTATIONS), help="comma list of ours,evosax")
    parser.add_argument("--hlo-dir", help="also write each program's optimised HLO here")
    args = parser.parse_args(argv)
    try:
        solvers.get(args.solver)
    except ValueError as error:  # its message lists the names and suggests the closest
        parser.error(str(error))
    if args.solver not in bench_solvers.SPECS:
        parser.error(f"--solver {args.solver!r} has no benchmark spec; choose from "
                     f"{', '.join(sorted(bench_solvers.SPECS))}")
    if args.function not in functions.NAMES:
        parser.error(f"unknown --function {args.function!r}; choose from {', '.join(functions.NAMES)}")
    args.peers = [p for p in args.peers.split(",") if p]
    for peer in args.peers:
        if peer not in IMPLEMENTATIONS:
            parser.error(f"unknown peer {peer!r} in --peers; choose from {', '.join(IMPLEMENTATIONS)}")
    if "evosax" in args.peers:
        if bench_solvers.SPECS[args.solver].evosax_class is None:
            parser.error(f"evosax has no counterpart of {args.solver}; pass --peers ours")
        if importlib.util.find_spec("evosax") is None:
            parser.error("evosax is not installed: pip install evosax==0.3.2 (or the bench extra, "
                         "pip install -e '.[bench]'), or pass --peers ours")
    for name in ("dimension", "pop_size", "generations", "repeats", "traced", "top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    spec = bench_solvers.SPECS[args.solver]
    objective = functions.make(args.function, args.dimension)
    x0 = jnp.asarray(bench_solvers.start_point(objective, 0), jnp.float32)
    print(f"# profile_solvers {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}); jax {jax.__version__}")
    print("command: python experiments/profile_solvers.py " + " ".join(sys.argv[1:] if argv is None else argv))
    print(f"cell: {args.solver}, {args.function}, d = {args.dimension}, pop {args.pop_size}\n")
    for label in args.peers:
        print("\n".join(profile_one(label, args, spec, objective, x0)), flush=True)


if __name__ == "__main__":
    main()
