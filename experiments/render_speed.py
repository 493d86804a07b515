"""How long ``render.classic_gif`` takes on a 500-step cartpole episode (issue #27: "took 39 s"), side by side
with another revision's render.py on the same states, in the same process.

    python experiments/render_speed.py                          # this checkout's classic_gif
    python experiments/render_speed.py --against f89c66b        # ... and that revision's, on the same episode
    python experiments/render_speed.py --against f89c66b --profile   # cProfile's top functions of each

The episode: cartpole driven for 500 steps by a hand-written balance controller (no training needed; the
frames drawn are the same whatever drives the pole), recorded as `evojax-rl render` records it (stacked
TaskStates on the device). Each GIF is drawn ``--repeats`` times (default 3); the best and the median wall
time are printed, with the GIF's frame count and size. Results: experiments/RESULTS.md, "Replays".
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import io
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from evojax_rl import render, tasks  # noqa: E402

STEPS = 500


def episode(steps: int = STEPS):
    """[steps + 1] stacked cartpole TaskStates under a PD controller on the pole (and, weakly, the cart)."""
    task = tasks.make("cartpole", episode_length=steps)

    @jax.jit
    def run(key):
        state = task.reset(key)

        def step(state, _):
            x, x_dot, theta, theta_dot = state.obs
            action = (theta + 0.5 * theta_dot + 0.05 * x + 0.1 * x_dot > 0).astype(jnp.int32)
            new = task.step(state, action)
            return new, new

        _, states = jax.lax.scan(step, state, None, length=steps)
        return jax.tree_util.tree_map(lambda first, rest: jnp.concatenate([first[None], rest]), state, states)

    states = run(jax.random.PRNGKey(0))
    jax.block_until_ready(states)
    return states


def render_module_at(revision: str):
    """evojax_rl/render.py as it was at ``revision`` (git show), imported beside this checkout's."""
    text = subprocess.run(["git", "show", f"{revision}:evojax_rl/render.py"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = os.path.join(tempfile.mkdtemp(prefix="render_at_"), f"render_{revision}.py")
    with open(path, "w") as file:
        file.write(text)
    spec = importlib.util.spec_from_file_location(f"render_{revision}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def time_gif(module, states, repeats: int, profile: bool) -> dict:
    from PIL import Image

    path = os.path.join(tempfile.mkdtemp(prefix="render_speed_"), "replay.gif")
    seconds = []
    for _ in range(repeats):
        began = time.perf_counter()
        module.classic_gif("cartpole", states, STEPS, path)
        seconds.append(time.perf_counter() - began)
    if profile:
        profiler = cProfile.Profile()
        profiler.runcall(module.classic_gif, "cartpole", states, STEPS, path)
        text = io.StringIO()
        pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(18)
        print(text.getvalue())
    image = Image.open(path)
    return {"best_s": min(seconds), "median_s": statistics.median(seconds), "frames": image.n_frames,
            "size": image.size, "bytes": os.path.getsize(path)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", metavar="REVISION", help="also time render.py as it was at this revision")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", action="store_true", help="print cProfile's top functions of each")
    args = parser.parse_args()
    states = episode()
    modules = [("this checkout", render)]
    if args.against:
        modules.insert(0, (args.against, render_module_at(args.against)))
    print(f"cartpole, {STEPS} steps, classic_gif (every 2nd step drawn); jax {jax.__version__} on "
          f"{jax.devices()[0].platform}, {os.cpu_count()} CPUs")
    results = {}
    for name, module in modules:
        results[name] = result = time_gif(module, states, args.repeats, args.profile)
        print(f"{name:>14}: best {result['best_s']:.2f} s, median {result['median_s']:.2f} s of {args.repeats}; "
              f"{result['frames']} frames of {result['size'][0]}x{result['size'][1]}, {result['bytes']:,} bytes",
              flush=True)
    if args.against:
        print(f"speed-up: {results[args.against]['best_s'] / results['this checkout']['best_s']:.1f}x (best times)")


if __name__ == "__main__":
    main()
