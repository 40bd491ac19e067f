"""The NEAT genome and its operators: creation, mutation, crossover, compatibility distance.

Node keys follow neat-python: inputs are -1..-num_inputs (not stored), outputs 0..num_outputs-1,
hidden nodes get ids from the run's InnovationTracker. Connections are keyed by (in, out)
(feed-forward genomes never hold two genes for one pair) and carry an innovation number
by which crossover and Stanley's distance align them. Every random draw comes from the numpy
Generator passed in.
"""
from __future__ import annotations

import numpy as np

from .config import NEATConfig
from .genes import ConnectionGene, NodeGene
from .innovation import InnovationTracker


class Genome:
    """One CPPN genotype: node genes (outputs + hidden) and connection genes."""

    __slots__ = ("key", "nodes", "conns", "fitness", "num_inputs", "num_outputs")

    def __init__(self, key: int, num_inputs: int, num_outputs: int):
        self.key = key
        self.num_inputs = num_inputs
        self.num_outputs = num_outputs
        self.nodes: dict[int, NodeGene] = {}
        self.conns: dict[tuple[int, int], ConnectionGene] = {}
        self.fitness: float | None = None

    @property
    def input_keys(self) -> list[int]:
        return [-i - 1 for i in range(self.num_inputs)]

    @property
    def output_keys(self) -> list[int]:
        return list(range(self.num_outputs))

    def hidden_keys(self) -> list[int]:
        return [k for k in self.nodes if k >= self.num_outputs]

    def size(self) -> tuple[int, int]:
        """(hidden + output nodes, enabled connections)."""
        return len(self.nodes), sum(1 for c in self.conns.values() if c.enabled)

    def copy(self, key: int) -> "Genome":
        g = Genome(key, self.num_inputs, self.num_outputs)
        g.nodes = {k: n.copy() for k, n in self.nodes.items()}
        g.conns = {k: c.copy() for k, c in self.conns.items()}
        return g

    def __getstate__(self):
        return (self.key, self.num_inputs, self.num_outputs, self.nodes, self.conns, self.fitness)

    def __setstate__(self, s):
        self.key, self.num_inputs, self.num_outputs, self.nodes, self.conns, self.fitness = s

    def same_genes(self, other: "Genome") -> bool:
        """True when both genomes hold identical genes (fitness and key aside)."""
        return (self.num_inputs == other.num_inputs and self.num_outputs == other.num_outputs
                and list(self.nodes.items()) == list(other.nodes.items())
                and list(self.conns.items()) == list(other.conns.items()))

    def __repr__(self):
        n, c = self.size()
        return f"Genome(key={self.key}, nodes={n}, enabled_connections={c}, fitness={self.fitness})"


# ---------------------------------------------------------------- attribute values

def init_float(cfg: NEATConfig, attr: str, rng: np.random.Generator) -> float:
    """A fresh value of `attr` (bias, response, weight): gaussian clamped, or uniform."""
    mean = getattr(cfg, attr + "_init_mean")
    stdev = getattr(cfg, attr + "_init_stdev")
    lo = getattr(cfg, attr + "_min_value")
    hi = getattr(cfg, attr + "_max_value")
    if getattr(cfg, attr + "_init_type") == "uniform":
        a, b = max(lo, mean - 2.0 * stdev), min(hi, mean + 2.0 * stdev)
        return float(rng.uniform(a, b))
    v = float(rng.normal(mean, stdev)) if stdev > 0.0 else float(mean)
    return min(max(v, lo), hi)


def _mutate_floats(values: list[float], cfg: NEATConfig, attr: str,
                   rng: np.random.Generator) -> list[float] | None:
    """Perturb (mutate_rate) or redraw (replace_rate) each value; None when nothing can change."""
    rate = getattr(cfg, attr + "_mutate_rate")
    replace = getattr(cfg, attr + "_replace_rate")
    if (rate == 0.0 and replace == 0.0) or not values:
        return None
    n = len(values)
    r = rng.random(n)
    power = getattr(cfg, attr + "_mutate_power")
    noise = rng.normal(0.0, power, n) if power > 0.0 else np.zeros(n)
    lo = getattr(cfg, attr + "_min_value")
    hi = getattr(cfg, attr + "_max_value")
    out = list(values)
    for i in range(n):
        if r[i] < rate:
            out[i] = min(max(values[i] + float(noise[i]), lo), hi)
        elif r[i] < rate + replace:
            out[i] = init_float(cfg, attr, rng)
    return out


def init_choice(default: str, options, rng: np.random.Generator) -> str:
    if default in ("random", "none"):
        return options[int(rng.integers(len(options)))]
    return default


def new_node(key: int, cfg: NEATConfig, rng: np.random.Generator, bias: float | None = None
             ) -> NodeGene:
    act = init_choice(cfg.activation_default, cfg.activation_options, rng)
    agg = init_choice(cfg.aggregation_default, cfg.aggregation_options, rng)
    b = init_float(cfg, "bias", rng) if bias is None else bias
    return NodeGene(key, act, b, init_float(cfg, "response", rng), agg)


# ---------------------------------------------------------------- creation

def create_genome(key: int, cfg: NEATConfig, rng: np.random.Generator,
                  tracker: InnovationTracker) -> Genome:
    """A genome of the initial population, connected as `initial_connection` says."""
    g = Genome(key, cfg.num_inputs, cfg.num_outputs)
    for k in g.output_keys:
        g.nodes[k] = new_node(k, cfg, rng)
    hidden = [cfg.num_outputs + i for i in range(cfg.num_hidden)]
    for k in hidden:
        g.nodes[k] = new_node(k, cfg, rng)
    inputs, outputs = g.input_keys, g.output_keys
    mode = cfg.initial_connection.split()[0]

    def full(direct: bool) -> list[tuple[int, int]]:
        pairs = []
        if hidden:
            pairs += [(i, h) for i in inputs for h in hidden]
            pairs += [(h, o) for h in hidden for o in outputs]
        if direct or not hidden:
            pairs += [(i, o) for i in inputs for o in outputs]
        return pairs

    if mode == "unconnected":
        pairs = []
    elif mode.startswith("fs_neat"):
        i = inputs[int(rng.integers(len(inputs)))]
        targets = outputs + hidden if mode == "fs_neat_hidden" else outputs
        pairs = [(i, o) for o in targets]
    elif mode.startswith("full"):
        pairs = full(mode == "full_direct")
    else:  # partial, partial_nodirect, partial_direct
        pairs = full(mode == "partial_direct")
        n = int(round(len(pairs) * cfg.connection_fraction))
        order = rng.permutation(len(pairs))[:n]
        pairs = [pairs[j] for j in sorted(order)]
    for a, b in pairs:
        g.conns[(a, b)] = ConnectionGene(a, b, init_float(cfg, "weight", rng),
                                         cfg.enabled_default, tracker.initial_connection(a, b))
    return g


# ---------------------------------------------------------------- graph helpers

def creates_cycle(conns, a: int, b: int) -> bool:
    """Whether adding a -> b to the connections (keys (in, out), enabled or not) closes a cycle."""
    if a == b:
        return True
    succ: dict[int, list[int]] = {}
    for i, o in conns:
        succ.setdefault(i, []).append(o)
    seen, stack = {b}, [b]
    while stack:
        n = stack.pop()
        for m in succ.get(n, ()):
            if m == a:
                return True
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return False


# ---------------------------------------------------------------- mutation

def mutate(g: Genome, cfg: NEATConfig, rng: np.random.Generator, tracker: InnovationTracker
           ) -> None:
    """Structural then parametric mutation of `g` in place, with the config's rates."""
    if cfg.single_structural_mutation:
        probs = [cfg.node_add_prob, cfg.node_delete_prob, cfg.conn_add_prob, cfg.conn_delete_prob]
        div = max(1.0, sum(probs))
        r = rng.random() * div
        acc = 0.0
        for j, p in enumerate(probs):
            acc += p
            if r < acc:
                (add_node, delete_node, add_connection, delete_connection)[j](g, cfg, rng, tracker)
                break
    else:
        if rng.random() < cfg.node_add_prob:
            add_node(g, cfg, rng, tracker)
        if rng.random() < cfg.node_delete_prob:
            delete_node(g, cfg, rng, tracker)
        if rng.random() < cfg.conn_add_prob:
            add_connection(g, cfg, rng, tracker)
        if rng.random() < cfg.conn_delete_prob:
            delete_connection(g, cfg, rng, tracker)
    mutate_parameters(g, cfg, rng)


def mutate_parameters(g: Genome, cfg: NEATConfig, rng: np.random.Generator) -> None:
    """Weights, enabled flags, biases, responses, activations and aggregations."""
    conns = list(g.conns.values())
    w = _mutate_floats([c.weight for c in conns], cfg, "weight", rng)
    if w is not None:
        for c, v in zip(conns, w):
            c.weight = v
    if conns and (cfg.enabled_mutate_rate > 0.0 or cfg.enabled_rate_to_true_add > 0.0
                  or cfg.enabled_rate_to_false_add > 0.0):
        r = rng.random(len(conns))
        coin = rng.random(len(conns))
        for j, c in enumerate(conns):
            rate = cfg.enabled_mutate_rate + (cfg.enabled_rate_to_false_add if c.enabled
                                              else cfg.enabled_rate_to_true_add)
            if r[j] < rate:          # neat-python: redraw the flag 50/50
                c.enabled = bool(coin[j] < 0.5)
    nodes = list(g.nodes.values())
    b = _mutate_floats([n.bias for n in nodes], cfg, "bias", rng)
    if b is not None:
        for n, v in zip(nodes, b):
            n.bias = v
    s = _mutate_floats([n.response for n in nodes], cfg, "response", rng)
    if s is not None:
        for n, v in zip(nodes, s):
            n.response = v
    for rate, attr, options in ((cfg.activation_mutate_rate, "activation", cfg.activation_options),
                                (cfg.aggregation_mutate_rate, "aggregation",
                                 cfg.aggregation_options)):
        if rate > 0.0 and nodes:
            r = rng.random(len(nodes))
            for j, n in enumerate(nodes):
                if r[j] < rate:
                    setattr(n, attr, options[int(rng.integers(len(options)))])


def add_node(g: Genome, cfg: NEATConfig, rng: np.random.Generator, tracker: InnovationTracker
             ) -> None:
    """Split a random enabled gene a -> b into a -> new (weight 1) and new -> b (old weight)."""
    enabled = [c for c in g.conns.values() if c.enabled]
    if not enabled:
        if cfg.surer:
            add_connection(g, cfg, rng, tracker)
        return
    c = enabled[int(rng.integers(len(enabled)))]
    node, inn_in, inn_out = tracker.split(c.innovation)
    if node in g.nodes:  # this genome already split the same gene this generation: fresh ids
        node = tracker.new_node_id()
        inn_in, inn_out = tracker.add_connection(c.inp, node), tracker.add_connection(node, c.out)
    c.enabled = False
    g.nodes[node] = new_node(node, cfg, rng, bias=0.0)
    g.conns[(c.inp, node)] = ConnectionGene(c.inp, node, 1.0, True, inn_in)
    g.conns[(node, c.out)] = ConnectionGene(node, c.out, c.weight, True, inn_out)


def add_connection(g: Genome, cfg: NEATConfig, rng: np.random.Generator,
                   tracker: InnovationTracker) -> None:
    """Add a new connection drawn uniformly among all pairs that are new and keep the net acyclic.

    Sources are inputs and hidden nodes, targets hidden and output nodes (neat-python's rule).
    Stanley's code tries random pairs until one is valid; drawing among the valid ones is that
    search run to the end. With none left, `structural_mutation_surer` re-enables a disabled gene.
    """
    hidden = g.hidden_keys()
    sources = g.input_keys + hidden
    targets = hidden + g.output_keys
    succ: dict[int, list[int]] = {}
    for i, o in g.conns:
        succ.setdefault(i, []).append(o)
    reach: dict[int, set[int]] = {}

    def descendants(n: int) -> set[int]:
        if n not in reach:
            seen, stack = {n}, [n]
            while stack:
                m = stack.pop()
                for k in succ.get(m, ()):
                    if k not in seen:
                        seen.add(k)
                        stack.append(k)
            reach[n] = seen
        return reach[n]

    candidates = [(a, b) for b in targets for a in sources
                  if (a, b) not in g.conns and a not in descendants(b)]
    if not candidates:
        if cfg.surer:
            off = [c for c in g.conns.values() if not c.enabled]
            if off:
                off[int(rng.integers(len(off)))].enabled = True
        return
    a, b = candidates[int(rng.integers(len(candidates)))]
    g.conns[(a, b)] = ConnectionGene(a, b, init_float(cfg, "weight", rng), True,
                                     tracker.add_connection(a, b))


def delete_node(g: Genome, cfg: NEATConfig, rng: np.random.Generator,
                tracker: InnovationTracker) -> None:
    """Remove a random hidden node and every connection touching it."""
    hidden = g.hidden_keys()
    if not hidden:
        return
    k = hidden[int(rng.integers(len(hidden)))]
    for key in [key for key in g.conns if k in key]:
        del g.conns[key]
    del g.nodes[k]


def delete_connection(g: Genome, cfg: NEATConfig, rng: np.random.Generator,
                      tracker: InnovationTracker) -> None:
    """Remove a random connection gene."""
    if g.conns:
        keys = list(g.conns)
        del g.conns[keys[int(rng.integers(len(keys)))]]


# ---------------------------------------------------------------- crossover

def crossover(p1: Genome, p2: Genome, key: int, cfg: NEATConfig, rng: np.random.Generator
              ) -> Genome:
    """Child of `p1` (the fitter parent) and `p2`, genes aligned by innovation number.

    Matching genes come from either parent 50/50; disjoint and excess genes from p1 only, so
    the child's topology is p1's (hence acyclic). A gene disabled in either parent is disabled
    in the child with probability `crossover_disable_prob`, enabled otherwise. Node genes are
    p1's, each homologous node taken from either parent 50/50.
    """
    child = Genome(key, p1.num_inputs, p1.num_outputs)
    by_inn = {c.innovation: c for c in p2.conns.values()}
    p_dis = cfg.crossover_disable_prob
    for k, c1 in p1.conns.items():
        c2 = by_inn.get(c1.innovation)
        if c2 is not None and c2.inp == c1.inp and c2.out == c1.out:
            src = c1 if rng.random() < 0.5 else c2
            enabled = c1.enabled and c2.enabled
        else:
            src = c1
            enabled = c1.enabled
        if not enabled:
            enabled = not (rng.random() < p_dis)
        child.conns[k] = ConnectionGene(c1.inp, c1.out, src.weight, enabled, c1.innovation)
    for k, n1 in p1.nodes.items():
        n2 = p2.nodes.get(k)
        child.nodes[k] = (n1 if n2 is None or rng.random() < 0.5 else n2).copy()
    return child


def fitter_first(a: Genome, b: Genome, rng: np.random.Generator) -> tuple[Genome, Genome]:
    """Order two parents fitter first; on a tie the one with fewer genes (as Stanley's code),
    then a coin flip."""
    if a.fitness != b.fitness:
        return (a, b) if a.fitness > b.fitness else (b, a)
    if len(a.conns) != len(b.conns):
        return (a, b) if len(a.conns) < len(b.conns) else (b, a)
    return (a, b) if rng.random() < 0.5 else (b, a)


# ---------------------------------------------------------------- compatibility distance

def distance(g1: Genome, g2: Genome, cfg: NEATConfig) -> float:
    """Compatibility distance by `cfg.compatibility_formula`."""
    if cfg.compatibility_formula == "stanley":
        return distance_stanley(g1, g2, cfg)
    return distance_neat_python(g1, g2, cfg)


def distance_stanley(g1: Genome, g2: Genome, cfg: NEATConfig) -> float:
    """delta = c1*E/N + c2*D/N + c3*W over connection genes aligned by innovation (eq. 1).

    N is the gene count of the larger genome, or 1 when that is below
    `compatibility_small_genome`; W is the mean |weight difference| of matching genes.
    """
    w1 = {c.innovation: c.weight for c in g1.conns.values()}
    w2 = {c.innovation: c.weight for c in g2.conns.values()}
    if not w1 and not w2:
        return 0.0
    common = w1.keys() & w2.keys()
    m1 = max(w1) if w1 else 0
    m2 = max(w2) if w2 else 0
    lim = min(m1, m2)
    excess = disjoint = 0
    for inn in w1.keys() ^ w2.keys():
        if inn > lim:
            excess += 1
        else:
            disjoint += 1
    wbar = (sum(abs(w1[i] - w2[i]) for i in common) / len(common)) if common else 0.0
    n = max(len(w1), len(w2))
    if n < cfg.compatibility_small_genome:
        n = 1
    c2 = cfg.compatibility_disjoint_coefficient
    c1 = cfg.compatibility_excess_coefficient
    if c1 is None:
        c1 = c2
    return (c1 * excess + c2 * disjoint) / n + cfg.compatibility_weight_coefficient * wbar


def distance_neat_python(g1: Genome, g2: Genome, cfg: NEATConfig) -> float:
    """neat-python's form: node part + connection part, genes matched by key, each part
    (c_w * sum of homologous differences + c_d * disjoint count) / larger gene count."""
    cd, cw = cfg.compatibility_disjoint_coefficient, cfg.compatibility_weight_coefficient
    d = 0.0
    n1, n2 = g1.nodes, g2.nodes
    if n1 or n2:
        common = n1.keys() & n2.keys()
        s = 0.0
        for k in common:
            a, b = n1[k], n2[k]
            s += abs(a.bias - b.bias) + abs(a.response - b.response)
            if a.activation != b.activation:
                s += 1.0
            if a.aggregation != b.aggregation:
                s += 1.0
        dis = len(n1) + len(n2) - 2 * len(common)
        d += (cw * s + cd * dis) / max(len(n1), len(n2))
    c1, c2 = g1.conns, g2.conns
    if c1 or c2:
        common = c1.keys() & c2.keys()
        s = 0.0
        for k in common:
            a, b = c1[k], c2[k]
            s += abs(a.weight - b.weight)
            if a.enabled != b.enabled:
                s += 1.0
        dis = len(c1) + len(c2) - 2 * len(common)
        d += (cw * s + cd * dis) / max(len(c1), len(c2))
    return d
