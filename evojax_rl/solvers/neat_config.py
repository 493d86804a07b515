"""neat-python's INI config file as settings of :func:`evojax_rl.solvers.neat` and
:func:`evojax_rl.policies.neat_network`.

neat-python (``neat.Config(DefaultGenome, DefaultReproduction, DefaultSpeciesSet, DefaultStagnation, path)``)
reads five sections; every key of them that NEAT here implements maps to the setting of the same name::

    [NEAT]                 pop_size, fitness_criterion, fitness_threshold, reset_on_extinction,
                           no_fitness_termination, seed
    [DefaultGenome]        num_inputs, num_outputs, num_hidden, feed_forward, initial_connection, the
                           compatibility coefficients, the structural mutation probabilities, the bias_*,
                           response_*, weight_*, enabled_*, activation_* and aggregation_* gene settings
    [DefaultSpeciesSet]    compatibility_threshold
    [DefaultStagnation]    species_fitness_func, max_stagnation, species_elitism
    [DefaultReproduction]  elitism, survival_threshold, min_species_size

Values are parsed as neat-python parses them (booleans as ``configparser`` does, lists split on spaces,
``initial_connection = partial_direct 0.5`` with its fraction; ``full``, ``partial`` and ``fs_neat`` are
neat-python's aliases of ``full_nodirect``, ``partial_nodirect`` and ``fs_neat_nohidden``). A key that is
not neat-python's, or that asks for something not implemented here (a varying ``time_constant``, which only
neat-python's CTRNN uses), is an error naming the section and the key. A file without
``single_structural_mutation`` reads as ``single_structural_mutation = True``, which is what neat-python 2.0
runs for it: it returns the missing key's default unparsed, the string ``'false'``, and tests it for truth.
The ``[NEAT]`` run settings (fitness threshold and criterion, the seed) are returned for the caller's loop;
``reset_on_extinction`` is recorded but a complete extinction always restarts the population here (an exception
cannot leave a compiled step).
"""

from __future__ import annotations

import configparser
import importlib
import os
from typing import Any, NamedTuple

from evojax_rl.suggest import closest_hint

# The module, not the factory that solvers/__init__ exports under the same name.
neat_lib = importlib.import_module("evojax_rl.solvers.neat")

_SECTIONS = ("NEAT", "DefaultGenome", "DefaultSpeciesSet", "DefaultStagnation", "DefaultReproduction")
_NEAT_KEYS = {"pop_size": int, "fitness_criterion": str, "fitness_threshold": float, "reset_on_extinction": bool,
              "no_fitness_termination": bool, "seed": int}
_SIZE_KEYS = {"num_inputs": int, "num_outputs": int}
_GENOME_ONLY = ("num_hidden", "feed_forward", "initial_connection", "compatibility_disjoint_coefficient",
                "compatibility_weight_coefficient", "conn_add_prob", "conn_delete_prob", "node_add_prob",
                "node_delete_prob", "single_structural_mutation", "structural_mutation_surer")
_GENOME_PREFIXES = ("bias_", "response_", "weight_", "enabled_", "activation_", "aggregation_")
_SECTION_KEYS = {
    "DefaultSpeciesSet": ("compatibility_threshold",),
    "DefaultStagnation": ("species_fitness_func", "max_stagnation", "species_elitism"),
    "DefaultReproduction": ("elitism", "survival_threshold", "min_species_size"),
}
# neat-python 2.0's node time constant (CTRNN only): accepted while it cannot vary, i.e. never differs between
# genes and so adds nothing to the compatibility distance.
_TIME_CONSTANT = ("time_constant_init_mean", "time_constant_init_stdev", "time_constant_init_type",
                  "time_constant_replace_rate", "time_constant_mutate_rate", "time_constant_mutate_power",
                  "time_constant_max_value", "time_constant_min_value")
_INITIAL_ALIASES = {"full": "full_nodirect", "partial": "partial_nodirect", "fs_neat": "fs_neat_nohidden"}


class NeatPythonConfig(NamedTuple):
    """A neat-python config file, read.

    Attributes:
      pop_size, num_inputs, num_outputs: the sizes.
      settings: the keyword settings of :func:`evojax_rl.solvers.neat` (``num_hidden``, the gene, species,
        stagnation and reproduction settings), neat-python's names.
      fitness_criterion: ``"max"``, ``"min"`` or ``"mean"`` of the population's fitness, compared with
        ``fitness_threshold`` (None when the file has none) to stop a run, unless ``no_fitness_termination``.
      reset_on_extinction: as written (a complete extinction restarts the population either way).
      seed: the file's seed, or None.
    """

    pop_size: int
    num_inputs: int
    num_outputs: int
    settings: dict[str, Any]
    fitness_criterion: str
    fitness_threshold: float | None
    no_fitness_termination: bool
    reset_on_extinction: bool
    seed: int | None

    def solver(self, *, max_nodes: int, max_conns: int, **overrides: Any):
        """:func:`evojax_rl.solvers.neat` with this file's settings (``overrides`` on top)."""
        return neat_lib.neat(self.pop_size, self.num_inputs, self.num_outputs, max_nodes=max_nodes,
                             max_conns=max_conns, **{**self.settings, **overrides})

    def policy_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of :func:`evojax_rl.policies.neat_network` this file implies: sizes,
        ``recurrent`` (not ``feed_forward``), the activation and aggregation options."""
        return {"num_inputs": self.num_inputs, "num_outputs": self.num_outputs,
                "recurrent": not self.settings.get("feed_forward", True),
                "activations": self.settings.get("activation_options", ("sigmoid",)),
                "aggregations": self.settings.get("aggregation_options", ("sum",))}


def _parse(parser: configparser.ConfigParser, section: str, key: str, kind, path: str) -> Any:
    try:
        if kind is bool:
            return parser.getboolean(section, key)
        if kind is int:
            return parser.getint(section, key)
        if kind is float:
            return parser.getfloat(section, key)
        return parser.get(section, key).strip()
    except ValueError as error:
        raise ValueError(f"{path}: [{section}] {key} = {parser.get(section, key)!r} is not a valid "
                         f"{kind.__name__}: {error}") from None


def _kind_of(name: str):
    """The neat-python value type of a solver setting."""
    default, kind = neat_lib.SETTINGS[name]
    if kind in ("bool",):
        return bool
    if kind in ("count", "positive_int", "positive_int_or_none"):
        return int
    if kind in ("activations", "aggregations"):
        return list
    if kind in ("initial_connection", "species_fitness", "init_type", "surer", "activation", "aggregation",
                "enabled_default"):
        return str
    return float


def from_neat_python_config(path: str | os.PathLike) -> NeatPythonConfig:
    """Reads a neat-python config file (the INI format of ``neat.Config``).

    Args:
      path: the file.

    Returns:
      :class:`NeatPythonConfig`; ``config.solver(max_nodes=..., max_conns=...)`` builds the solver and
      ``policies.neat_network(**config.policy_kwargs(), max_nodes=..., max_conns=..., head=...)`` the policy
      (neat-python has no array sizes, so those two are the caller's).

    Raises:
      FileNotFoundError for a missing file; ValueError naming the section and key for an unknown section or
      key, a value that does not parse, a setting not implemented here, and a missing ``pop_size``,
      ``num_inputs`` or ``num_outputs``; the solver's own validation runs on the values.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"neat-python config {path!r} does not exist")
    parser = configparser.ConfigParser()
    try:
        parser.read(path)
    except configparser.Error as error:
        raise ValueError(f"{path}: not an INI file neat-python could read: {error}") from None
    unknown_sections = [s for s in parser.sections() if s not in _SECTIONS]
    if unknown_sections:
        raise ValueError(f"{path}: unknown section{'s' if len(unknown_sections) > 1 else ''} "
                         f"{', '.join(f'[{s}]' for s in unknown_sections)}; neat-python's sections are "
                         f"{', '.join(f'[{s}]' for s in _SECTIONS)}{closest_hint(unknown_sections[0], _SECTIONS)}")
    if not parser.has_section("NEAT"):
        raise ValueError(f"{path}: the [NEAT] section (pop_size, fitness_criterion, ...) is missing")
    run: dict[str, Any] = {}
    for key in parser.options("NEAT"):
        if key not in _NEAT_KEYS:
            raise ValueError(f"{path}: unknown key {key!r} in [NEAT]; the keys are {', '.join(_NEAT_KEYS)}"
                             f"{closest_hint(key, _NEAT_KEYS)}")
        run[key] = _parse(parser, "NEAT", key, _NEAT_KEYS[key], path)
    settings: dict[str, Any] = {}
    sizes: dict[str, int] = {}
    for section in _SECTIONS[1:]:
        if not parser.has_section(section):
            continue
        allowed = _SECTION_KEYS.get(section)
        for key in parser.options(section):
            if section == "DefaultGenome":
                if key in _SIZE_KEYS:
                    sizes[key] = _parse(parser, section, key, int, path)
                    continue
                if key in _TIME_CONSTANT:
                    value = parser.get(section, key).strip()
                    varies = key in ("time_constant_init_stdev", "time_constant_replace_rate",
                                     "time_constant_mutate_rate") and float(value) != 0.0
                    if varies:
                        raise ValueError(f"{path}: [{section}] {key} = {value} is not supported: node time "
                                         "constants (neat-python's CTRNN) are not implemented; set it to 0")
                    continue
                known = key in _GENOME_ONLY or (key.startswith(_GENOME_PREFIXES) and key in neat_lib.SETTINGS)
            else:
                known = key in allowed
            if not known:
                names = [*_GENOME_ONLY, *(k for k in neat_lib.SETTINGS if k.startswith(_GENOME_PREFIXES)),
                         *_SIZE_KEYS] if section == "DefaultGenome" else list(allowed)
                raise ValueError(f"{path}: unknown or unsupported key {key!r} in [{section}]; the keys of "
                                 f"[{section}] here are {', '.join(names)}{closest_hint(key, names)}")
            kind = _kind_of(key)
            if kind is list:
                settings[key] = tuple(parser.get(section, key).split())
            elif key == "initial_connection":
                words = parser.get(section, key).split()
                mode = _INITIAL_ALIASES.get(words[0], words[0]) if words else ""
                settings[key] = mode
                if len(words) > 1:
                    try:
                        settings["connection_fraction"] = float(words[1])
                    except ValueError:
                        raise ValueError(f"{path}: [{section}] initial_connection fraction {words[1]!r} is not "
                                         "a number") from None
            elif key == "enabled_default":
                value = parser.get(section, key).strip().lower()
                settings[key] = ("random" if value in ("random", "none") else
                                 value in ("1", "on", "yes", "true") if value in ("1", "on", "yes", "true", "0",
                                                                                  "off", "no", "false") else value)
            elif key == "structural_mutation_surer":
                value = parser.get(section, key).strip().lower()
                settings[key] = {"1": "true", "yes": "true", "on": "true", "0": "false", "no": "false",
                                 "off": "false"}.get(value, value)
            elif key.endswith("_init_type"):
                value = parser.get(section, key).strip().lower()
                settings[key] = "gaussian" if ("gauss" in value or "normal" in value) else value
            elif key in ("activation_default", "aggregation_default"):
                value = parser.get(section, key).strip()
                settings[key] = "random" if value.lower() in ("random", "none") else value
            else:
                settings[key] = _parse(parser, section, key, kind, path)
    if "single_structural_mutation" not in settings:
        # neat-python 2.0 returns an absent key's default unparsed, and this one's default is the string
        # 'false', which its `if config.single_structural_mutation:` reads as true: a file without the key runs
        # one structural mutation per child (and, through structural_mutation_surer = default, the surer
        # variants). The same file runs the same algorithm here.
        settings["single_structural_mutation"] = True
    for key, where in (("pop_size", "[NEAT]"), ("num_inputs", "[DefaultGenome]"), ("num_outputs", "[DefaultGenome]")):
        value = run.get(key) if key == "pop_size" else sizes.get(key)
        if value is None:
            raise ValueError(f"{path}: {where} {key} is missing")
    neat_lib.check_settings(settings, solver=f"{path}")       # the values' ranges, naming the key
    criterion = run.get("fitness_criterion", "max")
    if criterion not in ("max", "min", "mean"):
        raise ValueError(f"{path}: [NEAT] fitness_criterion must be max, min or mean, got {criterion!r}")
    return NeatPythonConfig(
        pop_size=run["pop_size"], num_inputs=sizes["num_inputs"], num_outputs=sizes["num_outputs"], settings=settings,
        fitness_criterion=criterion, fitness_threshold=run.get("fitness_threshold"),
        no_fitness_termination=run.get("no_fitness_termination", False),
        reset_on_extinction=run.get("reset_on_extinction", True), seed=run.get("seed"))
