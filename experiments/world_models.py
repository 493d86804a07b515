"""World Models' tables (issue #29): CarRacing V vs V + M, DoomTakeCover inside the dream, Skiing's heads.

    PYTHONPATH=. python experiments/world_models.py carracing [--budget smoke|device|paper] [--out runs/wm]
    PYTHONPATH=. python experiments/world_models.py doom ...      # needs the worldmodels extra (vizdoom)
    PYTHONPATH=. python experiments/world_models.py skiing ...    # needs the worldmodels extra (ale-py)

Every row is a run directory of :mod:`evojax_rl.world_models.pipeline` under ``--out`` (collect -> V -> M -> C
-> real evaluation; each stage resumes where its outputs exist, so an interrupted table continues). The rows of
one table share the collected rollouts, V and M (the first row's files are hard-linked into the others'), so
they differ only in C, as in the sources' comparisons.

- ``carracing`` (Ha & Schmidhuber 2018, arXiv:1803.10122, section 3): C evolved in the real
  CarRacing-v3 with CMA-ES through V only (C reads z: 99 parameters) and through V and M (C reads [z, h]: the
  paper's 867). Source: 632 +- 251 (V only) and 906 +- 21 (V + M) over 100 trials; 10,000 random rollouts,
  CMA-ES with pop 64 x 16 rollouts per candidate.
- ``doom`` (section 4): C evolved inside M's dream of DoomTakeCover (M predicts death) at
  tau in {0.10, 0.50, 1.00, 1.15, 1.30}, then scored in the real game: virtual (the dream's) and actual scores.
- ``skiing`` (the World Models thesis on Atari Skiing): C's heads softmax, argmax and single-value output, each
  reading [z, h] and only z, evolved in the real game.

Budgets (``--budget``): ``smoke`` runs every stage in minutes on a 2-core CPU with tiny sizes (a check that the
table runs end to end, not a result); ``cpu`` keeps the sources' model sizes but 200 collected episodes, one epoch
of V, ten of M and C evolved with pop 32 x 4 episodes for 20 generations (about an hour for a table's first
row on a 2-core CPU);
``device`` is sized for the device machine (16 cores for the real
rollouts, one GPU for V, M and the dream); ``paper`` is the sources' data and population sizes (the
generation count is ours: the sources train until their curves flatten). The chosen budget's settings are
printed and stored beside the numbers in ``--out/<table>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

from evojax_rl.world_models import frames, pipeline

TABLES = ("carracing", "doom", "skiing")
BUDGETS = ("smoke", "cpu", "device", "paper")
ENV = {"carracing": "CarRacing-v3", "doom": "VizdoomTakeCover-v1", "skiing": "ALE/Skiing-v5"}
TEMPERATURES = (0.10, 0.50, 1.00, 1.15, 1.30)
SKIING_HEADS = ("softmax", "argmax", "svo")

# The sources' numbers as issue #29 quotes them (mean +- std over 100 trials where given).
SOURCE = {
    "carracing": {"V only": "632 ± 251", "V + M": "906 ± 21"},
    "doom": {0.10: ("2086 ± 140", "193 ± 58"), 0.50: ("2060 ± 277", "196 ± 50"), 1.00: ("1145 ± 690", "868 ± 511"),
             1.15: ("not in the issue", "1092 ± 556"), 1.30: ("not in the issue", "753 ± 139")},
    "skiing": {("softmax", True): "276.2", ("softmax", False): "94.00", ("argmax", True): "399.25",
               ("argmax", False): "5.75", ("svo", True): "356.75", ("svo", False): "-280.50"},
}

# The model sizes of the sources (V's latent, M's LSTM), per table. Doom's C is the authors' (doomrnn/config.py
# of hardmaru/WorldModelsExperiments): [z, h, c] -> one tanh output, no bias, 1,088 parameters; left below -1/3,
# none between, right above 1/3 (ViZDoom's wrapper numbers its actions none, right, left: svo_order [2, 0, 1]).
MODEL = {"carracing": dict(latent_size=32, hidden_size=256),
         "doom": dict(latent_size=64, hidden_size=512, predict_done=True, train_in="dream", head="svo",
                     use_cell=True, controller_bias=False, svo_order=[2, 0, 1]),
         "skiing": dict(latent_size=32, hidden_size=256)}

BUDGET = {
    "smoke": dict(collect_episodes=4, episodes_per_shard=4, episode_length=50, vae_width=0.25, vae_epochs=1,
                  vae_batch_size=32, vae_learning_rate=1e-3, mdnrnn_epochs=5, mdnrnn_batch_size=4, pop_size=8,
                  generations=2, episodes_per_candidate=1, eval_episodes=4, workers=1, sigma=0.5),
    "cpu": dict(collect_episodes=200, episodes_per_shard=50, vae_epochs=1, mdnrnn_epochs=10, mdnrnn_batch_size=16,
                pop_size=32, generations=20, episodes_per_candidate=4, eval_episodes=100, workers=2),
    "device": dict(collect_episodes=1000, episodes_per_shard=50, vae_epochs=5, mdnrnn_epochs=20, pop_size=64,
                   generations=50, episodes_per_candidate=16, eval_episodes=100),
    "paper": dict(collect_episodes=10000, episodes_per_shard=100, vae_epochs=10, mdnrnn_epochs=20, pop_size=64,
                  generations=300, episodes_per_candidate=16, eval_episodes=100),
}
# DoomTakeCover's episodes last up to 2100 steps (the paper's cap); CarRacing's and Skiing's are the ids' own.
DOOM_LENGTH = 2100


def rows(table: str) -> list[tuple[str, dict]]:
    """``(label, config overrides)`` of each row of ``table``."""
    if table == "carracing":
        return [("V only", dict(use_hidden=False)), ("V + M", dict(use_hidden=True))]
    if table == "doom":
        return [(f"tau {tau:.2f}", dict(temperature=tau)) for tau in TEMPERATURES]
    return [(f"{head}, {'z and h' if hidden else 'only z'}", dict(head=head, use_hidden=hidden))
            for head in SKIING_HEADS for hidden in (True, False)]


def config_for(table: str, budget: str, overrides: dict) -> pipeline.WorldModelsConfig:
    values = {"env": ENV[table], **MODEL[table], **BUDGET[budget], **overrides}
    if table == "doom" and budget != "smoke":
        values.setdefault("episode_length", DOOM_LENGTH)
    return pipeline.WorldModelsConfig.from_dict(values)


SHARED = ("rollouts", "vae.msgpack", "vae.json", "latents.npz", "mdnrnn.msgpack", "mdnrnn.json")


def share(source: str, target: str) -> None:
    """Hard-links the first row's rollouts, V and M into another row's run directory (nothing is copied)."""
    os.makedirs(target, exist_ok=True)
    for name in SHARED:
        origin, copy = os.path.join(source, name), os.path.join(target, name)
        if not os.path.exists(origin) or os.path.exists(copy):
            continue
        if os.path.isdir(origin):
            os.makedirs(copy, exist_ok=True)
            for shard in os.listdir(origin):
                if not os.path.exists(os.path.join(copy, shard)):
                    os.link(os.path.join(origin, shard), os.path.join(copy, shard))
        else:
            os.link(origin, copy)


def require(table: str) -> None:
    """Stops with the extra to install where the table's environment is missing."""
    package = frames.package_for(ENV[table])
    if table == "carracing":
        try:
            import Box2D  # noqa: F401
        except ImportError:
            raise SystemExit(f"world_models.py carracing: CarRacing-v3 needs Box2D: {frames.EXTRA}") from None
    elif package is not None:
        try:
            __import__(package)
        except ImportError:
            raise SystemExit(f"world_models.py {table}: {ENV[table]} needs the {package.split('.')[0]} package: "
                             f"{frames.EXTRA}") from None


def run_table(table: str, budget: str, out: str, log=print, only: list[str] | None = None) -> dict:
    """Runs the rows of ``table`` (those labelled in ``only``, when given) and writes ``out/<table>.json``."""
    selected = rows(table)
    if only:
        labels = [label for label, _ in selected]
        unknown = [label for label in only if label not in labels]
        if unknown:
            raise SystemExit(f"world_models.py {table}: --rows {unknown} are not rows of the table; its rows are "
                             f"{labels}")
        selected = [(label, overrides) for label, overrides in selected if label in only]
    require(table)
    results = []
    first = None
    for label, overrides in selected:
        config = config_for(table, budget, overrides)
        run_dir = os.path.join(out, table, label.replace(" ", "_").replace(",", "").replace("+", "plus"))
        if first is not None:
            share(first, run_dir)
        began = time.perf_counter()
        pipeline.run(run_dir, config, log=lambda line, label=label: log(f"[{table} {label}] {line}"))
        first = first or run_dir
        real = json.load(open(os.path.join(run_dir, "eval.json")))
        evolved = json.load(open(os.path.join(run_dir, "evolve.json")))
        results.append({"row": label, "run_dir": run_dir, "actual": [real["mean"], real["std"]],
                        "virtual": ([evolved["evaluations"][-1]["mean"], evolved["evaluations"][-1]["std"]]
                                    if config.train_in == "dream" else None),
                        "episodes": real["episodes"], "seconds": time.perf_counter() - began,
                        "config": {key: value for key, value in dataclasses.asdict(config).items()}})
    record = {"table": table, "budget": budget, "settings": BUDGET[budget], "rows": results}
    with open(os.path.join(out, f"{table}.json"), "w") as file:
        json.dump(record, file, indent=1)
    report(record, out)
    return record


PICTURES = (("vae_reconstructions.png", "V: frames (top) and their reconstructions"),
            ("dream.gif", "C inside the dream, decoded by V"),
            ("real.gif", "C in the real game, each frame beside V's reconstruction"))


def report(record: dict, out: str) -> str:
    """Writes ``out/<table>.md``: the table beside the source's and, per row, its pictures (V's reconstructions,
    the dreamed and the real episode as GIFs) linked from the row's run directory; returns the text."""
    table = record["table"]
    lines = [f"# {table}: {ENV[table]}, budget {record.get('budget', '?')}", "", markdown(record), ""]
    for row in record["rows"]:
        lines += [f"## {row['row']}", ""]
        for name, caption in PICTURES:
            path = os.path.join(row["run_dir"], name)
            if os.path.exists(path):
                lines.append(f"![{caption}]({os.path.relpath(path, out)})")
        lines.append("")
    text = "\n".join(lines)
    with open(os.path.join(out, f"{table}.md"), "w") as file:
        file.write(text)
    return text


def markdown(record: dict) -> str:
    table, source = record["table"], SOURCE[record["table"]]
    if table == "doom":
        lines = ["| tau | virtual | actual | source virtual | source actual |", "| --- | --- | --- | --- | --- |"]
        for row in record["rows"]:
            tau = row["config"]["temperature"]
            virtual = row["virtual"]
            lines.append(f"| {tau:.2f} | {virtual[0]:.1f} ± {virtual[1]:.1f} | {row['actual'][0]:.1f} ± "
                         f"{row['actual'][1]:.1f} | {source[tau][0]} | {source[tau][1]} |")
    else:
        lines = [f"| {table} row | ours ({record['rows'][0]['episodes']} episodes) | source (100 trials) |",
                 "| --- | --- | --- |"]
        for row in record["rows"]:
            key = row["row"] if table == "carracing" else (row["config"]["head"], row["config"]["use_hidden"])
            lines.append(f"| {row['row']} | {row['actual'][0]:.1f} ± {row['actual'][1]:.1f} | {source[key]} |")
    return "\n".join(lines)


SOURCE_RANDOM = {"doom": "210 ± 108", "skiing": "-99.75 (the thesis' modified rewards)", "carracing": "not given"}


def random_policy(table: str, episodes: int) -> dict:
    """A uniform random policy on the table's real game, each episode to its own end (seeds 0, 1, ...): the
    sources' random-policy row, and a check that the game is the sources' (its score scale)."""
    import gymnasium
    import numpy as np

    require(table)
    env_id = ENV[table]
    if frames.package_for(env_id) is not None:
        frames._import_for(env_id)
    env = gymnasium.make(env_id)
    env.action_space.seed(0)
    returns, lengths = [], []
    for episode in range(episodes):
        env.reset(seed=episode)
        total, steps, over = 0.0, 0, False
        while not over:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total, steps, over = total + float(reward), steps + 1, terminated or truncated
        returns.append(total)
        lengths.append(steps)
    env.close()
    return {"table": table, "env": env_id, "episodes": episodes, "mean": float(np.mean(returns)),
            "std": float(np.std(returns)), "mean_length": float(np.mean(lengths)),
            "std_length": float(np.std(lengths)), "source": SOURCE_RANDOM[table]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("table", choices=(*TABLES, "all"), help="which table (all: every one whose environment "
                                                                 "is installed)")
    parser.add_argument("--budget", choices=BUDGETS, default="smoke", help="sizes of data, V, M and C (default: "
                                                                           "smoke)")
    parser.add_argument("--out", default="runs/world_models", help="where the run directories and JSON go")
    parser.add_argument("--rows", nargs="+", metavar="LABEL",
                        help="run only these rows of one table, e.g. --rows 'tau 1.15' (default: every row)")
    parser.add_argument("--random-policy", type=int, metavar="EPISODES",
                        help="instead of the table: a uniform random policy's score on its game over EPISODES "
                             "episodes (the sources' random-policy row)")
    args = parser.parse_args(argv)
    if args.rows and args.table == "all":
        parser.error("--rows needs one table, not all")
    if args.random_policy is not None:
        if args.random_policy < 1:
            parser.error(f"--random-policy must be >= 1 episode, got {args.random_policy}")
        for table in TABLES if args.table == "all" else (args.table,):
            print(json.dumps(random_policy(table, args.random_policy)), flush=True)
        return 0
    tables = TABLES if args.table == "all" else (args.table,)
    print(f"budget {args.budget}: {BUDGET[args.budget]}", flush=True)
    for table in tables:
        if args.table == "all":
            try:
                require(table)
            except SystemExit as skipped:
                print(f"skipping {table}: {skipped}", flush=True)
                continue
        record = run_table(table, args.budget, args.out, log=lambda line: print(line, flush=True), only=args.rows)
        print(markdown(record), flush=True)
        print(f"report: {os.path.join(args.out, table + '.md')}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
