"""neat-python with our NEAT's two known differences patched in, to see whether either moves XOR's success.

Our NEAT differs from neat-python 2.0 in two places (``evojax_rl/solvers/neat.py``'s docstring):

- ``shared_splits``: a split picks among enabled connections only, and identical splits of one generation share
  the new node's key and so its two connection innovations (the NEAT paper's historical markings); neat-python
  splits any connection and gives every split a new node key.
- ``innovation_distance``: the compatibility distance aligns connection genes by innovation number;
  neat-python's aligns them by their (in, out) key, so a connection deleted and added again later matches.

This script patches those into neat-python (``both``: the two together, i.e. neat-python behaving as ours) and
runs ``neat_reference.py``'s XOR comparison on neat-python's side::

    python experiments/neat_python_variants.py shared_splits|innovation_distance|both [--seeds 20]

One JSON line: the variant, solved seeds (error < 0.1 on all four cases within 100 generations), the median
generation, the species counts at generation 51.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = ("shared_splits", "innovation_distance", "both")


def patch_shared_splits() -> None:
    from neat import genome as neat_genome
    from neat import innovation

    reset = innovation.InnovationTracker.reset_generation

    def reset_generation(self):
        reset(self)
        self.split_nodes = {}

    def mutate_add_node(self, config):
        enabled = [gene for gene in self.connections.values() if gene.enabled]
        if not enabled:
            return
        split = random.choice(enabled)
        tracker = config.innovation_tracker
        shared = tracker.__dict__.setdefault("split_nodes", {})
        node_key = shared.get(split.key)
        if node_key is None or node_key in self.nodes:
            node_key = config.get_new_node_key(self.nodes)
            shared.setdefault(split.key, node_key)
        node = self.create_node(config, node_key)
        node.bias = 0.0
        self.nodes[node_key] = node
        split.enabled = False
        i, o = split.key
        self.add_connection(config, i, node_key, 1.0, True,
                            innovation=tracker.get_innovation_number(i, node_key, "add_node_in"))
        self.add_connection(config, node_key, o, split.weight, True,
                            innovation=tracker.get_innovation_number(node_key, o, "add_node_out"))

    innovation.InnovationTracker.reset_generation = reset_generation
    neat_genome.DefaultGenome.mutate_add_node = mutate_add_node


def patch_innovation_distance() -> None:
    from neat import genome as neat_genome

    by_key = neat_genome.DefaultGenome.distance

    def distance(self, other, config):
        mine, theirs = self.connections, other.connections
        self.connections = {gene.innovation: gene for gene in mine.values()}
        other.connections = {gene.innovation: gene for gene in theirs.values()}
        try:
            return by_key(self, other, config)
        finally:
            self.connections, other.connections = mine, theirs

    neat_genome.DefaultGenome.distance = distance


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variant", choices=VARIANTS)
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1 (default 20)")
    parser.add_argument("--generations", type=int, default=100, help="generations per seed (default 100)")
    parser.add_argument("--config", default=os.path.join(HERE, "configs", "xor_neat_python.ini"))
    args = parser.parse_args(argv)
    if args.variant in ("shared_splits", "both"):
        patch_shared_splits()
    if args.variant in ("innovation_distance", "both"):
        patch_innovation_distance()
    sys.path.insert(0, HERE)
    import neat_reference

    row = {"variant": args.variant, **neat_reference.neat_python_xor(args.config, args.seeds, args.generations)}
    print(json.dumps(row), flush=True)
    return row


if __name__ == "__main__":
    main()
