"""The one typed configuration of a training run: its keys, defaults, help texts and checks, in one place.

A :class:`RunConfig` is a frozen dataclass; its ``rollout`` is a :class:`~evojax_rl.rollout.RolloutConfig`.
Everything else derives from the fields declared here and there:

- config files (TOML, or YAML with pyyaml) and ``config.json`` use the flat key form of :meth:`RunConfig.to_dict`
  (the rollout's keys beside the run's: ``episode_length = 200``, not a table), read back by :func:`resolve`;
- the ``evojax-rl train`` flags (:func:`flags`: ``--pop-size``, ``--no-normalize-obs``, ...) and ``--set
  KEY=VALUE`` (:func:`parse_settings`);
- the flags a resumed run refuses (every key's flag: its settings come from its config.json);
- a checkpoint's fingerprint (:func:`identity`: the keys that decide a run's numbers, where they differ from
  their defaults, so that a key added later, at its default, leaves every existing fingerprint as it was);
- the call into :func:`evojax_rl.evolve` (``rollout=config.rollout``).

Task families (:data:`TASK_FAMILIES`): a family of task names (``classification:*``, ``function:*``,
``gymnasium:*``, ``gymnax:*``, ``MODULE:CALLABLE``) declares its defaults for keys left unset (a
classification task runs with common random numbers, without observation normalisation, evaluated on one
full pass of its test split), the keys that apply to it alone (refused for other tasks, naming the task),
the keys it refuses and the policies it takes. :func:`resolve` applies them; a key set explicitly wins. A
new family is one :class:`TaskFamily` entry.

A new key is one :func:`~evojax_rl.checks.setting` line in :class:`RunConfig` (or in ``RolloutConfig``, for
how episodes run), plus its use. A key left unset is not passed to the solver's factory where its default
is the factory's own (``sigma``).
"""

from __future__ import annotations

import dataclasses
import os
import typing
from typing import Any, Callable, Mapping

from evojax_rl import checks, solvers, tasks
from evojax_rl.policies._common import ACTIVATIONS as _activations
from evojax_rl.rollout import FIELDS as ROLLOUT_KEYS
from evojax_rl.rollout import RolloutConfig, check_combination
from evojax_rl.suggest import closest_hint

# The policies a config can name (constant, whose parameters are the action, only for benchmark functions, where
# it is the default; conv, the source's conv net, only for classification tasks; neat, a NEAT genome's network,
# only with solver neat, where it is the default; wann likewise with solver wann; from_flax needs Python). Which
# task takes which:
# TaskFamily.policies.
POLICIES = ("mlp", "linear", "gru", "lstm", "constant", "conv", "neat", "wann")
# Solvers that evolve the network itself, with the one policy that runs their genomes (the default with them).
TOPOLOGY_POLICIES = {"neat": "neat", "wann": "wann"}
ACTIVATIONS = tuple(_activations)
MINIBATCH_FITNESS = ("log_likelihood", "accuracy")   # tasks.classification's rewards


def _task(value, name):
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name} must be a task name (evojax-rl list names them), got {value!r}")
    return value


def _backend(value, name):
    if value not in tasks.BACKENDS:   # checked for every task: a typo must not pass silently
        raise ValueError(f"{name} must be one of {tasks.BACKENDS}, got {value!r}"
                         + closest_hint(str(value), tasks.BACKENDS))
    return value


def _solver(value, name):
    if value not in solvers.ALL_NAMES:
        raise ValueError(f"unknown solver {value!r}: choose from {', '.join(solvers.ALL_NAMES)}"
                         + closest_hint(str(value), solvers.ALL_NAMES))
    return value


def _policy(value, name):
    if value not in POLICIES:
        raise ValueError(f"unknown policy {value!r}: choose from {', '.join(POLICIES)}"
                         + closest_hint(str(value), POLICIES))
    return value


def _seeds(value, name):
    if value is None:
        return None
    valid = isinstance(value, (list, tuple)) and len(value) > 0 and all(
        isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in value) and len(set(value)) == len(value)
    if not valid:
        raise ValueError(f"{name} must be a non-empty list of distinct ints >= 0, got {value!r}")
    return tuple(value)


def _neat_config(value, name):
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name} must be the path of a neat-python config file (INI), got {value!r}")
    return value


def _directory(value, name):
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name} must name a directory (of IDX files, for classification:mnist), got {value!r}")
    return os.path.abspath(os.path.expanduser(value))   # a resume from another working directory finds it


def _body(value, name):
    from evojax_rl.tasks.bodies import PRESET_NAMES
    if value is None:
        return None
    if value not in PRESET_NAMES:
        raise ValueError(f"{name} must be a body preset, one of {', '.join(PRESET_NAMES)}, got {value!r}"
                         + closest_hint(str(value), PRESET_NAMES))
    return value


# The config keys whose value is a table, set one entry at a time with --set KEY.NAME=VALUE.
TABLE_KEYS = ("solver_options", "env_options")


def _env_table(value, name):
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a table of the environment's keyword arguments (gymnasium.make's), got "
                         f"{value!r}")
    return dict(value)


def _table(value, name):
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a table of the solver's keyword arguments, got {value!r}")
    return dict(value)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """A training run: task, policy, solver, rollout, generations, evaluation and seeds.

    Build one with :func:`resolve` (from a mapping of flat keys, checked with messages naming each key) or
    directly (``RunConfig(task="cartpole", rollout=RolloutConfig(episodes_per_candidate=4))``); both check
    every field. :meth:`to_dict` gives the flat key form of config files and ``config.json``.
    """

    task: str = checks.setting(
        "inverted_pendulum", "task name: classic control, a brax environment, function:<name>, "
        "classification:<dataset>, gymnasium:<id> (any Gymnasium id), gymnax:<id> (any gymnax id) or "
        "MODULE:CALLABLE (a callable returning a Task); `evojax-rl list` lists them", _task)
    backend: str = checks.setting(
        "mjx", "brax backend: mjx, spring, positional, generalized (ignored by non-brax tasks)", _backend)
    num_envs: int | None = checks.setting(
        None, "gymnasium:* tasks: environments stepped together, a multiple of workers (default: 8 per worker)",
        lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="8 per worker"), identity=False)
    workers: int | None = checks.setting(
        None, "gymnasium:* tasks: worker processes stepping the environments, 1 for none (default: the usable "
        "cores); results do not depend on it or on num_envs",
        lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="the usable cores"), identity=False)
    env_options: dict = checks.setting(
        {}, "gymnasium:* tasks: keyword arguments of gymnasium.make, e.g. {continuous = true} for "
        "LunarLander-v3's continuous actions (--set env_options.NAME=VALUE)", _env_table, flag="")
    solver: str = checks.setting("snes", f"one of {', '.join(solvers.ALL_NAMES)}", _solver)
    pop_size: int = checks.setting(32, "population size", lambda v, n: checks.integer(v, n, minimum=2))
    sigma: float | None = checks.setting(
        None, "initial noise scale (default: the solver's own, e.g. 0.1 for openai_es, 1.0 for snes and cma_es)",
        lambda v, n: checks.number(v, n, low=0.0, include_low=False, optional=True, absent="the solver's own"))
    policy: str = checks.setting(
        "mlp", "mlp, linear (zero start, as ARS; no hidden layers), gru or lstm (one layer of hidden[0] units), "
        "constant (the parameters are the action: function:* tasks, where it is the default), conv (the source's "
        "conv net: classification:* tasks), neat (a NEAT genome's network: solver neat, where it is the "
        "default) or wann (a weight agnostic network: solver wann, where it is the default)", _policy)
    hidden: tuple[int, ...] = checks.setting(
        (16,), "hidden layer sizes of the MLP (comma-separated on the command line; classification:* tasks: 32)",
        checks.int_list)
    activation: str = checks.setting(
        "tanh", f"hidden nonlinearity of the MLP and the conv net: {', '.join(ACTIVATIONS)} (classification:* "
        "tasks: relu)", lambda v, n: checks.choice(v, n, ACTIVATIONS))
    output_init_scale: float = checks.setting(
        1.0, "factor on the MLP output layer's initial weights; 0 starts at the zero policy, as ARS",
        lambda v, n: checks.number(v, n, low=0.0))
    generations: int = checks.setting(
        20, "generations; with --resume, the new total: extends the run, finished or not",
        lambda v, n: checks.integer(v, n, minimum=1), identity=False)
    eval_every: int = checks.setting(
        5, "evaluate the deployed centre (and checkpoint) every N generations",
        lambda v, n: checks.integer(v, n, minimum=1))
    eval_episodes: int = checks.setting(
        20, "fresh episodes per evaluation", lambda v, n: checks.integer(v, n, minimum=1))
    seed: int = checks.setting(0, "PRNG seed", lambda v, n: checks.integer(v, n, minimum=0))
    seeds: tuple[int, ...] | None = checks.setting(
        None, "a seed sweep, e.g. 0-9 or 0,3,5: the seeds run vmapped in one compiled program; --out gets one "
        "seed_<k>/ run directory per seed and summary.json", _seeds)
    seeds_per_call: int | None = checks.setting(
        None, "seeds vmapped per compiled call of a sweep; the groups run one after the other (default: all seeds "
        "when they fit the device's memory, else the largest group that does)",
        lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="automatic"), identity=False)
    batch_size: int | None = checks.setting(
        None, "classification:* tasks: training examples per minibatch, one minibatch per generation for the whole "
        "population with common_random_numbers (default there: 256)",
        lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="the task's"))
    data_dir: str | None = checks.setting(
        None, "classification:mnist, mnist_10k, fashion_mnist: the directory of the IDX files (gzip or not); "
        "nothing is downloaded", _directory, identity=False)
    minibatch_fitness: str | None = checks.setting(
        None, "classification:* tasks: a candidate's fitness on its minibatch, log_likelihood (the mean "
        "log-probability of the labels; default there) or accuracy",
        lambda v, n: None if v is None else checks.choice(v, n, MINIBATCH_FITNESS))
    solver_options: dict = checks.setting(
        {}, "further keyword arguments of the solver's factory, e.g. {learning_rate = 0.05} for openai_es "
        "(--set solver_options.NAME=VALUE); for neat, max_nodes and max_conns (the genome's rows) and "
        "neat-python's settings by name", _table, flag="")
    neat_config: str | None = checks.setting(
        None, "solver neat: a neat-python config file (INI) whose settings fill solver_options (keys given there "
        "win) and whose pop_size and seed are the run's unless given; read once, when the run starts (its "
        "config.json keeps the settings)", _neat_config, identity=False)
    body: str | None = checks.setting(
        None, "brax hopper, walker2d, ant: a body preset whose scale factors join the genome (morphology "
        "co-design, Ha 2018): legs (each leg geom's length in [0.5, 1.5] of the default's); for "
        "gymnasium:BipedalWalker-v3 and its Hardcore: legs (each leg segment's length and width in [0.25, 1.75] "
        "of the stock walker's); absent: the fixed default body", _body)
    randomize_body: bool = checks.setting(
        False, "with body: draw every episode's body uniformly from the preset's bounds instead of evolving it "
        "(one policy trained across bodies)", checks.boolean)
    smaller_body_bonus: bool = checks.setting(
        False, "with body: scale every reward by 1 + log(default body's limb volume / the candidate's), Ha 2018's "
        "smaller-legs variant (the training's returns are the scaled ones, the evaluations the plain rewards)",
        checks.boolean)
    rollout: RolloutConfig = dataclasses.field(default_factory=RolloutConfig)

    def __post_init__(self):
        checks.check_fields(self)
        if not isinstance(self.rollout, RolloutConfig):
            raise TypeError(f"rollout must be a RolloutConfig, got {self.rollout!r}")

    def to_dict(self) -> dict:
        """The flat key form (JSON values): the run's keys, then the rollout's."""
        flat = {name: _plain(getattr(self, name)) for name in RUN_KEYS}
        flat.update({name: _plain(getattr(self.rollout, name)) for name in ROLLOUT_KEYS})
        return flat

    def replace(self, **changes) -> "RunConfig":
        """A copy with ``changes`` (flat keys, checked as :func:`resolve` checks them)."""
        return resolve({**self.to_dict(), **changes}, files=False)

    @property
    def sweep(self) -> bool:
        """Whether this is a seed sweep (``seeds`` given)."""
        return self.seeds is not None

    @property
    def seed_list(self) -> list[int]:
        """The seeds the run trains: ``seeds``, or ``[seed]``."""
        return list(self.seeds) if self.seeds is not None else [self.seed]


def _plain(value):
    """A JSON value: tuples as lists, tables copied."""
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, dict):
        return dict(value)
    return value


# The main job (the bare `evojax-rl`): the defaults, with SNES's step size tuned for the default task (its own
# default, 1.0, balances the pendulum in fewer seeds within the 20 generations).
MAIN_JOB = {"sigma": 0.5}

RUN_KEYS = tuple(field.name for field in dataclasses.fields(RunConfig) if field.name != "rollout")
KEYS = RUN_KEYS + ROLLOUT_KEYS


# ----------------------------------------------------------------------------------------------------------------
# Task families: what a family of tasks changes in the config. A new family is one entry in TASK_FAMILIES.

@dataclasses.dataclass(frozen=True)
class TaskFamily:
    """How the config treats one family of task names.

    Attributes:
      label: the family in messages, e.g. ``"classification:*"``.
      prefix: task names starting with it belong to the family (``""``: the fallback, every other task).
      keys: keys that apply to this family only: set for another task, they are refused naming that task.
      defaults: the family's values of keys left unset; a key set (in a file, with --set or a flag) wins.
      unless: the defaults hold only where none of these keys is set either (a function task gets the
        constant policy unless the config names or sizes another one).
      refuses: ``{key: reason}``: keys that must stay at their defaults for this family, and why.
      policies: the policies the family's tasks take.
      match: for a family no prefix names (``MODULE:CALLABLE``): whether a task name is the family's; it then
        replaces ``prefix``.
    """

    label: str
    prefix: str
    keys: tuple[str, ...] = ()
    defaults: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    unless: tuple[str, ...] = ()
    refuses: Mapping[str, str] = dataclasses.field(default_factory=dict)
    policies: tuple[str, ...] = ("mlp", "linear", "gru", "lstm", "neat", "wann")
    match: Callable[[str], bool] | None = None

    def owns(self, name: str) -> bool:
        """Whether the task name belongs to this family."""
        return self.match(name) if self.match is not None else name.startswith(self.prefix)

    def unset_defaults(self, given: Mapping[str, Any]) -> dict:
        """The family's defaults of the keys not in ``given`` (none if a key of ``unless`` is given)."""
        if set(self.unless) & set(given):
            return {}
        return {key: value for key, value in self.defaults.items() if key not in given}


TASK_FAMILIES = (
    # A benchmark function's action is the point itself, unbounded: the constant policy, whose parameters are
    # the action, searches it directly (an MLP's tanh head would confine it to [-1, 1]). A config that names
    # a policy or sizes an MLP keeps it.
    TaskFamily("function:*", "function:", defaults={"policy": "constant"}, unless=("hidden", "output_init_scale"),
               policies=("mlp", "linear", "gru", "lstm", "constant")),
    TaskFamily("gymnasium:*", "gymnasium:", keys=("num_envs", "workers", "env_options"),
               refuses={"block_size": "is for JAX rollouts; a gymnasium task runs its episodes num_envs at a time",
                        "rollout_mode": "is for JAX rollouts; a gymnasium task streams its episodes through its "
                                        "num_envs environments itself"}),
    # One minibatch a generation for the whole population (common random numbers: the ranking compares
    # networks, not minibatches); pixels already in [0, 1] (running statistics over batch_size x pixels would
    # cost memory for nothing); an evaluation is a full pass over the test split, the same every time.
    TaskFamily("classification:*", "classification:", keys=("batch_size", "data_dir", "minibatch_fitness"),
               defaults={"common_random_numbers": True, "normalize_obs": False, "eval_episodes": 1,
                         "batch_size": 256, "minibatch_fitness": "log_likelihood", "hidden": [32],
                         "activation": "relu"},
               refuses={"episode_length": "does not apply: a minibatch is one step and an evaluation a full pass "
                                          "over the test split"},
               policies=("mlp", "linear", "conv", "neat", "wann")),
    # gymnax environments (an optional extra) and tasks of your own run in JAX like the classic ones: nothing
    # of the config changes for them; the entries name them in messages and keep them apart from OTHER_TASKS.
    TaskFamily("gymnax:*", "gymnax:"),
    TaskFamily("MODULE:CALLABLE", "", match=tasks.is_user_task),
)
OTHER_TASKS = TaskFamily("other", "")


def task_family(name: str) -> TaskFamily:
    """The :class:`TaskFamily` of a task name (:data:`OTHER_TASKS` for the classic and brax tasks)."""
    return next((family for family in TASK_FAMILIES if family.owns(name)), OTHER_TASKS)


def _fields() -> dict[str, dataclasses.Field]:
    found = {field.name: field for field in dataclasses.fields(RunConfig) if field.name != "rollout"}
    found.update({field.name: field for field in dataclasses.fields(RolloutConfig)})
    return found


FIELDS = _fields()


def default(key: str) -> Any:
    """The default of a flat key."""
    field = FIELDS[key]
    value = field.default_factory() if field.default is dataclasses.MISSING else field.default
    return _plain(value)


DEFAULTS = {key: default(key) for key in KEYS}


class Names:
    """How errors name each key: the key itself, or the flag where the value came from the command line.

    ``flags``: keys whose values came from flags; ``cli``: whether the user is at the command line (advice
    may then offer a flag for a value that came from a file)."""

    def __init__(self, flags=(), cli: bool = False):
        self.flags, self.cli = set(flags), cli

    def __call__(self, key: str) -> str:
        return flag_of(key) if key in self.flags else key


def flag_of(key: str) -> str:
    """``--pop-size`` for ``pop_size``: the command-line flag of a key."""
    spelled = FIELDS[key].metadata.get("flag") if key in FIELDS else None
    return spelled or "--" + key.replace("_", "-")


def resolve(values: Mapping[str, Any] | RunConfig | None = None, *, names: Names | None = None,
            files: bool = True) -> RunConfig:
    """A :class:`RunConfig` from flat keys (a config file's table, ``config.json``'s ``config``, flags).

    Absent keys take their defaults; every key and value is checked, and a ValueError names the key (or, per
    ``names``, the flag) and what is allowed. An unknown key gets a "did you mean" hint. Task-dependent
    defaults come from the task's :class:`TaskFamily` for the keys absent from ``values`` (a ``function:*``
    task without a policy, hidden sizes or output scale gets the constant policy; a ``classification:*`` task
    common random numbers, no observation normalisation, one evaluation episode, ...); solver ``neat`` the
    ``neat`` policy. With ``files`` (default), a ``neat_config`` file is read into ``solver_options`` (and
    ``pop_size``, ``seed``); a recorded config (``config.json``, :func:`from_record`) holds its settings already
    and is resolved without reading it.
    """
    if isinstance(values, RunConfig):
        return values
    values = dict(values or {})
    names = names or Names()
    unknown = sorted(set(values) - set(KEYS))
    if unknown:
        key = unknown[0]
        raise ValueError(f"unknown config key {key!r}: allowed keys are {', '.join(KEYS)}"
                         + closest_hint(key, KEYS, cutoff=0.5))
    if files and values.get("neat_config") is not None:
        values = _read_neat_config(values, names)
    task = _task(values.get("task", DEFAULTS["task"]), names("task"))
    family = task_family(task)
    family_defaults = family.unset_defaults(values)
    merged = {**DEFAULTS, **family_defaults, **values}
    checked = {}
    for key in KEYS:
        check = FIELDS[key].metadata.get("check")
        checked[key] = merged[key] if check is None else check(merged[key], names(key))
    _check_family(checked, family, names)
    _check_topology(checked, values, names)
    _check_policy(checked, values, names, family, {**DEFAULTS, **family.defaults})
    if checked["discount"] != DEFAULTS["discount"] and checked["fitness"] != "discounted":
        raise ValueError(f"{names('discount')} applies to fitness 'discounted' only, got fitness "
                         f"{checked['fitness']!r} with discount {checked['discount']!r}; drop {names('discount')} or "
                         "choose fitness 'discounted'")
    check_combination(checked, names)
    _check_body(checked, names)
    block, batch = checked["block_size"], checked["pop_size"] * checked["episodes_per_candidate"]
    if block is not None and batch % block:
        raise ValueError(f"{names('block_size')} {block} must divide the batch of {batch} episodes (pop_size "
                         f"{checked['pop_size']} x episodes_per_candidate {checked['episodes_per_candidate']})")
    if checked["seeds"] is not None and checked["seed"] != DEFAULTS["seed"]:
        raise ValueError(f"seed {checked['seed']!r} and seeds {list(checked['seeds'])!r} exclude each other: a sweep "
                         "runs the seeds in seeds; drop seed")
    rollout = RolloutConfig(**{key: checked[key] for key in ROLLOUT_KEYS})
    return RunConfig(**{key: checked[key] for key in RUN_KEYS}, rollout=rollout)


def _read_neat_config(values: dict, names: Names) -> dict:
    """``values`` with a neat-python config file's settings under ``solver_options`` (the options given win),
    its sizes as ``solver_options.num_inputs``/``num_outputs`` (the runner checks them against the task), and its
    ``pop_size`` and ``seed`` where the values do not set them. Its ``[NEAT]`` fitness threshold is no stopping
    rule here: a run trains its ``generations``."""
    path = _neat_config(values["neat_config"], names("neat_config"))
    solver = values.get("solver", DEFAULTS["solver"])
    if solver != "neat":
        raise ValueError(f"{names('neat_config')} {path!r} is a neat-python config: it applies to solver 'neat' only, "
                         f"got solver {solver!r}; set solver = 'neat' or drop {names('neat_config')}")
    try:
        loaded = solvers.from_neat_python_config(path)
    except FileNotFoundError as error:
        raise ValueError(f"{names('neat_config')}: {error}") from None
    except ValueError as error:
        raise ValueError(f"{names('neat_config')}: {error}") from None
    options = {key: list(value) if isinstance(value, tuple) else value for key, value in loaded.settings.items()}
    options.update(num_inputs=loaded.num_inputs, num_outputs=loaded.num_outputs)
    given = values.get("solver_options") or {}
    read = {**values, "solver_options": {**options, **(given if isinstance(given, dict) else {})}}
    if not isinstance(given, dict):
        read["solver_options"] = given      # _table names the bad value
    read.setdefault("pop_size", loaded.pop_size)
    if loaded.seed is not None and "seed" not in values and "seeds" not in values:
        read["seed"] = loaded.seed
    return read


def _check_topology(checked: dict, given: Mapping, names: Names) -> None:
    """A solver that evolves the network (neat) runs its own policy: implied when absent, required when given;
    the other solvers' policies do not run its genomes, and ``sigma`` and ``hidden`` mean nothing to it."""
    solver, policy = checked["solver"], checked["policy"]
    own = TOPOLOGY_POLICIES.get(solver)
    if own is None:
        if policy in TOPOLOGY_POLICIES.values():
            needs = next(s for s, p in TOPOLOGY_POLICIES.items() if p == policy)
            raise ValueError(f"{names('policy')} {policy!r} runs the genomes of solver {needs!r}, got "
                             f"{names('solver')} {solver!r}; set solver = {needs!r} or choose {names('policy')} from "
                             f"{', '.join(p for p in POLICIES if p not in TOPOLOGY_POLICIES.values())}")
        return
    if "policy" in given and policy != own:
        raise ValueError(f"{names('solver')} {solver!r} evolves the network itself and runs it as policy {own!r}, got "
                         f"{names('policy')} {policy!r}; drop {names('policy')} or set it to {own!r}")
    checked["policy"] = own
    if checked["sigma"] is not None:
        scales = ("its mutation scales are solver_options.weight_mutate_power and bias_mutate_power"
                  if solver == "neat" else "it trains no weight: every connection has the shared weight")
        raise ValueError(f"{names('sigma')} is not a setting of solver {solver!r} ({scales}), got "
                         f"{names('sigma')} {checked['sigma']!r}; drop {names('sigma')}")
    if "hidden" in given and tuple(given["hidden"] or ()) != ():
        raise ValueError(f"solver {solver!r} grows its hidden nodes: {names('hidden')} does not apply, got "
                         f"{names('hidden')} {list(checked['hidden'])!r}; drop {names('hidden')} (the genome's rows "
                         "are solver_options.max_nodes and max_conns)")
    checked["hidden"] = ()


def _check_body(checked: dict, names: Names) -> None:
    """A body preset names the brax environments it has fields for; solvers that evolve networks keep their own
    genomes (no room for a body beside them); randomize_body needs a body to draw."""
    from evojax_rl.tasks.bodies import PRESETS
    body, task = checked["body"], checked["task"]
    if body is None:
        for key, what in (("randomize_body", "draws bodies from"),
                          ("smaller_body_bonus", "rewards a body smaller than")):
            if checked[key]:
                raise ValueError(f"{names(key)} {what} a body preset: set {names('body')} too (one of "
                                 f"{', '.join(PRESETS)})")
        return
    from evojax_rl.tasks import biped_body
    env = task.split(":", 1)[1] if task.startswith(("brax:", "gymnasium:")) else task
    bipeds = list(biped_body.TASK_NAMES) if body in biped_body.PRESETS else []
    if task in bipeds:
        for key in ("randomize_body", "smaller_body_bonus"):
            if checked[key]:
                raise ValueError(f"{names(key)} is for the brax bodies; {task}'s learnable legs are evolved only: "
                                 f"drop {names(key)}")
    elif not is_brax_task(task) or env not in PRESETS[body]:
        raise ValueError(f"{names('body')} {body!r} is defined for the brax tasks {', '.join(PRESETS[body])}"
                         + (f" and for {', '.join(bipeds)}" if bipeds else "")
                         + f", got task {task!r}; drop {names('body')} or choose one of those tasks")
    if checked["solver"] in TOPOLOGY_POLICIES:
        raise ValueError(f"{names('body')} puts a body beside the policy's parameters, which solver "
                         f"{checked['solver']!r} (its own genomes) cannot evolve; drop {names('body')} or choose "
                         f"another solver")


def _check_family(checked: dict, family: TaskFamily, names: Names) -> None:
    """The keys of other task families left at their defaults, and the keys this family refuses."""
    task = checked["task"]
    for other in TASK_FAMILIES:
        if other is family:
            continue
        for key in other.keys:
            if checked[key] != DEFAULTS[key]:
                raise ValueError(f"{names(key)} applies to {other.label} tasks only, got task {task!r}; drop "
                                 f"{names(key)}")
    for key, reason in family.refuses.items():
        if checked[key] != DEFAULTS[key]:
            raise ValueError(f"{names(key)} {reason} (task {task!r}): drop {names(key)}")


def _check_policy(checked: dict, given: Mapping, names: Names, family: TaskFamily, family_defaults: dict) -> None:
    kind, task = checked["policy"], checked["task"]
    if kind == "constant" and "constant" not in family.policies:
        raise ValueError(f"policy 'constant' ignores the observation (its parameters are the action): it is for "
                         f"function:* tasks, got task {task!r}; choose from {', '.join(family.policies)}")
    if kind not in family.policies:
        # name the families where the policy is theirs alone (gru on a classification task: no owner to name)
        owners = [] if kind in OTHER_TASKS.policies else [f.label for f in TASK_FAMILIES if kind in f.policies]
        raise ValueError(f"policy {kind!r} does not apply to task {task!r}"
                         + (f" (it is for {' and '.join(owners)} tasks)" if owners else "")
                         + f"; choose from {', '.join(family.policies)}")
    if kind != "mlp" and kind != "conv" and checked["activation"] != family_defaults["activation"]:
        raise ValueError(f"{names('activation')} applies to policies 'mlp' and 'conv' only, got policy {kind!r} with "
                         f"activation {checked['activation']!r}; drop {names('activation')}")
    if kind == "conv":
        if tuple(given.get("hidden", ())) != ():
            raise ValueError(f"policy 'conv' is the source's conv net (two 5x5 conv blocks of 8 and 16 channels, each "
                             f"max-pooled 2x2, then one affine layer): it takes no hidden sizes, got hidden "
                             f"{list(checked['hidden'])!r}; drop {names('hidden')}")
        checked["hidden"] = ()
    if kind in ("linear", "constant"):
        if tuple(given.get("hidden", ())) != ():
            if "hidden" in names.flags:
                advice = f"drop {names('hidden')}"
            else:
                advice = "drop hidden or set hidden = []" + (" (or give --hidden '')" if names.cli else "")
            raise ValueError(f"policy {kind!r} has no hidden layers, got hidden {list(checked['hidden'])!r}; {advice}")
        checked["hidden"] = ()
    if kind in ("gru", "lstm") and len(checked["hidden"]) != 1:
        raise ValueError(f"policy {kind!r} takes one recurrent layer: hidden must be one size, e.g. [32], got "
                         f"{list(checked['hidden'])!r}")
    if checked["output_init_scale"] != 1.0 and kind != "mlp":
        raise ValueError(f"{names('output_init_scale')} applies to policy 'mlp' only, got policy {kind!r} with "
                         f"output_init_scale {checked['output_init_scale']!r}; drop {names('output_init_scale')} or "
                         "set it to 1")


# ----------------------------------------------------------------------------------------------------------------
# Identity: what a checkpoint must agree on to be resumed.

IDENTITY_VERSION = 2


def identity(config: RunConfig) -> dict:
    """The keys that decide a run's numbers, where they differ from their defaults (flat JSON values).

    A checkpoint stores the fingerprint of this; a run resumes only under the same identity. Left out: the
    generation total (keys derive from the generation index, so a run can be extended) and memory settings
    (seeds per call); and every key at its default, so that adding a key leaves existing fingerprints alone."""
    flat = config.to_dict()
    kept = {key: value for key, value in flat.items()
            if FIELDS[key].metadata.get("identity", True) and value != DEFAULTS[key]}
    return {"identity_version": IDENTITY_VERSION, "keys": kept}


# The keys and defaults of the flat config before this module (code up to 0890143): runs and train_to_target
# states written then carry fingerprints of their config less these later keys at their defaults. Frozen: a
# migration, never extended.
_LEGACY_DEFAULTS = {
    "task": "inverted_pendulum", "backend": "mjx", "episode_length": None, "solver": "snes", "pop_size": 32,
    "sigma": 0.5, "policy": "mlp", "hidden": [16], "output_init_scale": 1.0, "generations": 20,
    "episodes_per_candidate": 1, "normalize_obs": True, "eval_every": 5, "eval_episodes": 20, "seed": 0,
    "seeds": None, "seeds_per_call": None, "block_size": None, "survival_bonus": 0.0, "fitness": "return",
    "discount": 0.99, "solver_options": {},
}
_LEGACY_LATER_KEYS = ("survival_bonus", "policy", "fitness", "discount", "output_init_scale")


def legacy_record(config: RunConfig) -> dict | None:
    """The flat config as the code before this module resolved it, or None where no such run can exist (a key
    it did not have at a non-default value, or ``sigma`` left to the solver, which it always set to 0.5)."""
    flat = config.to_dict()
    if config.sigma is None or any(flat[key] != DEFAULTS[key] for key in KEYS if key not in _LEGACY_DEFAULTS):
        return None
    record = {key: flat[key] for key in _LEGACY_DEFAULTS}
    if record["normalize_obs"] is None:   # unset: on, unless the solver asks otherwise (no solver did then)
        record["normalize_obs"] = True
    return record


def legacy_identity(config: RunConfig, *, omit=("seeds_per_call", "generations")) -> dict | None:
    """What the code before this module fingerprinted for ``config`` (see :func:`legacy_record`), or None.

    ``omit``: the keys that code left out (the runner's checkpoints: the seeds per call and the generation
    total; experiments/train_to_target.py's states: the generation total only)."""
    record = legacy_record(config)
    if record is None:
        return None
    return {key: value for key, value in record.items()
            if key not in omit
            and not (key in _LEGACY_LATER_KEYS and value == _LEGACY_DEFAULTS[key])}


def identities(config: RunConfig, record: Mapping | None = None) -> list[dict]:
    """Every identity under which a checkpoint of ``config`` may have been written: today's, then the earlier
    code's — computed from ``record`` (the run's config.json ``config`` as written) when it is an earlier
    record, else from ``config``."""
    if record is not None and is_legacy_record(record):
        legacy = {key: value for key, value in record.items()
                  if key not in ("seeds_per_call", "generations")
                  and not (key in _LEGACY_LATER_KEYS and value == _LEGACY_DEFAULTS[key])}
    else:
        legacy = legacy_identity(config)
    return [identity(config)] + ([legacy] if legacy is not None else [])


def is_legacy_record(record: Mapping) -> bool:
    """Whether a config.json ``config`` was written by the code before this module (it lacks every key added
    since: this module's code writes every key)."""
    return set(record) <= set(_LEGACY_DEFAULTS)


def from_record(record: Mapping) -> RunConfig:
    """The :class:`RunConfig` of a run directory's config.json ``config``, migrated where the earlier code meant
    something today's spells otherwise: an ARS run without normalisation and no variant named ran ARS V1 (V1-t
    with top directions), which the default variant (V2) would now refuse."""
    values = dict(record)
    options = dict(values.get("solver_options") or {})
    if (is_legacy_record(values) and values.get("solver") == "ars" and values.get("normalize_obs") is False
            and not {"variant", "step_rule"} & set(options)):
        top = options.get("top_directions")
        pairs = int(values.get("pop_size", 0)) // 2
        options["variant"] = "V1-t" if top is not None and top < pairs else "V1"
        values["solver_options"] = options
    return resolve(values, files=False)


# ----------------------------------------------------------------------------------------------------------------
# The command line: flags and --set, derived from the fields.

def flags() -> list[dict]:
    """One entry per key that has a flag: ``{"key", "flag", "kind", "help", "default"}``; ``kind`` is ``bool``,
    ``int``, ``float``, ``str``, ``"ints"`` (comma-separated) or ``"seeds"`` (``0-9``, ``0,3,5``)."""
    hints = typing.get_type_hints(RunConfig)
    hints.update(typing.get_type_hints(RolloutConfig))
    found = []
    for key in KEYS:
        if FIELDS[key].metadata.get("flag") == "":
            continue
        hint = hints[key]
        args = set(typing.get_args(hint)) - {type(None)}
        base = hint if not args else next(iter(args)) if len(args) == 1 else hint
        if key == "seeds":
            kind = "seeds"
        elif base is bool:
            kind = bool
        elif base in (int, float, str):
            kind = base
        else:
            kind = "ints"
        found.append({"key": key, "flag": flag_of(key), "kind": kind, "help": FIELDS[key].metadata["help"],
                      "default": DEFAULTS[key]})
    return found


def parse_settings(items: list[str]) -> dict:
    """``["sigma=0.02", "solver_options.learning_rate=0.01"]`` -> flat keys (values read as TOML, so
    ``hidden=[32, 32]`` and ``backend="spring"`` work; a bare word is a string). ValueError names the item."""
    import tomllib

    settings: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--set takes KEY=VALUE (e.g. sigma=0.02 or solver_options.learning_rate=0.01), "
                             f"got {item!r}")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        head, _, option = key.partition(".")
        if option:
            if head not in TABLE_KEYS:
                raise ValueError(f"--set {item!r}: only {' and '.join(f'{table}.NAME' for table in TABLE_KEYS)} take "
                                 "a dotted key")
            settings.setdefault(head, {})[option] = value
        else:
            settings[key] = value
    return settings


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


def format_seeds(seeds) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2,5"``: the inverse of :func:`parse_seeds`, for headers."""
    seeds = list(seeds)
    parts, start = [], None
    for index, seed in enumerate(seeds):
        if start is None:
            start = seed
        if index + 1 < len(seeds) and seeds[index + 1] == seed + 1:
            continue
        parts.append(str(seed) if seed == start else f"{start}-{seed}")
        start = None
    return ",".join(parts)


def merge(*layers: Mapping[str, Any]) -> dict:
    """Flat key layers, later ones winning; the tables (``solver_options``, ``env_options``) merge entry by entry."""
    merged: dict = {}
    for layer in layers:
        for key, value in layer.items():
            if key in TABLE_KEYS and isinstance(value, dict) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
    return merged


def read_file(path: str) -> dict:
    """A TOML or YAML config file as flat keys (not yet checked: :func:`resolve` does that).

    Raises ValueError naming the file when it is missing, unreadable or not a table."""

    if not os.path.exists(path):
        raise ValueError(f"--config {path}: no such file")
    if path.endswith((".yaml", ".yml")):
        try:
            import yaml
        except ImportError:
            raise ValueError("YAML configs need pyyaml (pip install pyyaml); or write the config as TOML") from None
        with open(path) as file:
            loaded = yaml.safe_load(file) or {}
    else:
        import tomllib
        try:
            with open(path, "rb") as file:
                loaded = tomllib.load(file)
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"--config {path}: not valid TOML ({error})") from None
    if not isinstance(loaded, dict):
        raise ValueError(f"--config {path}: expected a table of keys, got {type(loaded).__name__}")
    neat_file = loaded.get("neat_config")
    if isinstance(neat_file, str) and neat_file and not os.path.isabs(neat_file):
        # A config file names its neat-python file relative to itself, so that the pair can move together.
        loaded["neat_config"] = os.path.normpath(os.path.join(os.path.dirname(path), neat_file))
    return loaded


def describe_policy(config: RunConfig | Mapping) -> str:
    """``"MLP (64, 64)"``, ``"linear"``, ``"GRU 32"``: the policy of a config, for headers and reports."""
    get = config.get if isinstance(config, Mapping) else lambda key, fallback=None: getattr(config, key, fallback)
    kind = get("policy", "mlp")
    if kind in ("linear", "constant"):
        return kind
    if kind == "conv":
        return "conv net (8, 16)"
    if kind == "neat":
        options = get("solver_options", None) or {}
        sizes = [f"{options[key]} {what}" for key, what in (("max_nodes", "nodes"), ("max_conns", "connections"))
                 if key in options]
        return "NEAT network" + (f" (at most {', '.join(sizes)})" if sizes else "")
    if kind == "wann":
        options = get("solver_options", None) or {}
        sizes = [f"{options[key]} {what}" for key, what in (("max_nodes", "nodes"), ("max_conns", "connections"))
                 if key in options]
        return "WANN network" + (f" (at most {', '.join(sizes)})" if sizes else "")
    hidden = tuple(get("hidden", ()))
    if kind in ("gru", "lstm"):
        return f"{kind.upper()} {hidden[0]}"
    scale = get("output_init_scale", 1.0)
    return f"MLP {hidden}" + ("" if scale == 1.0 else f", output layer started at {scale:g}×")


def is_gymnasium_task(name: str) -> bool:
    """Whether a config's ``task`` names a Gymnasium environment (``gymnasium:<id>``, run on the host)."""
    return name.startswith("gymnasium:")


def is_classification_task(name: str) -> bool:
    """Whether a config's ``task`` names a classification data set (``classification:<dataset>``)."""
    return name.startswith("classification:")


def is_brax_task(name: str) -> bool:
    """Whether a config's ``task`` names a brax environment (which takes a ``backend``)."""
    return name in tasks.BRAX_ENVIRONMENTS or name.startswith("brax:")
