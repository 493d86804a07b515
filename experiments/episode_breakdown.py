"""What a saved brax policy does in its episodes: length and each reward term per episode.

A centre that scores 2168 ± 665 on 16 episodes can be a steady walker whose episodes sometimes fall at the
start, or a slow walker every time; the mean cannot say which, and the two want different remedies. This
script loads the centre and observation statistics from a ``train_to_target.py`` state file (the ours side,
e.g. ``.baseline/v_lin002/ours_seed0.msgpack``), plays ``--episodes`` fresh episodes with the evaluation's
policy input (observations standardised by the frozen statistics and clipped to ±10, as in the rollout), and
prints, per episode, its length, return, the sum of every ``reward_*`` metric the brax environment
reports and the root body's height where it ended (below or above a healthy range: a fall or a jump), then a
summary (episodes ended early, the full-length ones' mean terms). The episodes are stored
whole here (a diagnostic of a few dozen episodes, not the training path).

    python experiments/episode_breakdown.py --state .baseline/v_lin002/ours_seed0.msgpack --episodes 32
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))  # this checkout, installed or not

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import train_to_target  # noqa: E402
from evojax_rl import checkpoint, normalize, runner  # noqa: E402
from evojax_rl.rollout import RolloutConfig, policy_observation  # noqa: E402



def load_centre(config: dict, state_file: str):
    """(task, policy, centre parameters, observation statistics, generation) of an ours-side state file."""
    run = train_to_target.build_ours(config, 0, False)
    identity = train_to_target.run_identity("ours", 0, 0.0, False, config)
    carry, meta = checkpoint.load(state_file, run.template(), config=identity, any_config=True)
    task, policy, solver = runner.build(config)
    return task, policy, solver.center(carry.solver_state), carry.obs_stats, meta["generation"]


def play(task, policy, params, obs_stats, key, episodes: int, length: int,
         rollout: RolloutConfig = RolloutConfig()) -> dict[str, np.ndarray]:
    """[episodes] arrays: ``length``, ``return``, ``mean_abs_action`` and each ``reward_*`` term summed over
    the steps alive (the terminating step included, as the rollout counts it), and ``end_height``, the root
    body's height after the last step alive."""
    shift, scale = normalize.standardizer(obs_stats)

    def episode(key):
        reset_key, policy_key = jax.random.split(key)
        state = task.reset(reset_key)
        terms = sorted(k for k in state.env.metrics if k.startswith("reward_"))

        def one_step(loop, t):
            state, carry, alive = loop
            obs = policy_observation(state.obs, shift, scale, rollout)
            action, carry = policy.apply(params, obs, carry, jax.random.fold_in(policy_key, t))
            state = task.step(state, action)
            row = {k: state.env.metrics[k] * alive for k in terms}
            row.update({"return": state.reward * alive, "length": alive,
                        "mean_abs_action": jnp.mean(jnp.abs(action)) * alive,
                        "height": state.env.pipeline_state.x.pos[0, 2]})
            return (state, carry, alive * (1.0 - state.done)), row

        _, rows = jax.lax.scan(one_step, (state, policy.initial_carry(params), jnp.float32(1.0)),
                               jnp.arange(length))
        height = rows.pop("height")
        sums = {k: jnp.sum(v) for k, v in rows.items()}
        sums["mean_abs_action"] = sums["mean_abs_action"] / jnp.maximum(sums["length"], 1.0)
        # After the last step alive (the terminating one, where the episode ended early): a height outside a
        # task's healthy range says whether it fell or jumped.
        sums["end_height"] = height[jnp.maximum(sums["length"].astype(jnp.int32) - 1, 0)]
        return sums

    out = jax.jit(jax.vmap(episode))(jax.random.split(key, episodes))
    return {k: np.asarray(v) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=os.path.join(HERE, "configs", "ant_openai_es.toml"))
    parser.add_argument("--state", required=True, help="a train_to_target.py state file of the ours side")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config override the state was trained with, as train_to_target.py's --set "
                             "(e.g. policy=mlp); repeatable")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes' reset and policy keys")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        config = train_to_target.load_config(args.config, {}, train_to_target.parse_settings(args.set))
    except ValueError as error:
        parser.error(str(error))
    if not runner.is_brax_task(config["task"]):
        parser.error(f"--config: task {config['task']!r} is not a brax task (no reward terms to break down)")
    if not os.path.exists(args.state):
        parser.error(f"--state: no file {args.state}")
    task, policy, params, obs_stats, generation = load_centre(config, args.state)
    length = train_to_target.episode_length_of(config, task)
    out = play(task, policy, params, obs_stats, jax.random.PRNGKey(args.seed), args.episodes, length,
               runner.prepare(config).rollout)
    columns = ["length", "return", *sorted(k for k in out if k.startswith("reward_")), "mean_abs_action",
               "end_height"]
    print(f"# {args.state}: centre after generation {generation}, {args.episodes} episodes of up to {length} "
          f"steps, {config['task']} ({config['backend']})")
    print("| episode | " + " | ".join(columns) + " |\n| ---: |" + " ---: |" * len(columns))
    for i in range(args.episodes):
        cells = (f"{out[c][i]:.3f}" if c in ("mean_abs_action", "end_height") else f"{out[c][i]:.1f}" for c in columns)
        print(f"| {i} | " + " | ".join(cells) + " |")
    full = out["length"] >= length
    print(f"\nreturn {out['return'].mean():.1f} ± {out['return'].std():.1f}; {int((~full).sum())} of "
          f"{args.episodes} episodes ended early (lengths {sorted(int(n) for n in out['length'][~full])})")
    if full.any():
        print(f"full-length episodes ({int(full.sum())}): " + ", ".join(
            f"{c} {out[c][full].mean():.1f}" for c in columns[1:-2]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
