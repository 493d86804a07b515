"""NEAT: NeuroEvolution of Augmenting Topologies, with every generation one compiled step on fixed-size arrays.

Stanley & Miikkulainen (2002), "Evolving Neural Networks through Augmenting Topologies", Evolutionary
Computation 10(2):99-127, with the reproduction, speciation and stagnation scheme of neat-python 2.0 (whose
config names the settings here use, see :mod:`evojax_rl.solvers.neat_config`). A genome is the padded arrays
of :mod:`evojax_rl.solvers.neat_genome`; the population is one pytree ``{"nodes": [P, N, 5], "conns": [P, C,
5]}`` and species live in ``max_species`` slots, so ``ask``/``tell`` trace once and scan, vmap and shard like
every other solver. One generation:

1. ``tell`` (deterministic): the species' fitness (``species_fitness_func`` of its members) and stagnation
   (a species that has not improved its best for ``max_stagnation`` generations is removed, the
   ``species_elitism`` best species never are); explicit fitness sharing (sec. 3.3, eq. 2): a species'
   offspring are proportional to the mean fitness of its members, ``f'_i = f_i / |S|`` summed over the
   species, normalised as neat-python does to ``(mean_S f - min f) / max(1, max f - min f)`` so that negative
   fitness works; offspring counts move halfway from the species' size towards that share, at least
   ``min_species_size`` each, adjusted to sum to ``pop_size`` exactly.
2. ``ask`` (random): per species, the ``elitism`` best members are copied unchanged; every other child is
   the crossover of two parents drawn uniformly from the species' best ``survival_threshold`` fraction (at
   least two), aligned by innovation (sec. 3.2: matching genes from either parent, disjoint and excess from
   the fitter, a matching connection disabled in either parent disabled with probability 0.75), then mutated:
   add node (split a connection: in -> new weight 1, new -> out the old weight, the old one disabled),
   delete node, add connection (no duplicates, no cycles when ``feed_forward``), delete connection (each with
   its probability, or, with ``single_structural_mutation``, at most one of the four, chosen with the
   probabilities divided by their sum where it exceeds 1), then every gene's weight, bias and response
   perturbed (``N(0, mutate_power)``, clamped) or replaced (from the init distribution), ``enabled`` toggled,
   activation and aggregation redrawn.
   Historical markings (sec. 3.1): identical structural mutations of one generation share their numbers, i.e.
   all splits of connection ``x`` get the same new node key and the same two innovations, and all new
   connections ``a -> b`` the same innovation; numbers come from global counters in the state.
   Finally the children are speciated: every surviving species' new representative is the child closest to
   its old one, then each remaining child (in order) joins the species of the closest representative with
   distance ``< compatibility_threshold`` (eq. 1, :func:`~evojax_rl.solvers.neat_genome.distance`) or founds
   a new species. With ``target_species`` the threshold then moves by ``compatibility_threshold_step``
   towards that species count (the dynamic threshold of Stanley's NEAT FAQ and SharpNEAT).
   When every species stagnated at once, ``ask`` starts a fresh population (neat-python's
   ``reset_on_extinction``).

Fixed sizes instead of growing lists: a mutation that needs a free node row or connection row where there is
none is skipped; a child that would found a species when all ``max_species`` slots are taken joins the closest
species instead. The population before the first ``tell`` is the initial one (``initial_connection``).

Where this differs from neat-python 2.0: identical splits of one generation share the new node's key, as the
paper asks (neat-python gives each genome a new key, so its split genes never match); the compatibility
distance aligns connection genes by innovation number (neat-python: by their (in, out) pair, so a connection
deleted and added again later matches); with ``structural_mutation_surer`` and both mutations drawn, a split of
a genome without connections and the add-connection mutation add one connection between them (neat-python:
two attempts); offspring of a species fill consecutive rows, elites first. Measured against neat-python on
XOR (experiments/RESULTS.md, NEAT), neither of the first two moves the solve rate.

``center`` is the champion: the fittest genome of the last evaluated generation (an elite of the next one when
``elitism >= 1``); ``best`` the fittest genome evaluated so far with its raw fitness.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl.shaping import finite_fitness, rankable
from evojax_rl.solvers import base
from evojax_rl.solvers import neat_genome as genes
from evojax_rl.suggest import closest_hint

INITIAL_CONNECTIONS = ("unconnected", "fs_neat_nohidden", "fs_neat_hidden", "full_nodirect", "full_direct",
                       "partial_nodirect", "partial_direct")
SPECIES_FITNESS = ("max", "min", "mean", "median")
INIT_TYPES = ("gaussian", "uniform")

# Every setting of solvers.neat with its default (neat-python's names; the defaults are those of
# neat-python's XOR example config where neat-python has none) and its kind, for validation.
_FLOAT_GENES = {
    "bias": dict(init_mean=0.0, init_stdev=1.0, max_value=30.0, min_value=-30.0, mutate_power=0.5,
                 mutate_rate=0.7, replace_rate=0.1),
    "response": dict(init_mean=1.0, init_stdev=0.0, max_value=30.0, min_value=-30.0, mutate_power=0.0,
                     mutate_rate=0.0, replace_rate=0.0),
    "weight": dict(init_mean=0.0, init_stdev=1.0, max_value=30.0, min_value=-30.0, mutate_power=0.5,
                   mutate_rate=0.8, replace_rate=0.1),
}
SETTINGS: dict[str, tuple[Any, str]] = {
    "num_hidden": (0, "count"),
    "feed_forward": (True, "bool"),
    "initial_connection": ("full_direct", "initial_connection"),
    "connection_fraction": (0.5, "probability"),
    "compatibility_threshold": (3.0, "positive"),
    "compatibility_disjoint_coefficient": (1.0, "nonnegative"),
    "compatibility_excess_coefficient": (None, "nonnegative_or_none"),
    "compatibility_weight_coefficient": (0.5, "nonnegative"),
    "target_species": (None, "positive_int_or_none"),
    "compatibility_threshold_step": (0.3, "positive"),
    "compatibility_threshold_min": (0.1, "positive"),
    "conn_add_prob": (0.5, "probability"),
    "conn_delete_prob": (0.5, "probability"),
    "node_add_prob": (0.2, "probability"),
    "node_delete_prob": (0.2, "probability"),
    "single_structural_mutation": (False, "bool"),
    "structural_mutation_surer": ("default", "surer"),
    **{f"{gene}_{field}": (value, "probability" if field.endswith("rate") else
                           "nonnegative" if field in ("init_stdev", "mutate_power") else "real")
       for gene, fields in _FLOAT_GENES.items() for field, value in fields.items()},
    **{f"{gene}_init_type": ("gaussian", "init_type") for gene in _FLOAT_GENES},
    "enabled_default": (True, "enabled_default"),
    "enabled_mutate_rate": (0.01, "probability"),
    "enabled_rate_to_true_add": (0.0, "probability"),
    "enabled_rate_to_false_add": (0.0, "probability"),
    "activation_default": ("sigmoid", "activation"),
    "activation_options": (("sigmoid",), "activations"),
    "activation_mutate_rate": (0.0, "probability"),
    "aggregation_default": ("sum", "aggregation"),
    "aggregation_options": (("sum",), "aggregations"),
    "aggregation_mutate_rate": (0.0, "probability"),
    "crossover_disable_probability": (0.75, "probability"),
    "species_fitness_func": ("max", "species_fitness"),
    "max_stagnation": (15, "positive_int"),
    "species_elitism": (0, "count"),
    "elitism": (0, "count"),
    "survival_threshold": (0.2, "survival"),
    "min_species_size": (1, "positive_int"),
    "max_species": (None, "positive_int_or_none"),
}


class NeatState(NamedTuple):
    """The solver state. ``S`` = ``max_species`` slots; a slot is alive while its species exists."""

    population: dict              # {"nodes": [P, N, 5], "conns": [P, C, 5]}: the last asked (or initial) genomes
    fitness: jax.Array            # [P] their raw fitness (-inf before a tell)
    species: jax.Array            # [P] int32 species slot of each genome
    species_alive: jax.Array      # [S] bool
    species_key: jax.Array        # [S] int32 species id (increasing in order of creation)
    species_created: jax.Array    # [S] int32 generation the species was founded
    species_last_improved: jax.Array  # [S] int32
    species_best: jax.Array       # [S] best species fitness so far (-inf for a new species)
    species_fitness: jax.Array    # [S] the last generation's species fitness
    species_adjusted: jax.Array   # [S] the last generation's adjusted (shared) fitness
    spawn: jax.Array              # [S] int32 offspring of each species in the next ask
    representatives: dict         # {"nodes": [S, N, 5], "conns": [S, C, 5]}
    next_species_key: jax.Array   # int32 counters of the historical markings
    next_node_key: jax.Array
    next_innovation: jax.Array
    compatibility_threshold: jax.Array
    extinct: jax.Array            # bool: every species stagnated in the last tell
    best: base.BestSoFar
    generation: jax.Array         # int32 number of tells so far


def _check_setting(name: str, value: Any, kind: str, *, solver: str) -> Any:
    def fail(allowed: str):
        raise ValueError(f"{solver}: {name} must be {allowed}, got {value!r}")

    real = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "bool":
        return value if isinstance(value, bool) else fail("True or False")
    if kind in ("count", "positive_int", "positive_int_or_none"):
        if value is None and kind == "positive_int_or_none":
            return None
        low = 0 if kind == "count" else 1
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
            fail(f"an int >= {low}" + (" or None" if kind.endswith("none") else ""))
        return int(value)
    if kind == "probability":
        return float(value) if real and 0 <= value <= 1 else fail("a number in [0, 1]")
    if kind == "survival":
        return float(value) if real and 0 < value <= 1 else fail("a number in (0, 1]")
    if kind == "positive":
        return float(value) if real and value > 0 else fail("a finite number > 0")
    if kind in ("nonnegative", "nonnegative_or_none"):
        if value is None and kind.endswith("none"):
            return None
        return float(value) if real and value >= 0 else fail("a finite number >= 0")
    if kind == "real":
        return float(value) if real else fail("a finite number")
    choices = {"initial_connection": INITIAL_CONNECTIONS, "species_fitness": SPECIES_FITNESS,
               "init_type": INIT_TYPES, "surer": ("default", "true", "false"),
               "activation": (*genes.ACTIVATION_NAMES, "random"), "aggregation": (*genes.AGGREGATION_NAMES, "random"),
               "enabled_default": (True, False, "random")}
    if kind in choices:
        if value in choices[kind] and not (kind != "enabled_default" and isinstance(value, bool)):
            return value
        raise ValueError(f"{solver}: {name} must be one of {', '.join(map(str, choices[kind]))}, got {value!r}"
                         f"{closest_hint(value, [str(c) for c in choices[kind]]) if isinstance(value, str) else ''}")
    table = genes.ACTIVATION_NAMES if kind == "activations" else genes.AGGREGATION_NAMES
    values = (value,) if isinstance(value, str) else value
    if not isinstance(values, (tuple, list)) or not values or any(v not in table for v in values):
        bad = [v for v in (values if isinstance(values, (tuple, list)) else [values]) if v not in table]
        hint = closest_hint(bad[0], table) if bad and isinstance(bad[0], str) else ""
        raise ValueError(f"{solver}: {name} must be a non-empty list of names from {', '.join(table)}, got "
                         f"{value!r}{hint}")
    return tuple(dict.fromkeys(values))


def check_settings(settings: dict[str, Any], *, solver: str = "neat") -> dict[str, Any]:
    """Every setting of :data:`SETTINGS`, validated, with defaults for those not given; an unknown name is a
    ValueError naming it (and the closest known one)."""
    unknown = [name for name in settings if name not in SETTINGS]
    if unknown:
        raise ValueError(f"{solver}: unknown setting{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
                         f"{closest_hint(unknown[0], SETTINGS)}; the settings are listed in "
                         "evojax_rl.solvers.neat.SETTINGS")
    merged = {name: settings.get(name, default) for name, (default, _) in SETTINGS.items()}
    checked = {name: _check_setting(name, value, SETTINGS[name][1], solver=solver) for name, value in merged.items()}
    for gene in _FLOAT_GENES:
        if checked[f"{gene}_min_value"] > checked[f"{gene}_max_value"]:
            raise ValueError(f"{solver}: {gene}_min_value ({checked[f'{gene}_min_value']}) must not exceed "
                             f"{gene}_max_value ({checked[f'{gene}_max_value']})")
    for attribute in ("activation", "aggregation"):
        default, options = checked[f"{attribute}_default"], checked[f"{attribute}_options"]
        if default != "random" and default not in options:
            raise ValueError(f"{solver}: {attribute}_default {default!r} must be one of {attribute}_options "
                             f"{options} (or 'random')")
    return checked


def initial_pairs(num_inputs: int, num_outputs: int, num_hidden: int, *, direct: bool,
                  feed_forward: bool) -> list[tuple[int, int]]:
    """neat-python's ``compute_full_connections``: inputs to hidden, hidden to outputs, and inputs to outputs
    when ``direct`` or there is no hidden node; self-loops on every node for recurrent genomes. With
    ``direct=True`` the list's positions are the initial connections' innovation numbers."""
    inputs = [-(i + 1) for i in range(num_inputs)]
    outputs = list(range(num_outputs))
    hidden = list(range(num_outputs, num_outputs + num_hidden))
    pairs = [(i, h) for i in inputs for h in hidden] + [(h, o) for h in hidden for o in outputs]
    if direct or not hidden:
        pairs += [(i, o) for i in inputs for o in outputs]
    if not feed_forward:
        pairs += [(n, n) for n in outputs + hidden]
    return pairs


# --------------------------------------------------------------------------------------------------------------
# The population-level steps, as pure functions (tested on their own).


def speciate(population: dict, state_species: dict, threshold, generation, *, distance) -> dict:
    """neat-python 2.0's ``DefaultSpeciesSet.speciate`` on species slots.

    Every alive species (in order of its key) takes the genome closest to its old representative as its new
    one; every other genome, in index order, joins the species whose new representative is closest if that
    distance is ``< threshold``, else founds a species (in the first free slot, with the next key) and becomes
    its representative. Ties go to the older species. With no free slot a founder joins its closest species.

    Args:
      population: genomes with a leading axis P.
      state_species: ``{"alive" [S] bool, "key" [S], "created" [S], "last_improved" [S], "best" [S],
        "representatives" (genomes [S]), "next_key" []}``.
      threshold: the compatibility threshold; generation: stamped on new species.
      distance: ``distance(a, b) -> scalar`` of two genomes.

    Returns:
      The same fields updated, and ``"species"``: [P] int32 slot of each genome.
    """
    pop_size = jax.tree_util.tree_leaves(population)[0].shape[0]
    num_species = state_species["alive"].shape[0]
    alive, key_of = state_species["alive"], state_species["key"]
    order = jnp.argsort(jnp.where(alive, key_of, jnp.iinfo(jnp.int32).max), stable=True)
    num_alive = jnp.sum(alive.astype(jnp.int32))
    to_all = jax.vmap(distance, (None, 0))
    # The distances are most of a NEAT generation, and most slots are usually free: both passes below run
    # over the alive species only (they come first in ``order``), one [P] row of distances at a time.

    def closest(t, loop):
        assigned, species_of, rep_index = loop
        s = order[t]
        rep = jax.tree_util.tree_map(lambda leaf: leaf[s], state_species["representatives"])
        d = jnp.where(assigned, jnp.inf, to_all(rep, population))
        i = jnp.argmin(d)
        ok = ~assigned[i]
        return (assigned.at[i].set(True), species_of.at[i].set(jnp.where(ok, s, species_of[i])),
                rep_index.at[s].set(jnp.where(ok, i, rep_index[s])))

    assigned = jnp.zeros(pop_size, bool)
    species_of = jnp.zeros(pop_size, jnp.int32)
    rep_index = jnp.zeros(num_species, jnp.int32)
    assigned, species_of, rep_index = jax.lax.fori_loop(0, num_alive, closest,
                                                        (assigned, species_of, rep_index))

    def nearest(t, loop):
        # Species in key order and a strict ``<``: ties go to the older species.
        best_d, best_s = loop
        s = order[t]
        rep = jax.tree_util.tree_map(lambda leaf: leaf[rep_index[s]], population)
        d = to_all(rep, population)
        closer = d < best_d
        return jnp.where(closer, d, best_d), jnp.where(closer, s, best_s)

    best_d, best_s = jax.lax.fori_loop(0, num_alive, nearest,
                                       (jnp.full(pop_size, jnp.inf), jnp.full(pop_size, order[0])))
    index = jnp.arange(pop_size)

    def found(loop):
        (assigned, species_of, rep_index, best_d, best_s, alive, key_of, created, next_key, _) = loop
        candidate = ~assigned & (best_d >= threshold)
        any_new = jnp.any(candidate)
        first = jnp.where(any_new, jnp.argmax(candidate), pop_size)
        # Everyone unassigned before the founder joins its closest species (the founder did not exist yet).
        joins = ~assigned & (index < first)
        species_of = jnp.where(joins, best_s, species_of)
        assigned = assigned | joins
        free = ~alive
        slot = jnp.argmax(free)
        can_found = any_new & jnp.any(free)
        founder = jnp.minimum(first, pop_size - 1)
        # No free slot: the founder joins its closest species after all.
        species_of = species_of.at[founder].set(jnp.where(any_new, jnp.where(can_found, slot, best_s[founder]),
                                                          species_of[founder]))
        assigned = assigned.at[founder].set(assigned[founder] | any_new)
        rep_index = rep_index.at[slot].set(jnp.where(can_found, founder, rep_index[slot]))
        alive = alive.at[slot].set(alive[slot] | can_found)
        key_of = key_of.at[slot].set(jnp.where(can_found, next_key, key_of[slot]))
        created = created.at[slot].set(jnp.where(can_found, generation, created[slot]))
        founder_genome = jax.tree_util.tree_map(lambda leaf: leaf[founder], population)
        d = jax.vmap(distance, (None, 0))(founder_genome, population)
        closer = can_found & ~assigned & (d < best_d)
        best_s = jnp.where(closer, slot, best_s)
        best_d = jnp.where(closer, d, best_d)
        return (assigned, species_of, rep_index, best_d, best_s, alive, key_of, created,
                next_key + can_found.astype(jnp.int32), any_new)

    loop = (assigned, species_of, rep_index, best_d, best_s, alive, key_of, state_species["created"],
            state_species["next_key"], jnp.asarray(True))
    # With every slot taken no founder can found, and each would only join its closest species: the loop
    # stops there and the line after it assigns them all at once (not one [P] distance row per genome).
    loop = jax.lax.while_loop(lambda loop: loop[-1] & ~jnp.all(loop[0]) & ~jnp.all(loop[5]), found, loop)
    assigned, species_of, rep_index, _, _, new_alive, key_of, created, next_key, _ = loop
    # Genomes still unassigned (no founder left among them) join their closest species.
    species_of = jnp.where(assigned, species_of, loop[4])
    founded = new_alive & ~alive
    return {
        "species": species_of, "alive": new_alive, "key": key_of, "created": created,
        "last_improved": jnp.where(founded, generation, state_species["last_improved"]),
        "best": jnp.where(founded, -jnp.inf, state_species["best"]),
        "representatives": jax.tree_util.tree_map(lambda leaf: leaf[rep_index], population),
        "next_key": next_key,
    }


def number_splits(markings, next_node, next_innovation):
    """Historical markings of this generation's splits: one node key and two innovations per distinct
    split connection, in increasing order of the split connection's innovation.

    Args: ``markings [P]``: the innovation of the connection each genome splits (NaN: none); the counters.
    Returns: ``(node_key [P], in_innovation [P], out_innovation [P], next_node, next_innovation)``.
    """
    pop_size = markings.shape[0]
    order = jnp.argsort(genes.sort_key(markings))
    ordered = markings[order]
    first = ~jnp.isnan(ordered) & (ordered != jnp.concatenate([jnp.full(1, jnp.nan), ordered[:-1]]))
    rank = jnp.zeros(pop_size, jnp.int32).at[order].set(jnp.cumsum(first) - 1)
    distinct = jnp.sum(first).astype(jnp.int32)
    return (next_node + rank, next_innovation + 2 * rank, next_innovation + 2 * rank + 1,
            next_node + distinct, next_innovation + 2 * distinct)


def number_connections(a, b, next_innovation):
    """One innovation per distinct new (in, out) pair of this generation, in increasing (in, out) order.

    Args: ``a, b [P]``: the new connection's in and out keys (NaN: none); the counter.
    Returns: ``(innovation [P], next_innovation)``.
    """
    pop_size = a.shape[0]
    order = jnp.lexsort((genes.sort_key(b), genes.sort_key(a)))
    a_s, b_s = a[order], b[order]
    shifted = lambda x: jnp.concatenate([jnp.full(1, jnp.nan), x[:-1]])   # noqa: E731
    first = ~jnp.isnan(a_s) & ((a_s != shifted(a_s)) | (b_s != shifted(b_s)))
    rank = jnp.zeros(pop_size, jnp.int32).at[order].set(jnp.cumsum(first) - 1)
    return next_innovation + rank, next_innovation + jnp.sum(first).astype(jnp.int32)


def stagnation(alive, species_fitness, last_improved, generation, *, max_stagnation: int,
               species_elitism: int):
    """neat-python's DefaultStagnation.update: species in ascending fitness (ties by species key); the
    ``species_elitism`` fittest are spared, and no removal brings the count below that number. Returns
    [S] bool: stagnant."""
    num_species = alive.shape[0]
    order = jnp.argsort(jnp.where(alive, species_fitness, jnp.inf), stable=True)
    count = jnp.sum(alive)

    def step(non_stagnant, idx):
        s = order[idx]
        stale = generation - last_improved[s] >= max_stagnation
        stagnant = alive[s] & (non_stagnant > species_elitism) & stale
        stagnant = stagnant & ~(count - idx <= species_elitism)
        return non_stagnant - stagnant.astype(jnp.int32), stagnant

    _, stagnant_sorted = jax.lax.scan(step, count, jnp.arange(num_species))
    return jnp.zeros(num_species, bool).at[order].set(stagnant_sorted)


def offspring(adjusted, previous, remaining, fitness_order, *, pop_size: int, min_size: int, elitism: int):
    """neat-python 2.0's ``compute_spawn`` and ``_adjust_spawn_exact`` on species slots.

    Args:
      adjusted: [S] adjusted fitness; previous: [S] sizes; remaining: [S] bool, the species that reproduce;
      fitness_order: [S] int rank of each species in ascending fitness (neat-python's list order, which
      breaks ties in the adjustment).
      pop_size, min_size (``max(min_species_size, elitism)``), elitism.

    Returns:
      [S] int32 offspring per species, summing to ``pop_size`` (0 where not ``remaining``).
    """
    num_species = adjusted.shape[0]
    af_sum = jnp.sum(jnp.where(remaining, adjusted, 0.0))
    target = jnp.where(af_sum > 0, jnp.maximum(min_size, adjusted / jnp.where(af_sum > 0, af_sum, 1.0) * pop_size),
                       jnp.asarray(min_size, jnp.float32))
    half = (target - previous) * 0.5
    rounded = jnp.round(half)                         # Python's round: half to even, as jnp.round
    step = jnp.where(jnp.abs(rounded) > 0, rounded, jnp.sign(half))
    spawn = jnp.where(remaining, previous + step, 0.0)
    norm = pop_size / jnp.maximum(jnp.sum(spawn), 1.0)
    spawn = jnp.where(remaining, jnp.maximum(min_size, jnp.round(spawn * norm)), 0.0).astype(jnp.int32)
    count = jnp.maximum(jnp.sum(remaining), 1)
    diff = pop_size - jnp.sum(spawn)
    big = jnp.iinfo(jnp.int32).max
    # Too few: round-robin over the species from the smallest, +1 each (a closed form of neat-python's loop).
    up = jnp.lexsort((fitness_order, jnp.where(remaining, spawn, big)))
    up_rank = jnp.zeros(num_species, jnp.int32).at[up].set(jnp.arange(num_species))
    extra = jnp.maximum(diff, 0) // count + (up_rank < jnp.maximum(diff, 0) % count)
    spawn = spawn + jnp.where(remaining, extra, 0)
    # Too many: round-robin from the largest, -1 each where still above the minimum.
    down = jnp.lexsort((fitness_order, jnp.where(remaining, -spawn, big)))

    def remove(loop):
        spawn, left, i, idle = loop
        s = down[i]
        ok = remaining[s] & (spawn[s] > min_size)
        spawn = spawn.at[s].add(-ok.astype(jnp.int32))
        return spawn, left - ok, (i + 1) % count, jnp.where(ok, 0, idle + 1)

    spawn, _, _, _ = jax.lax.while_loop(lambda loop: (loop[1] > 0) & (loop[3] < count), remove,
                                        (spawn, jnp.maximum(-diff, 0), jnp.asarray(0), jnp.asarray(0)))
    return jnp.maximum(spawn, jnp.where(remaining, elitism, 0))


def neat(pop_size: int, num_inputs: int, num_outputs: int, *, max_nodes: int, max_conns: int,
         **settings: Any) -> base.Solver:
    """Builds NEAT.

    Args:
      pop_size: genomes per generation (>= 2).
      num_inputs: input pins, the task's ``obs_size``.
      num_outputs: output nodes, the head's units for the task's ``action_size``.
      max_nodes: node rows per genome, input pins included (>= num_inputs + num_outputs + num_hidden).
      max_conns: connection rows per genome (>= the initial connections).
      **settings: neat-python's genome, species, stagnation and reproduction settings by their config names,
        defaults in :data:`SETTINGS` (neat-python's XOR example): ``compatibility_threshold=3.0``,
        ``compatibility_disjoint_coefficient=1.0``, ``compatibility_excess_coefficient=None`` (the disjoint
        one, as neat-python), ``compatibility_weight_coefficient=0.5``, ``conn_add_prob=0.5``,
        ``conn_delete_prob=0.5``, ``node_add_prob=0.2``, ``node_delete_prob=0.2``,
        ``single_structural_mutation=False``, ``structural_mutation_surer="default"``, ``feed_forward=True``,
        ``initial_connection="full_direct"`` (or ``unconnected``, ``fs_neat_nohidden``, ``fs_neat_hidden``,
        ``full_nodirect``, ``partial_nodirect``, ``partial_direct`` with ``connection_fraction=0.5``),
        ``num_hidden=0``; ``{bias,response,weight}_{init_mean,init_stdev,init_type,min_value,max_value,
        mutate_power,mutate_rate,replace_rate}``; ``enabled_default=True``, ``enabled_mutate_rate=0.01``,
        ``enabled_rate_to_{true,false}_add=0``; ``activation_default="sigmoid"``,
        ``activation_options=("sigmoid",)``, ``activation_mutate_rate=0``, likewise ``aggregation_*`` with
        ``"sum"``; ``species_fitness_func="max"``, ``max_stagnation=15``, ``species_elitism=0``,
        ``elitism=0``, ``survival_threshold=0.2``, ``min_species_size=1``; and beyond neat-python:
        ``max_species`` (species slots; default ``min(32, pop_size // max(min_species_size, elitism))``),
        ``target_species=None`` with ``compatibility_threshold_step=0.3`` and
        ``compatibility_threshold_min=0.1`` (the dynamic threshold), ``crossover_disable_probability=0.75``.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` named ``"neat"``; its state is :class:`NeatState`. ``init``
      takes the template genome of :func:`evojax_rl.policies.neat_network` (its shapes are checked; the
      population is drawn from the settings).
    """
    name = "neat"
    pop_size = base.check_pop_size(pop_size, solver=name)
    for arg, value in (("num_inputs", num_inputs), ("num_outputs", num_outputs), ("max_nodes", max_nodes),
                       ("max_conns", max_conns)):
        _check_setting(arg, value, "positive_int", solver=name)
    cfg = check_settings(settings, solver=name)
    num_hidden = cfg["num_hidden"]
    if max_nodes < num_inputs + num_outputs + num_hidden:
        raise ValueError(f"{name}: max_nodes must be >= num_inputs + num_outputs + num_hidden = "
                         f"{num_inputs + num_outputs + num_hidden}, got {max_nodes}")
    feed_forward = cfg["feed_forward"]
    canonical = initial_pairs(num_inputs, num_outputs, num_hidden, direct=True, feed_forward=feed_forward)
    mode = cfg["initial_connection"]
    nodirect = set(initial_pairs(num_inputs, num_outputs, num_hidden, direct=False, feed_forward=feed_forward))
    candidates = [p in nodirect if "nodirect" in mode else True for p in canonical]
    if mode.startswith("partial"):
        initial_count = int(round(sum(candidates) * cfg["connection_fraction"]))
    elif mode.startswith("full"):
        initial_count = sum(candidates)
    elif mode == "unconnected":
        initial_count = 0
    else:
        initial_count = num_outputs + (num_hidden if mode == "fs_neat_hidden" else 0)
    if max_conns < initial_count:
        raise ValueError(f"{name}: max_conns must be >= the {initial_count} connections of initial_connection="
                         f"{mode!r}, got {max_conns}")
    min_size = max(cfg["min_species_size"], cfg["elitism"])
    max_species = cfg["max_species"] or max(1, min(32, pop_size // min_size))
    if max_species * min_size > pop_size:
        raise ValueError(f"{name}: max_species ({max_species}) x max(min_species_size, elitism) ({min_size}) must "
                         f"not exceed pop_size ({pop_size}), or the species' minimum sizes cannot all be met")
    excess_coefficient = cfg["compatibility_excess_coefficient"]
    if excess_coefficient is None:
        excess_coefficient = cfg["compatibility_disjoint_coefficient"]
    surer = {"true": True, "false": False}.get(cfg["structural_mutation_surer"], cfg["single_structural_mutation"])
    act_options = jnp.asarray([genes.activation_id(n) for n in cfg["activation_options"]], jnp.float32)
    agg_options = jnp.asarray([genes.aggregation_id(n) for n in cfg["aggregation_options"]], jnp.float32)
    num_species = max_species
    genome_shapes = {"nodes": (max_nodes, 5), "conns": (max_conns, 5)}

    def distance(a, b):
        return genes.distance(a, b, disjoint_coefficient=cfg["compatibility_disjoint_coefficient"],
                              excess_coefficient=excess_coefficient,
                              weight_coefficient=cfg["compatibility_weight_coefficient"])

    # ---------------------------------------------------------------------------------------------- attributes
    # Random numbers come in as uniforms ``u`` and standard normals ``z`` drawn for the whole population at
    # once (genes.draw), never as keys: see genes.draw for why.

    def init_value(gene: str, u, z):
        """neat-python's FloatAttribute.init_value: clamped gaussian, or uniform on mean +- 2 stdev."""
        mean, stdev = cfg[f"{gene}_init_mean"], cfg[f"{gene}_init_stdev"]
        low, high = cfg[f"{gene}_min_value"], cfg[f"{gene}_max_value"]
        if cfg[f"{gene}_init_type"] == "uniform":
            lo, hi = max(low, mean - 2 * stdev), min(high, mean + 2 * stdev)
            return lo + (hi - lo) * u
        return jnp.clip(mean + stdev * z, low, high)

    def mutate_float(gene: str, value, u_rate, z_noise, u_init, z_init):
        """neat-python's FloatAttribute.mutate_value: perturb with mutate_rate, else replace with replace_rate."""
        rate, replace = cfg[f"{gene}_mutate_rate"], cfg[f"{gene}_replace_rate"]
        perturbed = jnp.clip(value + cfg[f"{gene}_mutate_power"] * z_noise,
                             cfg[f"{gene}_min_value"], cfg[f"{gene}_max_value"])
        return jnp.where(u_rate < rate, perturbed,
                         jnp.where(u_rate < rate + replace, init_value(gene, u_init, z_init), value))

    def choose_option(u, options, default: str, table_id):
        if default == "random":
            return options[jnp.minimum((u * options.shape[0]).astype(jnp.int32), options.shape[0] - 1)]
        return jnp.full(u.shape, table_id(default), jnp.float32)

    def init_enabled(u):
        default = cfg["enabled_default"]
        if default == "random":
            return (u < 0.5).astype(jnp.float32)
        return jnp.full(u.shape, float(default), jnp.float32)

    def new_node_rows(node_keys, u, z, *, bias=None):
        """Node genes with their initial attributes from uniforms ``u [count, 4]`` (bias, response, activation,
        aggregation) and normals ``z [count, 2]`` (bias, response); a given ``bias`` (a split's 0) is kept."""
        return jnp.stack([
            node_keys.astype(jnp.float32),
            init_value("bias", u[:, 0], z[:, 0]) if bias is None else jnp.full(node_keys.shape, bias, jnp.float32),
            init_value("response", u[:, 1], z[:, 1]),
            choose_option(u[:, 2], act_options, cfg["activation_default"], genes.activation_id),
            choose_option(u[:, 3], agg_options, cfg["aggregation_default"], genes.aggregation_id),
        ], axis=1)

    # ------------------------------------------------------------------------------------------ initial genomes

    number = len(canonical)
    hidden_and_outputs = num_outputs + num_hidden

    def initial_genome(r):
        nodes = jnp.full((max_nodes, 5), jnp.nan, jnp.float32)
        pins = jnp.arange(-num_inputs, 0, dtype=jnp.float32)
        pin_rows = jnp.stack([pins, jnp.zeros(num_inputs), jnp.ones(num_inputs),
                              jnp.full(num_inputs, act_options[0]), jnp.full(num_inputs, agg_options[0])], axis=1)
        others = new_node_rows(jnp.arange(hidden_and_outputs), r["node_u"], r["node_z"])
        nodes = nodes.at[:num_inputs].set(pin_rows).at[num_inputs:num_inputs + hidden_and_outputs].set(others)
        conns = jnp.full((max_conns, 5), jnp.nan, jnp.float32)
        if not canonical:
            return {"nodes": nodes, "conns": conns}
        pairs = jnp.asarray(canonical, jnp.float32)
        allowed = jnp.asarray(candidates)
        if mode.startswith("full"):
            present = allowed
        elif mode.startswith("partial"):
            # A uniformly random subset of initial_count of the allowed pairs (neat-python shuffles the list).
            scores = jnp.where(allowed, r["pick"], 2.0)
            present = jnp.zeros_like(allowed).at[jnp.argsort(scores)[:initial_count]].set(True) & allowed
        elif mode == "unconnected":
            present = jnp.zeros_like(allowed)
        else:
            chosen = -(jnp.minimum((r["pick"][0] * num_inputs).astype(jnp.int32), num_inputs - 1) + 1)
            targets = pairs[:, 1] < (hidden_and_outputs if mode == "fs_neat_hidden" else num_outputs)
            present = (pairs[:, 0] == chosen) & targets & (pairs[:, 1] >= 0)
        rows = jnp.stack([jnp.arange(number, dtype=jnp.float32), pairs[:, 0], pairs[:, 1],
                          init_value("weight", r["weight_u"], r["weight_z"]), init_enabled(r["enabled_u"])], axis=1)
        slot = jnp.where(present, jnp.cumsum(present) - 1, max_conns)     # packed in innovation order
        conns = conns.at[slot].set(rows, mode="drop")
        return {"nodes": nodes, "conns": conns}

    def initial_population(key):
        r = genes.draw(key, pop_size,
                       {"node_u": (hidden_and_outputs, 4), "pick": (max(number, 1),), "weight_u": (max(number, 1),),
                        "enabled_u": (max(number, 1),)},
                       {"node_z": (hidden_and_outputs, 2), "weight_z": (max(number, 1),)})
        r = {k: v[..., :number] if k in ("pick", "weight_u", "enabled_u", "weight_z") and number else v
             for k, v in r.items()}
        return jax.vmap(initial_genome)(r)

    # ------------------------------------------------------------------------------------------------ speciation

    def species_fields(state: NeatState) -> dict:
        return {"alive": state.species_alive, "key": state.species_key, "created": state.species_created,
                "last_improved": state.species_last_improved, "best": state.species_best,
                "representatives": state.representatives, "next_key": state.next_species_key}

    def adapt_threshold(threshold, alive):
        if cfg["target_species"] is None:
            return threshold
        count = jnp.sum(alive)
        step = cfg["compatibility_threshold_step"] * jnp.sign(count - cfg["target_species"])
        return jnp.maximum(threshold + step, cfg["compatibility_threshold_min"]).astype(threshold.dtype)

    def with_species(state: NeatState, population, found: dict, threshold) -> NeatState:
        return state._replace(
            population=population, fitness=jnp.full(pop_size, -jnp.inf, jnp.float32), species=found["species"],
            species_alive=found["alive"], species_key=found["key"], species_created=found["created"],
            species_last_improved=found["last_improved"], species_best=found["best"],
            representatives=found["representatives"], next_species_key=found["next_key"],
            compatibility_threshold=adapt_threshold(threshold, found["alive"]))

    # ---------------------------------------------------------------------------------------------------- init

    def init(key: jax.Array, params) -> NeatState:
        if not isinstance(params, dict) or set(params) != {"nodes", "conns"}:
            raise ValueError(f"{name}: params must be a genome {{'nodes', 'conns'}} from policies.neat_network or "
                             f"policies.hyperneat (the CPPN), got {type(params).__name__}")
        for field, shape in genome_shapes.items():
            if tuple(jnp.shape(params[field])) != shape:
                raise ValueError(f"{name}: params[{field!r}] must have shape {shape} (max_nodes={max_nodes}, "
                                 f"max_conns={max_conns}: the policy's and the solver's sizes must agree), got "
                                 f"{tuple(jnp.shape(params[field]))}")
        population = initial_population(key)
        empty_reps = jax.tree_util.tree_map(lambda leaf: jnp.zeros((num_species, *leaf.shape[1:]), leaf.dtype),
                                            population)
        state = NeatState(
            population=population, fitness=jnp.full(pop_size, -jnp.inf, jnp.float32),
            species=jnp.zeros(pop_size, jnp.int32), species_alive=jnp.zeros(num_species, bool),
            species_key=jnp.zeros(num_species, jnp.int32), species_created=jnp.zeros(num_species, jnp.int32),
            species_last_improved=jnp.zeros(num_species, jnp.int32),
            species_best=jnp.full(num_species, -jnp.inf, jnp.float32),
            species_fitness=jnp.zeros(num_species, jnp.float32), species_adjusted=jnp.zeros(num_species, jnp.float32),
            spawn=jnp.zeros(num_species, jnp.int32), representatives=empty_reps,
            next_species_key=jnp.zeros((), jnp.int32),
            next_node_key=jnp.asarray(num_outputs + num_hidden, jnp.int32),
            next_innovation=jnp.asarray(len(canonical), jnp.int32),
            compatibility_threshold=jnp.asarray(cfg["compatibility_threshold"], jnp.float32),
            extinct=jnp.asarray(False),
            best=base.init_best(jax.tree_util.tree_map(lambda leaf: leaf[0], population), jnp.float32),
            generation=jnp.zeros((), jnp.int32),
        )
        found = speciate(population, species_fields(state), state.compatibility_threshold, state.generation,
                         distance=distance)
        return with_species(state, population, found, state.compatibility_threshold)

    # ------------------------------------------------------------------------------------------------ mutation

    choose = genes.choose

    free_rows = genes.free_rows
    reaches = genes.reaches

    def split_proposal(r, genome, wanted):
        nodes, conns = genome["nodes"], genome["conns"]
        # Any connection, as neat-python 2.0: splitting a disabled one adds an enabled path through a new node.
        row, exists = choose(r["split_row"], genes.conn_valid(conns))
        ok = wanted & exists & (free_rows(nodes[:, genes.KEY]) >= 1) & (free_rows(conns[:, genes.INNOVATION]) >= 2)
        return row, jnp.where(ok, conns[row, genes.INNOVATION], jnp.nan)

    def apply_split(r, genome, row, marking, node_key, in_innovation, out_innovation):
        # neat-python 2.0: the new node starts with bias 0, so the split changes the network little.
        node = new_node_rows(node_key[None], r["split_node_u"], r["split_node_z"], bias=0.0)[0]
        return genes.split_connection(genome, row, node, in_innovation, out_innovation, ~jnp.isnan(marking))

    def delete_node(r, genome, wanted):
        nodes, conns = genome["nodes"], genome["conns"]
        hidden = genes.node_valid(nodes) & (jnp.nan_to_num(nodes[:, genes.KEY], nan=-1.0) >= num_outputs)
        row, exists = choose(r["delete_node"], hidden)
        ok = wanted & exists
        victim = nodes[row, genes.KEY]
        nodes = jnp.where(ok & (jnp.arange(max_nodes) == row)[:, None], jnp.nan, nodes)
        touching = (conns[:, genes.IN] == victim) | (conns[:, genes.OUT] == victim)
        conns = jnp.where((ok & touching)[:, None], jnp.nan, conns)
        return genes.sort_genome({"nodes": nodes, "conns": conns})

    def connection_proposal(r, genome, wanted):
        """neat-python 2.0's mutate_add_connection: an existing pair is (with the surer setting) re-enabled."""
        nodes, conns = genome["nodes"], genome["conns"]
        valid = genes.node_valid(nodes)
        node_keys = jnp.nan_to_num(nodes[:, genes.KEY], nan=-1.0)
        out_row, _ = choose(r["conn_out"], valid & (node_keys >= 0))
        in_row, _ = choose(r["conn_in"], valid & ((node_keys < 0) | (node_keys >= num_outputs)))
        a, b = nodes[in_row, genes.KEY], nodes[out_row, genes.KEY]
        same = genes.conn_valid(conns) & (conns[:, genes.IN] == a) & (conns[:, genes.OUT] == b)
        exists = jnp.any(same)
        if surer:
            conns = conns.at[:, genes.ENABLED].set(jnp.where(wanted & same, 1.0, conns[:, genes.ENABLED]))
        ok = wanted & ~exists & (free_rows(conns[:, genes.INNOVATION]) >= 1)
        if feed_forward:
            ok = ok & (in_row != out_row) & ~reaches(genome, out_row, in_row)
        return {"nodes": nodes, "conns": conns}, jnp.where(ok, a, jnp.nan), jnp.where(ok, b, jnp.nan)

    def apply_connection(r, genome, a, b, innovation):
        gene = jnp.stack([innovation.astype(jnp.float32), a, b, init_value("weight", r["conn_weight_u"],
                                                                           r["conn_weight_z"]),
                          init_enabled(r["conn_enabled"])])
        return genes.append_connection(genome, gene, ~jnp.isnan(a))

    def delete_connection(r, genome, wanted):
        conns = genome["conns"]
        row, exists = choose(r["delete_conn"], genes.conn_valid(conns))
        conns = jnp.where((wanted & exists & (jnp.arange(max_conns) == row))[:, None], jnp.nan, conns)
        return genes.sort_genome({**genome, "conns": conns})

    def mutate_attributes(r, genome):
        nodes, conns = genome["nodes"], genome["conns"]
        evolving = genes.node_valid(nodes) & (jnp.arange(max_nodes) >= num_inputs)
        u, z = r["node_attr_u"], r["node_attr_z"]                 # [N, 8], [N, 4]
        bias = mutate_float("bias", nodes[:, genes.BIAS], u[:, 0], z[:, 0], u[:, 1], z[:, 1])
        response = mutate_float("response", nodes[:, genes.RESPONSE], u[:, 2], z[:, 2], u[:, 3], z[:, 3])
        redraw = lambda u, options: options[jnp.minimum((u * options.shape[0]).astype(jnp.int32),   # noqa: E731
                                                        options.shape[0] - 1)]
        act = jnp.where(u[:, 4] < cfg["activation_mutate_rate"], redraw(u[:, 5], act_options),
                        nodes[:, genes.ACTIVATION])
        agg = jnp.where(u[:, 6] < cfg["aggregation_mutate_rate"], redraw(u[:, 7], agg_options),
                        nodes[:, genes.AGGREGATION])
        new_nodes = jnp.stack([nodes[:, genes.KEY], bias, response, act, agg], axis=1)
        nodes = jnp.where(evolving[:, None], new_nodes, nodes)
        u, z = r["conn_attr_u"], r["conn_attr_z"]                 # [C, 4], [C, 2]
        enabled = conns[:, genes.ENABLED] > 0.5
        rate = cfg["enabled_mutate_rate"] + jnp.where(enabled, cfg["enabled_rate_to_false_add"],
                                                      cfg["enabled_rate_to_true_add"])
        toggled = jnp.where(u[:, 2] < rate, u[:, 3] < 0.5, enabled)
        weight = mutate_float("weight", conns[:, genes.WEIGHT], u[:, 0], z[:, 0], u[:, 1], z[:, 1])
        new_conns = conns.at[:, genes.WEIGHT].set(weight).at[:, genes.ENABLED].set(toggled.astype(jnp.float32))
        conns = jnp.where(genes.conn_valid(conns)[:, None], new_conns, conns)
        return {"nodes": nodes, "conns": conns}

    structural_probs = (cfg["node_add_prob"], cfg["node_delete_prob"], cfg["conn_add_prob"], cfg["conn_delete_prob"])

    def structural_choices(u, active):
        """[P, 4] bools (add node, delete node, add connection, delete connection) from u [P, 4]."""
        probs = jnp.asarray(structural_probs, jnp.float32)
        if cfg["single_structural_mutation"]:
            edges = jnp.cumsum(probs) / max(1.0, sum(structural_probs))
            which = jnp.sum(u[:, :1] >= edges[None, :], axis=1)        # 0..3, 4: none
            choice = jnp.arange(4)[None, :] == which[:, None]
        else:
            choice = u < probs[None, :]
        return choice & active[:, None]

    def mutate_population(key, population, active, next_node, next_innovation):
        """neat-python's DefaultGenome.mutate for every ``active`` genome, the markings numbered across the
        population after each structural step."""
        r = genes.draw(key, pop_size, {
            "structural": (4,), "split_row": (max_conns,), "split_node_u": (1, 4), "delete_node": (max_nodes,),
            "conn_out": (max_nodes,), "conn_in": (max_nodes,), "conn_weight_u": (), "conn_enabled": (),
            "delete_conn": (max_conns,), "node_attr_u": (max_nodes, 8), "conn_attr_u": (max_conns, 4),
        }, {"split_node_z": (1, 2), "conn_weight_z": (), "node_attr_z": (max_nodes, 4), "conn_attr_z": (max_conns, 2)})
        choice = structural_choices(r["structural"], active)
        if surer:
            # neat-python's mutate_add_node on a genome without connections adds a connection instead.
            unconnected = ~jnp.any(jax.vmap(genes.conn_valid)(population["conns"]), axis=1)
            choice = choice.at[:, 2].set(choice[:, 2] | (choice[:, 0] & unconnected))
        rows, markings = jax.vmap(split_proposal)(r, population, choice[:, 0])
        node_keys, in_innovations, out_innovations, next_node, next_innovation = number_splits(
            markings, next_node, next_innovation)
        population = jax.vmap(apply_split)(r, population, rows, markings, node_keys, in_innovations,
                                           out_innovations)
        population = jax.vmap(delete_node)(r, population, choice[:, 1])
        population, a, b = jax.vmap(connection_proposal)(r, population, choice[:, 2])
        innovations, next_innovation = number_connections(a, b, next_innovation)
        population = jax.vmap(apply_connection)(r, population, a, b, innovations)
        population = jax.vmap(delete_connection)(r, population, choice[:, 3])
        mutated = jax.vmap(mutate_attributes)(r, population)
        population = jax.tree_util.tree_map(lambda new, old: jnp.where(
            active.reshape(-1, *([1] * (new.ndim - 1))), new, old), mutated, population)
        return population, next_node, next_innovation

    # ---------------------------------------------------------------------------------------------------- ask

    def reproduce(key, state: NeatState) -> NeatState:
        draw_key, mutate_key, fresh_key = jax.random.split(key, 3)
        r = genes.draw(draw_key, pop_size, {"parents": (2,), "nodes": (max_nodes, 5), "conns": (max_conns, 6)})
        fitness = finite_fitness(state.fitness)
        slots = jnp.arange(num_species)
        members = (state.species[None, :] == slots[:, None]) & state.species_alive[:, None]
        size = jnp.sum(members, axis=1)
        # Members grouped by species, best first (ties: lower index first, as neat-python's sorted ids).
        # Members of removed (stagnant) species sort last, after every surviving species' block.
        group = jnp.where(state.species_alive[state.species], state.species, num_species)
        ranked = jnp.lexsort((jnp.arange(pop_size), -fitness, group))
        member_start = jnp.cumsum(size) - size
        spawn = jnp.where(state.species_alive, state.spawn, 0)
        spawn_end = jnp.cumsum(spawn)
        position = jnp.arange(pop_size)
        species = jnp.clip(jnp.searchsorted(spawn_end, position, side="right"), 0, num_species - 1)
        rank = position - (spawn_end[species] - spawn[species])
        elite_count = jnp.minimum(cfg["elitism"], size)
        is_elite = rank < elite_count[species]
        cutoff = jnp.minimum(jnp.maximum(jnp.ceil(cfg["survival_threshold"] * size).astype(jnp.int32), 2), size)
        pool = jnp.maximum(cutoff[species], 1)
        picks = jnp.minimum((r["parents"] * pool[:, None]).astype(jnp.int32), pool[:, None] - 1)
        elite = ranked[member_start[species] + jnp.minimum(rank, jnp.maximum(size[species] - 1, 0))]
        first, second = ranked[member_start[species] + picks[:, 0]], ranked[member_start[species] + picks[:, 1]]
        # neat-python: the first parent is the fitter one, the second on ties.
        fitter = jnp.where(fitness[first] > fitness[second], first, second)
        other = jnp.where(fitness[first] > fitness[second], second, first)
        take = lambda index: jax.tree_util.tree_map(lambda leaf: leaf[index], state.population)   # noqa: E731
        children = jax.vmap(lambda un, uc, a, b: genes.crossover(
            un, uc, a, b, disable_probability=cfg["crossover_disable_probability"]))(
            r["nodes"], r["conns"], take(fitter), take(other))
        children, next_node, next_innovation = mutate_population(mutate_key, children, ~is_elite,
                                                                 state.next_node_key, state.next_innovation)
        population = jax.tree_util.tree_map(lambda e, c: jnp.where(is_elite.reshape(-1, *([1] * (e.ndim - 1))), e, c),
                                            take(elite), children)
        population = jax.vmap(genes.sort_genome)(population)
        # Complete extinction: a fresh population and no species (neat-python's reset_on_extinction).
        fresh = initial_population(fresh_key)
        extinct = state.extinct
        population = jax.tree_util.tree_map(lambda f, p: jnp.where(extinct, f, p), fresh, population)
        fields = species_fields(state)
        fields["alive"] = fields["alive"] & ~extinct
        found = speciate(population, fields, state.compatibility_threshold, state.generation, distance=distance)
        state = state._replace(next_node_key=next_node, next_innovation=next_innovation, extinct=jnp.asarray(False))
        return with_species(state, population, found, state.compatibility_threshold)

    def ask(key: jax.Array, state: NeatState):
        state = jax.lax.cond(state.generation > 0, lambda s: reproduce(key, s), lambda s: s, state)
        return state.population, state

    # ---------------------------------------------------------------------------------------------------- tell

    def species_fitness_of(fitness, members, size):
        func = cfg["species_fitness_func"]
        if func == "max":
            return jnp.max(jnp.where(members, fitness[None, :], -jnp.inf), axis=1)
        if func == "min":
            return jnp.min(jnp.where(members, fitness[None, :], jnp.inf), axis=1)
        if func == "mean":
            return jnp.sum(jnp.where(members, fitness[None, :], 0.0), axis=1) / jnp.maximum(size, 1)
        ordered = jnp.sort(jnp.where(members, fitness[None, :], jnp.inf), axis=1)
        pick = lambda r: jnp.take_along_axis(ordered, r[:, None], axis=1)[:, 0]   # noqa: E731
        return 0.5 * (pick(jnp.maximum((size - 1) // 2, 0)) + pick(jnp.maximum(size // 2, 0)))

    def tell(state: NeatState, population, fitness) -> NeatState:
        fitness = base.check_fitness(fitness, pop_size, solver=name)
        base.check_population(population, jax.tree_util.tree_map(lambda leaf: leaf[0], state.population), pop_size,
                              solver=name)
        raw = rankable(fitness).astype(jnp.float32)
        shared = finite_fitness(raw)
        generation = state.generation
        slots = jnp.arange(num_species)
        members = (state.species[None, :] == slots[:, None]) & state.species_alive[:, None]
        size = jnp.sum(members, axis=1)
        species_fitness = jnp.where(state.species_alive, species_fitness_of(shared, members, size), 0.0)
        improved = state.species_alive & (species_fitness > state.species_best)
        last_improved = jnp.where(improved, generation, state.species_last_improved)
        species_best = jnp.where(state.species_alive, jnp.maximum(state.species_best, species_fitness),
                                 state.species_best)
        stagnant = stagnation(state.species_alive, species_fitness, last_improved, generation,
                              max_stagnation=cfg["max_stagnation"], species_elitism=cfg["species_elitism"])
        remaining = state.species_alive & ~stagnant
        in_remaining = remaining[state.species]
        low = jnp.min(jnp.where(in_remaining, shared, jnp.inf))
        high = jnp.max(jnp.where(in_remaining, shared, -jnp.inf))
        fitness_range = jnp.maximum(1.0, high - low)
        mean_fitness = jnp.sum(jnp.where(members, shared[None, :], 0.0), axis=1) / jnp.maximum(size, 1)
        adjusted = jnp.where(remaining, (mean_fitness - low) / fitness_range, 0.0)
        fitness_order = jnp.zeros(num_species, jnp.int32).at[
            jnp.argsort(jnp.where(remaining, species_fitness, jnp.inf), stable=True)].set(jnp.arange(num_species))
        spawn = offspring(adjusted, size.astype(jnp.float32), remaining, fitness_order, pop_size=pop_size,
                          min_size=min_size, elitism=cfg["elitism"])
        return state._replace(
            population=population, fitness=raw, species_alive=remaining, species_last_improved=last_improved,
            species_best=species_best, species_fitness=species_fitness, species_adjusted=adjusted, spawn=spawn,
            extinct=~jnp.any(remaining), best=base.update_best(state.best, population, raw),
            generation=generation + 1)

    def center(state: NeatState):
        champion = jnp.argmax(rankable(state.fitness))
        return jax.tree_util.tree_map(lambda leaf: leaf[champion], state.population)

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=center, pop_size=pop_size, name=name)
