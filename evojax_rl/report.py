"""Reports over run directories: a markdown table and PNG learning curves across seeds.

Runs are grouped by (task, backend, solver): each run directory written by ``evojax-rl train --out`` is one
seed, and the runs of a group must be distinct seeds of one configuration (generation counts aside). The
table gives, per group, the final evaluation of the deployed centre across seeds (:mod:`evojax_rl.across_seeds`:
the mean over seeds of each seed's mean return ± the std across seeds, a 95 % bootstrap interval of that mean,
and the per-seed values: the figures the sweep's final line and ``eval`` print), the task's scores at the
last evaluation where it names any (a classification task's train and test accuracy; column present only
then), the median env steps and wall time at which the evaluation first reached ``--threshold`` (columns
present only when a threshold is given), the total env steps and the device. The curves show the
evaluation's mean over seeds with a 95 % percentile-bootstrap interval of that mean (seeded, so the same runs
give the same band; it stays within the seeds' min and max, hence within the task's returns, where mean ±
1.96 sd did not for few seeds; omitted for a single seed) against env steps and against wall time; for a
task whose scores are accuracies (classification) they show the train and test accuracy in per cent instead.
Runs that co-designed a body (``--body``: their ``body.json``) get a "Final bodies" section: each run's scale
factor per field at its last checkpoint.
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np

from evojax_rl import across_seeds, solvers
from evojax_rl.config import is_brax_task, is_classification_task
from evojax_rl.evolve import GenerationMetrics
from evojax_rl.rundir import CONFIG, METRICS, read_metrics, read_record, read_task_genome

# The fields of every metric line; an evaluation's line adds the task's scores (Task.scores) beside them.
PLAIN_FIELDS = set(GenerationMetrics._fields) | {"wall_seconds", "eval_mean", "eval_std"}


def read_run(run_dir: str) -> dict:
    """One run: its config, device and the per-generation lines with cumulative env steps."""
    config_path, metrics_path = os.path.join(run_dir, CONFIG), os.path.join(run_dir, METRICS)
    if not (os.path.exists(config_path) and os.path.exists(metrics_path)):
        seeds = sorted(name for name in os.listdir(run_dir) if name.startswith("seed_")) \
            if os.path.isdir(run_dir) else []
        raise ValueError(f"{run_dir} is not a run directory: it needs {CONFIG} and {METRICS} "
                         "(written by evojax-rl train --out)"
                         + (f"; it holds a sweep's seeds: report {os.path.join(run_dir, 'seed_*')}" if seeds else ""))
    written = read_record(run_dir)
    lines = read_metrics(metrics_path)
    if not lines:
        raise ValueError(f"{run_dir} has no metrics yet")
    steps = np.cumsum([line["env_steps"] for line in lines])
    evaluations = [(int(s), float(line["wall_seconds"]), float(line["eval_mean"]))
                   for s, line in zip(steps, lines) if "eval_mean" in line]
    evaluated = [line for line in lines if "eval_mean" in line]
    last = evaluated[-1] if evaluated else {}
    scores = {key: float(value) for key, value in last.items() if key not in PLAIN_FIELDS}
    score_curves = {name: [float(line[name]) for line in evaluated] for name in scores
                    if all(name in line for line in evaluated)}
    return {"dir": run_dir, "config": written["config"], "device": written.get("device", "?"),
            "evaluations": evaluations, "env_steps": int(steps[-1]), "scores": scores,
            "score_curves": score_curves}


def curves(members: list[dict]) -> tuple[str, dict[str, np.ndarray]]:
    """What a group's learning-curve panels plot: ``(y label, {line label: values [seeds, evaluations]})``.

    A task whose scores (Task.scores) are accuracies, as a classification task's train and test accuracy,
    gets those in per cent, one line each (its evaluation return is one of them again); any other task the
    deployed centre's evaluation return. Evaluations are cut to the shortest run of the group."""
    length = min(len(run["evaluations"]) for run in members)
    names = [name for name in members[0]["score_curves"] if name.endswith("accuracy")
             and all(len(run["score_curves"].get(name, ())) >= length for run in members)]
    if names and length:
        return "accuracy of the deployed centre [%]", {
            name.replace("_", " "): 100 * np.array([run["score_curves"][name][:length] for run in members])
            for name in names}
    return "evaluation return (deployed centre)", {
        "": np.array([[e[2] for e in run["evaluations"][:length]] for run in members])}


def _return_is(members: list[dict], lines: dict[str, np.ndarray]) -> str:
    """The accuracy line that equals the evaluation return in every run (e.g. "test accuracy"), else ""."""
    length = next(iter(lines.values())).shape[1]
    returns = np.array([[e[2] for e in run["evaluations"][:length]] for run in members])
    return next((name for name, values in lines.items() if np.allclose(values, 100 * returns, atol=1e-6)), "")


def _scores_cell(members: list[dict]) -> str:
    """``"train accuracy 95.1 ± 0.3 %, test accuracy 87.0 ± 0.6 %"``: the task's scores at the last evaluation
    (Task.scores), mean ± std over the seeds; accuracies in per cent."""
    names = [name for name in members[0]["scores"] if all(name in run["scores"] for run in members)]
    cells = []
    for name in names:
        figure = across_seeds.summarize([run["scores"][name] for run in members])
        if name.endswith("accuracy"):
            cells.append(f"{name.replace('_', ' ')} {100 * figure.mean:.1f} ± {100 * figure.std:.1f} %")
        else:
            cells.append(f"{name.replace('_', ' ')} {figure.mean:.4g} ± {figure.std:.2g}")
    return ", ".join(cells) or "—"


def _group_key(run: dict) -> tuple[str, str, str]:
    config = run["config"]
    backend = config["backend"] if is_brax_task(config["task"]) else "jax"   # the others are pure JAX
    return config["task"], backend, config["solver"]


def _check_group(key: tuple, members: list[dict]) -> None:
    """The runs of one row must be distinct seeds of one configuration: a directory given twice, a seed
    repeated or settings that differ (other than the seed and the generation count) make the row's mean ± std
    over seeds meaningless, so they are refused, naming the runs."""
    task, backend, solver = key
    where = f"the runs of {task} ({backend}), {solver}"
    paths = [os.path.realpath(run["dir"]) for run in members]
    for path in set(paths):
        if paths.count(path) > 1:
            raise ValueError(f"{where}: {path} is given {paths.count(path)} times; give each run directory once")
    seeds = [run["config"].get("seed") for run in members]
    for seed in set(seeds):
        if seeds.count(seed) > 1:
            dirs = ", ".join(run["dir"] for run in members if run["config"].get("seed") == seed)
            raise ValueError(f"{where}: seed {seed} appears in more than one run ({dirs}); a row averages distinct "
                             "seeds of one configuration")
    settings = lambda run: {k: v for k, v in run["config"].items() if k not in ("seed", "seeds", "generations",  # noqa: E731
                                                                                  "seeds_per_call")}
    first = settings(members[0])
    for run in members[1:]:
        differ = sorted(k for k in set(first) | set(settings(run)) if first.get(k) != settings(run).get(k))
        if differ:
            raise ValueError(f"{where}: {members[0]['dir']} and {run['dir']} differ in {', '.join(differ)}; a row "
                             "averages seeds of one configuration (report them separately)")


def champion(run_dir: str):
    """``(genome, num_outputs, generation)`` of a NEAT run's champion (the centre of its last checkpoint; of its
    own seed for a sweep's ``seed_<k>/``). Raises ValueError or CheckpointError naming what is missing."""
    from evojax_rl import runner, rundir, trained

    record = read_record(run_dir)
    sweep = rundir.sweep_of(run_dir, record)
    loaded = trained.load(sweep, seed=record["config"].get("seed")) if sweep else trained.load(run_dir)
    task = loaded.task()
    if is_classification_task(loaded.config.task):
        # The network classifies one example of the minibatch: one output (a logit) per class.
        return loaded.params, task.action_size // loaded.config.batch_size, loaded.generation
    return loaded.params, runner.head_for(task).units(task.action_size), loaded.generation


def _networks(key: tuple, members: list[dict], out_dir: str, plots: bool) -> list[str]:
    """Per NEAT run of a row: its champion's size in words and, with ``plots``, its network as a PNG. A WANN
    champion's words and drawing also name every node's activation (its weights are one shared value)."""
    from evojax_rl import neat_draw
    from evojax_rl.checkpoint import CheckpointError

    task, backend, solver = key
    lines = []
    for run in sorted(members, key=lambda run: run["config"].get("seed", 0)):
        seed = run["config"].get("seed")
        where = f"{task} ({backend}), {solver}, seed {seed}"
        try:
            genome, num_outputs, generation = champion(run["dir"])
        except (ValueError, CheckpointError) as error:
            lines.append(f"{where}: no network drawn ({error})")
            continue
        words = f"{where}: champion after generation {generation}, {neat_draw.describe(genome, num_outputs)}"
        weight_agnostic = solver == "wann"
        if weight_agnostic:
            words += f"; activations: {neat_draw.describe_activations(genome, num_outputs)}"
        if not plots:
            lines.append(f"{words} (its drawing needs matplotlib: pip install matplotlib)")
            continue
        name = f"{task}_{backend}_{solver}_network_seed{seed}.png".replace("/", "_").replace(":", "_")
        neat_draw.draw(genome, os.path.join(out_dir, name), num_outputs=num_outputs, title=words,
                       activations=weight_agnostic)
        lines.append(f"{words}\n\n![{where}: champion network]({name})")
    return lines


def _bodies(groups: dict) -> list[str]:
    """One line per run whose task evolved a body (its ``body.json``): the final scale factor of each field."""
    lines = []
    for (task, backend, solver), members in sorted(groups.items()):
        for run in sorted(members, key=lambda run: run["config"].get("seed", 0)):
            record = read_task_genome(run["dir"], "body")
            if record is None:
                continue
            scales = ", ".join(f"{name} {value:.3g}" for name, value in record["body"].items())
            lines.append(f"- {task} ({backend}), {solver}, seed {run['config'].get('seed', 0)}, generation "
                         f"{record['generation']}: {scales}")
    return lines


def matplotlib_available() -> bool:
    """Whether the PNG curves can be drawn (matplotlib is the ``report`` extra, not a core dependency)."""
    import importlib.util
    return importlib.util.find_spec("matplotlib") is not None


def write_report(run_dirs: list[str], out_dir: str, *, threshold: float | None = None,
                 plots: bool = True) -> str:
    """Writes ``report.md`` and, with ``plots`` (default True; needs matplotlib), one PNG per group into
    ``out_dir``; returns the markdown text. ``plots=False`` writes the table alone."""
    if plots:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import EngFormatter

    runs = [read_run(d) for d in run_dirs]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for run in runs:
        groups[_group_key(run)].append(run)
    os.makedirs(out_dir, exist_ok=True)
    images = []
    # The threshold columns only where a threshold was given ("median env steps to None" reads as a bug).
    reach = threshold is not None
    reach_header = f"median env steps to {threshold} | median wall s to {threshold} | " if reach else ""
    # The scores column only where a run's task reports scores (a classification task's accuracies).
    scored = any(run["scores"] for run in runs)
    rows = ["| task | backend | solver | seeds | final evaluation (mean ± std across seeds; per seed) | "
            + ("final scores (mean ± std over seeds) | " if scored else "")
            + f"{reach_header}total env steps | device |",
            "| --- | --- | --- | ---: | ---: | " + ("--- | " if scored else "") + ("---: | ---: | " if reach else "")
            + "---: | --- |"]
    for key, members in groups.items():
        _check_group(key, members)
    for (task, backend, solver), members in sorted(groups.items()):
        members = sorted(members, key=lambda run: run["config"].get("seed", 0))
        final = across_seeds.summarize([run["evaluations"][-1][2] for run in members],
                                       [run["config"].get("seed", 0) for run in members])
        reach_steps, reach_seconds = [], []
        if threshold is not None:
            for run in members:
                hit = next(((s, t) for s, t, value in run["evaluations"] if value >= threshold), None)
                if hit:
                    reach_steps.append(hit[0])
                    reach_seconds.append(hit[1])
        reached = f"{int(np.median(reach_steps)):,} ({len(reach_steps)}/{len(members)})" if reach_steps else "—"
        seconds = f"{np.median(reach_seconds):.0f}" if reach_seconds else "—"
        reach_cells = f"{reached} | {seconds} | " if reach else ""
        score_cell = f"{_scores_cell(members)} | " if scored else ""
        final_cell = across_seeds.describe(final, interval=True)
        rows.append(f"| {task} | {backend} | {solver} | {len(members)} | {final_cell} | "
                    f"{score_cell}{reach_cells}{sum(r['env_steps'] for r in members):,} | {members[0]['device']} |")
        if not plots:
            continue
        figure, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
        lengths = min(len(run["evaluations"]) for run in members)
        ylabel, lines = curves(members)
        accuracy = None if "" in lines else _return_is(members, lines)
        for axis, column, label in ((axes[0], 0, "env steps"), (axes[1], 1, "wall time [s]")):
            x = np.mean([[e[column] for e in run["evaluations"][:lengths]] for run in members], axis=0)
            for name, values in lines.items():
                prefix = f"{name}, " if name else ""
                drawn, = axis.plot(x, values.mean(axis=0), marker="o",
                                   label=f"{prefix}mean of {len(members)} seed(s)")
                if len(members) > 1:
                    low, high = across_seeds.bootstrap_interval(values)
                    axis.fill_between(x, low, high, alpha=0.25, color=drawn.get_color(),
                                      label=f"{prefix}95 % bootstrap interval of the mean")
            if threshold is not None and accuracy != "":
                # On the accuracy panels the threshold (a return) is drawn only where the return is one of them.
                axis.axhline(threshold if accuracy is None else 100 * threshold, color="grey", linestyle="--",
                             linewidth=1, label=f"threshold {threshold}")
            axis.set_xlabel(label)
            if column == 0:   # 1.2M rather than 1200000: long tick labels run into each other
                axis.xaxis.set_major_formatter(EngFormatter(sep=""))
            axis.set_ylabel(ylabel)
            axis.grid(alpha=0.3)
            axis.legend(loc="lower right")
        figure.suptitle(f"{task} ({backend}) — {solver}")
        name = f"{task}_{backend}_{solver}.png".replace("/", "_").replace(":", "_")
        figure.savefig(os.path.join(out_dir, name), dpi=110)
        plt.close(figure)
        images.append(f"![{task} ({backend}), {solver}]({name})")
    networks = [line for key, members in sorted(groups.items()) if key[2] in solvers.SIZED
                for line in _networks(key, members, out_dir, plots)]
    learnt = _bodies(groups)
    text = ("# evojax_rl report\n\n" + "\n".join(rows) + "\n\n" + "\n\n".join(images) + "\n"
            + ("\n## Champion networks\n\n" + "\n\n".join(networks) + "\n" if networks else "")
            + ("\n## Final bodies\n\nScale factors of the default body's fields, deployed centre at the last "
               "checkpoint (morphology co-design, evojax_rl.tasks.bodies):\n\n" + "\n".join(learnt) + "\n"
               if learnt else ""))
    with open(os.path.join(out_dir, "report.md"), "w") as file:
        file.write(text)
    return text
