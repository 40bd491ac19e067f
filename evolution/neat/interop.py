"""Our genomes as neat-python 2.0 genomes (for cross-checks and benchmarks; neat-python optional).

`to_neat_python(genome, cfg)` returns (neat_genome, neat_config) with identical nodes, weights
and connection order, so neat-python's FeedForwardNetwork and distance can be compared with ours.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from .config import SECTIONS, NEATConfig

_OURS = {"compatibility_formula", "compatibility_excess_coefficient",
         "compatibility_small_genome", "crossover_disable_prob"}


def _scalar(fn):
    def scalar(z):
        return float(fn(z))
    return scalar


def neat_python_config(cfg: NEATConfig):
    """A neat.Config with the same settings (our extra keys dropped)."""
    import neat
    from ..activations import FD
    from ..registry import ACTIVATIONS
    lines: dict[str, list[str]] = {}
    for name, section in SECTIONS.items():
        if name in _OURS:
            continue
        v = getattr(cfg, name)
        if isinstance(v, list):
            v = " ".join(v)
        lines.setdefault(section, []).append(f"{name} = {v}")
    text = "\n".join(f"[{s}]\n" + "\n".join(lines[s]) + "\n"
                     for s in ("NEAT", "DefaultGenome", "DefaultSpeciesSet",
                               "DefaultStagnation", "DefaultReproduction"))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "neat.ini"
        path.write_text(text)
        config = neat.Config(neat.DefaultGenome, neat.DefaultReproduction,
                             neat.DefaultSpeciesSet, neat.DefaultStagnation, str(path))
    gc = config.genome_config
    for name in set(FD) | set(cfg.activation_options):
        if not gc.activation_defs.is_valid(name):
            fn = ACTIVATIONS.get(name)
            gc.add_activation(name, _scalar(fn))
    return config


def to_neat_python(genome, cfg: NEATConfig, config=None):
    """(neat-python DefaultGenome, neat.Config) holding the same network as `genome`."""
    import neat
    from neat.genes import DefaultConnectionGene, DefaultNodeGene
    config = config or neat_python_config(cfg)
    g = neat.DefaultGenome(genome.key)
    for k, n in genome.nodes.items():
        ng = DefaultNodeGene(k)
        ng.bias, ng.response = n.bias, n.response
        ng.activation, ng.aggregation = n.activation, n.aggregation
        ng.time_constant = 1.0
        g.nodes[k] = ng
    for (a, b), c in genome.conns.items():
        cg = DefaultConnectionGene((a, b), innovation=c.innovation)
        cg.weight, cg.enabled = c.weight, c.enabled
        g.connections[(a, b)] = cg
    return g, config
