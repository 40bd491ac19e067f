"""Gradient optimisers of phase offsets: `gradient` (Adam with restarts on one direct phase
vector shared by the morphology set) and `neat+gradient` (NEAT whose champion is refined every
k generations by a few Adam steps on a direct copy of its phases, reported beside the genome;
the run takes the refined copy as its champion when it beats every evaluated genome,
`refined_champion`).

They import no physics. The gradient reaches them through one callable the run attaches
(`attach_gradient`, see docs/gradients.md):

    grad_fn(genomes) -> (fitness [G], d fitness / d phases [G, M, nx, ny, nz], phases [G, M, ...])

fitness being the run's aggregate (the mean over the M morphologies) and the phases the
decoder's output for those genomes; `Evaluator.value_and_grad` is the one the run passes.
Without it (e.g. a unit test) the optimiser raises a one-line error on its first tell.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from taichi_softbot.errors import ConfigError, SoftbotError

from .neat.optimizer import NEAT
from .optimizer import Optimizer
from .registry import OPTIMIZERS


def canvas_grad_to_vector(g: np.ndarray) -> np.ndarray:
    """d/d phases [M, nx, ny, nz] of a direct genome (shared by the morphologies) ->
    d/d genome in the direct decoder's order (x fastest, then y, then z), summed over M."""
    g = np.asarray(g, dtype=np.float64).sum(axis=0)
    return g.transpose(2, 1, 0).reshape(-1)


class Adam:
    """Adam ascent on a vector (Kingma & Ba 2015), state kept in plain arrays."""

    def __init__(self, x: np.ndarray, lr: float, beta1: float = 0.9, beta2: float = 0.999,
                 eps: float = 1e-12):
        self.x = np.asarray(x, dtype=np.float64).copy()
        self.lr, self.b1, self.b2, self.eps = lr, beta1, beta2, eps
        self.m = np.zeros_like(self.x)
        self.v = np.zeros_like(self.x)
        self.t = 0

    def step(self, g: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * g
        self.v = self.b2 * self.v + (1 - self.b2) * g * g
        mh = self.m / (1 - self.b1 ** self.t)
        vh = self.v / (1 - self.b2 ** self.t)
        self.x = self.x + self.lr * mh / (np.sqrt(vh) + self.eps)
        return self.x


@dataclass
class GradientConfig:
    """Settings of `gradient` (section `algorithm` of a run config)."""
    lr: float = 0.02               # Adam step, cycles (sign-like steps: ~lr per voxel)
    patience: int = 15             # restart after this many steps without a new best
    init_low: float = 0.0          # initial and restart phases U(init_low, init_high), cycles
    init_high: float = 1.0
    generations: int | None = None

    def check(self) -> None:
        if not self.lr > 0:
            raise ConfigError(f"algorithm.lr must be positive, got {self.lr}")
        if self.patience < 1:
            raise ConfigError(f"algorithm.patience must be >= 1, got {self.patience}")
        if not self.init_high > self.init_low:
            raise ConfigError("algorithm.init_high must exceed algorithm.init_low")

    def resolve_generations(self, run_generations: int) -> int:
        return self.generations or run_generations


class _GradientUser:
    """Mixin: holds the attached gradient callable (not pickled into checkpoints)."""

    _grad_fn: Callable | None = None

    def attach_gradient(self, fn: Callable) -> None:
        self._grad_fn = fn

    def _gradient(self, genomes):
        if self._grad_fn is None:
            raise SoftbotError(f"optimiser '{self.name}' needs gradient evaluations; the run "
                               f"did not attach any (attach_gradient)")
        return self._grad_fn(genomes)

    def state_dict(self) -> dict:
        d = super().state_dict()
        d.pop("_grad_fn", None)
        return d


@OPTIMIZERS.register("gradient")
class GradientOptimizer(_GradientUser, Optimizer):
    """Adam ascent of the mean fitness over the run's morphologies on one direct phase vector,
    restarted from a fresh random vector after `patience` steps without improvement. Each
    generation asks for the current vector (one fitness evaluation by the run) and, in tell,
    one gradient evaluation at that vector."""

    name = "gradient"
    config_class = GradientConfig
    decoder = "direct"

    def __init__(self, config: GradientConfig | None = None, rng=None,
                 genome_size: int | None = None):
        config = config or GradientConfig()
        config.check()
        super().__init__(config, rng if rng is not None else np.random.default_rng(0),
                         genome_size)
        if not genome_size:
            raise ConfigError("optimiser 'gradient' needs the direct decoder (a genome size)")
        self._restart()
        self._best: tuple = (None, -math.inf)
        self.restarts = 0
        self.grad_evals = 0

    def _restart(self) -> None:
        c = self.config
        self.adam = Adam(self.rng.uniform(c.init_low, c.init_high, self.genome_size), c.lr)
        self.since_best = 0
        self.run_best = -math.inf

    def ask(self) -> list:
        return [self.adam.x.copy()]

    def tell(self, fitnesses: Sequence[float]) -> None:
        f = float(fitnesses[0])
        x = self.adam.x.copy()
        if math.isfinite(f) and f > self._best[1]:
            self._best = (x, f)
        if math.isfinite(f) and f > self.run_best:
            self.run_best, self.since_best = f, 0
        else:
            self.since_best += 1
        self.generation += 1
        if not math.isfinite(f) or self.since_best >= self.config.patience:
            self.restarts += 1
            self._restart()
            return
        _, g, _ = self._gradient([x])
        self.grad_evals += 1
        gv = canvas_grad_to_vector(g[0])
        if not np.all(np.isfinite(gv)):
            self.restarts += 1
            self._restart()
            return
        self.adam.step(gv)

    @property
    def best(self):
        return self._best

    def stats(self) -> dict:
        return {"restarts": self.restarts, "grad_evals": self.grad_evals}


@dataclass
class NEATGradientConfig:
    """`neat+gradient`: NEAT settings (algorithm.neat) plus the refinement schedule."""
    neat: dict | None = None      # passed to NEAT's own config class
    pop_size: int | None = None   # NEAT's population (wins over neat.pop_size); null: NEAT's
    every: int = 5                # refine the champion every `every` generations
    steps: int = 10               # Adam steps per refinement
    lr: float = 0.02
    generations: int | None = None

    def resolve_generations(self, run_generations: int) -> int:
        return self.generations or run_generations


@OPTIMIZERS.register("neat+gradient")
class NEATGradient(_GradientUser, Optimizer):
    """NEAT, and every `every` generations its current champion's phases (decoded per
    morphology) refined by `steps` Adam steps. A CPPN genome takes no phase gradient, so the
    refined copy is a plain phase array kept beside the genome (`refined`, its fitness
    `refined_fitness`); NEAT's population is left as it was."""

    name = "neat+gradient"
    config_class = NEATGradientConfig
    decoder = "cppn"

    def __init__(self, config: NEATGradientConfig | None = None, rng=None,
                 genome_size: int | None = None, activation_options=None, **neat_kwargs):
        config = config or NEATGradientConfig()
        rng = rng if rng is not None else np.random.default_rng(0)
        super().__init__(config, rng, genome_size)
        from taichi_softbot.dataconf import from_dict
        neat_data = dict(config.neat or {})
        if config.pop_size is not None:
            neat_data["pop_size"] = config.pop_size
        ncfg = from_dict(NEAT.config_class, neat_data, prefix="algorithm.neat.")
        self.neat = NEAT(ncfg, rng, genome_size=genome_size,
                         activation_options=activation_options, **neat_kwargs)
        self.refined = None            # phases [M, nx, ny, nz]
        self.refined_fitness = -math.inf
        self.grad_evals = 0

    def ask(self) -> list:
        return self.neat.ask()

    def network(self, genome):
        """The CPPN of a genome, for the cppn decoder (as NEAT's own)."""
        from .decoders import build_network
        return build_network(genome, self.neat)

    def tell(self, fitnesses: Sequence[float]) -> None:
        self.neat.tell(fitnesses)
        self.generation = self.neat.generation
        genome, fit = self.neat.best
        if genome is None or self.generation % max(self.config.every, 1):
            return
        f0, g, ph = self._gradient([genome])
        x = ph[0].copy()                                     # [M, nx, ny, nz]
        adam = Adam(x, self.config.lr)
        best_x, best_f = x.copy(), float(f0[0])
        for _ in range(self.config.steps):
            if not np.all(np.isfinite(g)):
                break
            adam.step(g[0])
            f, g, _ = self._gradient([("phases", adam.x)])
            self.grad_evals += 1
            if math.isfinite(float(f[0])) and float(f[0]) > best_f:
                best_x, best_f = adam.x.copy(), float(f[0])
        if best_f > self.refined_fitness:
            self.refined, self.refined_fitness = best_x, best_f

    @property
    def best(self):
        return self.neat.best

    def refined_champion(self):
        """(phases [M, nx, ny, nz], fitness) of the best refined copy so far, or None: the
        run offers it as its champion when it beats every evaluated genome."""
        if self.refined is None or not math.isfinite(self.refined_fitness):
            return None
        return np.asarray(self.refined), float(self.refined_fitness)

    def genome_stats(self, genome) -> dict:
        return self.neat.genome_stats(genome)

    def genome_to_dict(self, genome) -> dict:
        d = self.neat.genome_to_dict(genome)
        if self.refined is not None:
            d["refined_fitness"] = self.refined_fitness
            d["refined_phases"] = np.asarray(self.refined).tolist()
        return d

    def stats(self) -> dict:
        s = dict(self.neat.stats())
        s.update({"refined_fitness": self.refined_fitness, "grad_evals": self.grad_evals})
        return s
