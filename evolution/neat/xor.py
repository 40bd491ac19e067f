"""The XOR benchmark of Stanley & Miikkulainen (2002), sec. 4.1, on our NEAT.

Fitness is the paper's (4 - sum |output - target|)^2 over the four patterns; a network solves
XOR when every output is on the right side of 0.5. The tuned settings ship in
configs/neat/xor.yaml (Stanley-like: population 150, sigmoid only, full initial connection).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from taichi_softbot.dataconf import from_dict, load_yaml

from .config import NEATConfig
from .cppn import FeedForwardCPPN

XOR_X = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]])
XOR_Y = np.array([0.0, 1.0, 1.0, 0.0])


def xor_config(**overrides) -> NEATConfig:
    """The shipped XOR configuration (configs/neat/xor.yaml), with optional key overrides."""
    try:
        from taichi_softbot_configs import __file__ as cfg_init
        path = Path(cfg_init).parent / "neat" / "xor.yaml"
    except ImportError:  # pragma: no cover - source checkout without the data package
        path = Path(__file__).resolve().parents[2] / "configs" / "neat" / "xor.yaml"
    data = load_yaml(path)
    data.update(overrides)
    return from_dict(NEATConfig, data)


def xor_evaluate(genome) -> tuple[float, bool]:
    """(fitness, solved) of one genome."""
    out = FeedForwardCPPN.from_genome(genome).activate(XOR_X)[:, 0]
    err = float(np.abs(out - XOR_Y).sum())
    solved = bool(np.all((out > 0.5) == (XOR_Y > 0.5)))
    return (4.0 - err) ** 2, solved


def run_xor(seed: int, config: NEATConfig | None = None, max_generations: int = 300) -> dict:
    """One XOR run; {'solved', 'generations' (1-based, of the first solution), 'evaluations',
    'hidden', 'connections' of the solution}."""
    from .optimizer import NEAT
    cfg = config or xor_config()
    opt = NEAT(cfg, np.random.default_rng(seed), num_inputs=2, num_outputs=1)
    evals = 0
    for gen in range(1, max_generations + 1):
        genomes = opt.ask()
        fit = []
        winner = None
        for g in genomes:
            f, ok = xor_evaluate(g)
            fit.append(f)
            if ok and winner is None:
                winner = g
        evals += len(genomes)
        if winner is not None:
            n, c = winner.size()
            return {"seed": seed, "solved": True, "generations": gen, "evaluations": evals,
                    "hidden": n - winner.num_outputs, "connections": c}
        opt.tell(fit)
    return {"seed": seed, "solved": False, "generations": max_generations,
            "evaluations": evals, "hidden": None, "connections": None}
