"""Feed-forward CPPN evaluated at all query points at once (numpy).

`FeedForwardCPPN.from_genome(genome)` keeps the nodes an output depends on (as neat-python's
FeedForwardNetwork does), orders them topologically, and `activate(X)` makes one pass over
them: each node gathers its inputs' value rows into a [k, N] matrix, aggregates it along the
input axis and applies its activation. Inputs are summed in the genome's connection order, so
results equal a per-point evaluation (and neat-python's, whose list sum runs in the same order)
bit for bit. Non-finite intermediate values (e.g. a product of huge numbers) are replaced by
+-1e300 (NaN by 0) before the activation, so the output is always finite.
"""
from __future__ import annotations

import numpy as np

from taichi_softbot.errors import SoftbotError

from ..activations import BIG
from ..registry import ACTIVATIONS


def _agg_sum(m):
    return m.sum(axis=0)


def _agg_product(m):
    return m.prod(axis=0)


def _agg_max(m):
    return m.max(axis=0)


def _agg_min(m):
    return m.min(axis=0)


def _agg_mean(m):
    return m.sum(axis=0) / m.shape[0]


def _agg_median(m):
    k = m.shape[0]
    s = np.sort(m, axis=0)
    if k % 2 == 1:
        return s[k // 2]
    return (s[k // 2 - 1] + s[k // 2]) / 2.0


def _agg_maxabs(m):
    j = np.argmax(np.abs(m), axis=0)
    return np.take_along_axis(m, j[None, :], axis=0)[0]


#: Aggregations over a [k, N] matrix of weighted inputs (k >= 1) -> [N].
AGGREGATIONS = {"sum": _agg_sum, "product": _agg_product, "max": _agg_max, "min": _agg_min,
                "mean": _agg_mean, "median": _agg_median, "maxabs": _agg_maxabs}
#: Value of an aggregation over no inputs (neat-python: product 1, the others 0).
EMPTY_AGGREGATION = {"product": 1.0}


def required_nodes(genome) -> set[int]:
    """Hidden/output nodes an output depends on through enabled connections (outputs included)."""
    inputs = set(genome.input_keys)
    preds: dict[int, list[int]] = {}
    for c in genome.conns.values():
        if c.enabled:
            preds.setdefault(c.out, []).append(c.inp)
    req = set(genome.output_keys)
    stack = list(req)
    while stack:
        n = stack.pop()
        for p in preds.get(n, ()):
            if p not in inputs and p not in req:
                req.add(p)
                stack.append(p)
    return req


class FeedForwardCPPN:
    """A compiled CPPN: `activate(X[N, num_inputs]) -> [N, num_outputs]`."""

    def __init__(self, num_inputs: int, num_outputs: int, steps: list, out_rows: np.ndarray,
                 n_rows: int):
        self.num_inputs = num_inputs
        self.num_outputs = num_outputs
        self.steps = steps   # (row, input rows, weights, aggregation, activation, bias, response)
        self.out_rows = out_rows
        self.n_rows = n_rows

    @classmethod
    def from_genome(cls, genome, config=None) -> "FeedForwardCPPN":
        """Compile `genome` (an evolution.neat Genome); `config` is accepted for symmetry."""
        req = required_nodes(genome)
        inputs = genome.input_keys
        incoming: dict[int, list] = {n: [] for n in req}
        for c in genome.conns.values():     # genome order = summation order
            if c.enabled and c.out in req:
                incoming[c.out].append(c)
        # Kahn's algorithm over the required nodes (inputs are ready from the start)
        row = {k: i for i, k in enumerate(inputs)}
        pending = {n: sum(1 for c in incoming[n] if c.inp not in row) for n in req}
        users: dict[int, list[int]] = {}
        for n in req:
            for c in incoming[n]:
                if c.inp not in row:
                    users.setdefault(c.inp, []).append(n)
        ready = sorted(n for n in req if pending[n] == 0)
        order = []
        while ready:
            n = ready.pop(0)
            order.append(n)
            for u in users.get(n, ()):
                pending[u] -= 1
                if pending[u] == 0:
                    ready.append(u)
        if len(order) != len(req):
            raise SoftbotError(f"genome {getattr(genome, 'key', '?')} has a cycle; "
                               "only feed-forward CPPNs can be compiled")
        for n in order:
            row[n] = len(row)
        steps = []
        for n in order:
            ng = genome.nodes[n]
            if ng.aggregation not in AGGREGATIONS:
                raise SoftbotError(f"unknown aggregation '{ng.aggregation}'; known: "
                                   f"{', '.join(AGGREGATIONS)}")
            src = np.array([row[c.inp] for c in incoming[n]], dtype=np.intp)
            w = np.array([c.weight for c in incoming[n]], dtype=np.float64)
            steps.append((row[n], src, w[:, None], ng.aggregation, ACTIVATIONS.get(ng.activation),
                          float(ng.bias), float(ng.response)))
        out_rows = np.array([row[k] for k in genome.output_keys], dtype=np.intp)
        return cls(genome.num_inputs, genome.num_outputs, steps, out_rows, len(row))

    def activate(self, X) -> np.ndarray:
        """Outputs at every row of X ([N, num_inputs] float64) -> [N, num_outputs]."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.num_inputs:
            raise SoftbotError(f"CPPN inputs must have shape [N, {self.num_inputs}], "
                               f"got {list(X.shape)}")
        n = X.shape[0]
        vals = np.empty((self.n_rows, n), dtype=np.float64)
        vals[:self.num_inputs] = X.T
        with np.errstate(all="ignore"):
            for r, src, w, agg, act, bias, resp in self.steps:
                if len(src) == 0:
                    s = np.full(n, EMPTY_AGGREGATION.get(agg, 0.0))
                elif len(src) == 1:        # every aggregation of one value is that value
                    s = vals[src[0]] * w[0]
                else:
                    s = AGGREGATIONS[agg](vals[src] * w)
                z = bias + resp * s
                if not np.isfinite(z).all():
                    z = np.nan_to_num(z, nan=0.0, posinf=BIG, neginf=-BIG)
                vals[r] = act(z)
        return vals[self.out_rows].T.copy()


def reference_activate(genome, point) -> list[float]:
    """Per-point reference evaluation (plain Python loops, one point): for tests."""
    inputs = genome.input_keys
    values = {k: float(v) for k, v in zip(inputs, point)}
    req = required_nodes(genome)
    remaining = set(req)
    while remaining:
        progressed = False
        for n in sorted(remaining):
            ins = [c for c in genome.conns.values() if c.enabled and c.out == n]
            if all(c.inp in values for c in ins):
                terms = [values[c.inp] * c.weight for c in ins]
                ng = genome.nodes[n]
                if not terms:
                    s = EMPTY_AGGREGATION.get(ng.aggregation, 0.0)
                elif ng.aggregation == "sum":
                    s = 0.0
                    for t in terms:
                        s = s + t
                elif ng.aggregation == "product":
                    s = 1.0
                    for t in terms:
                        s = s * t
                elif ng.aggregation == "mean":
                    s = 0.0
                    for t in terms:
                        s = s + t
                    s = s / len(terms)
                elif ng.aggregation == "max":
                    s = max(terms)
                elif ng.aggregation == "min":
                    s = min(terms)
                elif ng.aggregation == "maxabs":
                    s = max(terms, key=abs)
                else:  # median
                    t = sorted(terms)
                    k = len(t)
                    s = t[k // 2] if k % 2 else (t[k // 2 - 1] + t[k // 2]) / 2.0
                z = ng.bias + ng.response * s
                values[n] = float(ACTIVATIONS.get(ng.activation)(np.array([z]))[0])
                remaining.discard(n)
                progressed = True
        if not progressed:
            raise SoftbotError("genome has a cycle")
    return [values[k] for k in genome.output_keys]
