"""neat-python's config file as our NEAT settings."""

import pytest

from evojax_rl import policies, solvers
from evojax_rl.solvers.neat_config import from_neat_python_config

# neat-python's examples/xor/config-feedforward (with the no_fitness_termination line neat-python 2.0 requires).
XOR_CONFIG = """
[NEAT]
fitness_criterion     = max
fitness_threshold     = 3.9
pop_size              = 150
reset_on_extinction   = False
no_fitness_termination = False

[DefaultGenome]
# node activation options
activation_default      = sigmoid
activation_mutate_rate  = 0.0
activation_options      = sigmoid

# node aggregation options
aggregation_default     = sum
aggregation_mutate_rate = 0.0
aggregation_options     = sum

# node bias options
bias_init_mean          = 0.0
bias_init_stdev         = 1.0
bias_max_value          = 30.0
bias_min_value          = -30.0
bias_mutate_power       = 0.5
bias_mutate_rate        = 0.7
bias_replace_rate       = 0.1

# genome compatibility options
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.5

# connection add/remove rates
conn_add_prob           = 0.5
conn_delete_prob        = 0.5

# connection enable options
enabled_default         = True
enabled_mutate_rate     = 0.01

feed_forward            = True
initial_connection      = full

# node add/remove rates
node_add_prob           = 0.2
node_delete_prob        = 0.2

# network parameters
num_hidden              = 0
num_inputs              = 2
num_outputs             = 1

# node response options
response_init_mean      = 1.0
response_init_stdev     = 0.0
response_max_value      = 30.0
response_min_value      = -30.0
response_mutate_power   = 0.0
response_mutate_rate    = 0.0
response_replace_rate   = 0.0

# connection weight options
weight_init_mean        = 0.0
weight_init_stdev       = 1.0
weight_max_value        = 30
weight_min_value        = -30
weight_mutate_power     = 0.5
weight_mutate_rate      = 0.8
weight_replace_rate     = 0.1

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 20
species_elitism      = 2

[DefaultReproduction]
elitism            = 2
survival_threshold = 0.2
"""


@pytest.fixture
def xor_file(tmp_path):
    path = tmp_path / "config-feedforward"
    path.write_text(XOR_CONFIG)
    return path


def test_xor_config_loads(xor_file):
    config = from_neat_python_config(xor_file)
    assert (config.pop_size, config.num_inputs, config.num_outputs) == (150, 2, 1)
    assert (config.fitness_criterion, config.fitness_threshold, config.reset_on_extinction) == ("max", 3.9, False)
    s = config.settings
    assert s["initial_connection"] == "full_nodirect"      # neat-python's alias
    assert s["activation_options"] == ("sigmoid",) and s["aggregation_default"] == "sum"
    assert (s["conn_add_prob"], s["node_delete_prob"], s["weight_mutate_power"]) == (0.5, 0.2, 0.5)
    assert (s["compatibility_threshold"], s["species_elitism"], s["elitism"], s["max_stagnation"]) == (3.0, 2, 2, 20)
    assert s["enabled_default"] is True and s["feed_forward"] is True
    solver = config.solver(max_nodes=16, max_conns=32)
    assert solver.pop_size == 150 and solver.name == "neat"
    policy = policies.neat_network(**config.policy_kwargs(), max_nodes=16, max_conns=32)
    assert policy.name == "neat_network"
    assert solvers.neat.from_neat_python_config is from_neat_python_config


def test_values_agree_with_neat_python(xor_file):
    neat = pytest.importorskip("neat", reason="neat-python is the optional reference for the parsed values")
    reference = neat.Config(neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet,
                            neat.DefaultStagnation, str(xor_file))
    ours = from_neat_python_config(xor_file)
    sections = {"compatibility_threshold": reference.species_set_config,
                **{k: reference.stagnation_config for k in ("species_fitness_func", "max_stagnation",
                                                            "species_elitism")},
                **{k: reference.reproduction_config for k in ("elitism", "survival_threshold", "min_species_size")}}
    for key, value in ours.settings.items():
        theirs = getattr(sections.get(key, reference.genome_config), key)
        if key == "initial_connection":
            assert theirs == "full" and value == "full_nodirect"
        elif key == "enabled_default":       # neat-python keeps the string and interprets it at use
            assert str(theirs).lower() == str(value).lower()
        elif isinstance(theirs, list):
            assert tuple(theirs) == value, key
        elif key == "single_structural_mutation":   # absent from the file: see the next test
            assert theirs == "false" and bool(theirs) and value is True
        else:
            assert theirs == value, key
    assert reference.pop_size == ours.pop_size


def test_a_file_without_single_structural_mutation_runs_it_as_neat_python_does(xor_file, tmp_path):
    """neat-python 2.0 returns an absent key's default unparsed: the string 'false', true in its `if`. Its XOR
    example (no such key) therefore mutates one structure per child, and so do we with that file; a file that
    says false gets false on both sides."""
    neat = pytest.importorskip("neat", reason="neat-python is the optional reference for the parsed values")
    make = lambda path: neat.Config(neat.DefaultGenome, neat.DefaultReproduction,   # noqa: E731
                                    neat.DefaultSpeciesSet, neat.DefaultStagnation, str(path))
    assert bool(make(xor_file).genome_config.single_structural_mutation) is True
    assert from_neat_python_config(xor_file).settings["single_structural_mutation"] is True
    explicit = tmp_path / "explicit.ini"
    explicit.write_text(XOR_CONFIG.replace("feed_forward            = True",
                                           "feed_forward            = True\nsingle_structural_mutation = false"))
    assert make(explicit).genome_config.single_structural_mutation is False
    assert from_neat_python_config(explicit).settings["single_structural_mutation"] is False


def test_partial_connection_fraction(tmp_path):
    path = tmp_path / "c.ini"
    path.write_text(XOR_CONFIG.replace("initial_connection      = full", "initial_connection = partial_direct 0.3"))
    config = from_neat_python_config(path)
    assert config.settings["initial_connection"] == "partial_direct"
    assert config.settings["connection_fraction"] == 0.3


@pytest.mark.parametrize("edit, message", [
    (("conn_add_prob", "conn_add_prb"), r"unknown or unsupported key 'conn_add_prb' in \[DefaultGenome\].*did you mean "
                                        r"'conn_add_prob'"),
    (("[DefaultSpeciesSet]", "[DefaultSpecieSet]"), r"unknown section \[DefaultSpecieSet\]"),
    (("max_stagnation       = 20", "max_stagnation = many"), r"\[DefaultStagnation\] max_stagnation = 'many' is not a "
                                                              "valid int"),
    (("weight_mutate_rate      = 0.8", "weight_mutate_rate = 1.8"), r"weight_mutate_rate must be a number in \[0, 1\]"),
    (("[DefaultSpeciesSet]", "[DefaultGenome2]"), r"unknown section \[DefaultGenome2\]"),
    (("elitism            = 2", "elitism = 2\nsurvival = 0.3"), r"unknown or unsupported key 'survival' in "
                                                                r"\[DefaultReproduction\]"),
    (("num_hidden              = 0", "num_hidden = 0\ntime_constant_mutate_rate = 0.1"),
     r"time_constant_mutate_rate = 0.1 is not supported"),
    (("pop_size              = 150", ""), r"\[NEAT\] pop_size is missing"),
])
def test_bad_files_are_named(tmp_path, edit, message):
    path = tmp_path / "bad.ini"
    path.write_text(XOR_CONFIG.replace(*edit))
    with pytest.raises(ValueError, match=message):
        from_neat_python_config(path)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        from_neat_python_config(tmp_path / "nope.ini")
