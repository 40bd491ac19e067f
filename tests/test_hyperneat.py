"""HyperNEAT: substrate geometry, expression against hand computations, the authors' quirks,
all-voxel evaluation against a per-voxel loop, the decoder and the optimiser."""
import math

import numpy as np
import pytest

from evolution.decoders import make_decoder, query_grid
from evolution.hyperneat.expression import (Expresser, ExpressionOptions, authors_wiring,
                                            scale_biases, scale_weights)
from evolution.hyperneat.optimizer import HyperNEAT, HyperNEATConfig
from evolution.hyperneat.substrate import load_substrate, substrate_from_dict
from evolution.neat.optimizer import NEAT, genome_from_dict
from evolution.registry import DECODERS, DICTIONARIES, OPTIMIZERS
from taichi_softbot.dataconf import from_dict
from taichi_softbot.errors import ConfigError


def linear_cppn(X):
    """A hand CPPN: 0.1 x1 + 0.2 y1 + 0.3 x2 + 0.4 y2 (values worked out by hand below)."""
    return (X @ np.array([0.1, 0.2, 0.3, 0.4]))[:, None]


def wavy_cppn(X):
    """A nonlinear CPPN with weights of both signs, some pruned, some saturated."""
    x1, y1, x2, y2 = X.T
    return (1.3 * np.sin(1.7 * x1 + 0.9 * y1 - 1.1 * x2 + 0.6 * y2 + 0.3)
            * np.cos(0.4 * x2 - 0.8 * y1))[:, None]


def weight(net, sub, src, dst):
    c = [tuple(r) for r in sub.coords]
    return net.W[c.index(src), c.index(dst)], net.E[c.index(src), c.index(dst)]


def bias(net, sub, xy):
    return net.bias[[tuple(r) for r in sub.coords].index(xy)]


# ------------------------------------------------------------------ substrate

def test_paper_substrate_geometry_and_link_count():
    s = load_substrate("paper")
    assert s.dimension == 2 and s.cppn_inputs == 4
    assert [len(l.neurons) for l in s.layers] == [4, 5, 3, 5, 1]
    assert s.num_hidden == 13
    np.testing.assert_array_equal(s.coords[:4], [[-1, -1], [-0.5, -1], [0.5, -1], [1, -1]])
    np.testing.assert_array_equal(s.coords[4:9, 0], [-2, -1, 0, 1, 2])
    np.testing.assert_array_equal(s.coords[9:12], [[-1, 1], [0, 1], [1, 1]])
    np.testing.assert_array_equal(s.coords[12:17, 1], [2] * 5)
    np.testing.assert_array_equal(s.coords[17], [0, 3])
    # each layer from all earlier ones: 4*5 + (4+5)*3 + (4+5+3)*5 + (4+13)*1
    assert s.num_links == 20 + 27 + 60 + 17 == 124
    assert [len(x) for x in s.sources] == [0, 4, 9, 12, 17]
    src, dst = s.link_pairs
    assert np.all(s.coords[src][:, 1] < s.coords[dst][:, 1])       # all links go up in y
    assert len(set(zip(src.tolist(), dst.tolist()))) == 124          # no duplicate


def test_paper3d_substrate():
    s = load_substrate("paper3d")
    assert s.dimension == 3 and s.cppn_inputs == 6 and s.num_hidden == 13 and s.num_links == 124
    net = Expresser(ExpressionOptions(substrate="paper3d")).express(
        lambda X: np.tanh(X @ np.linspace(-1, 1, 6))[:, None])
    grid = query_grid([_sam()])
    assert net.activate(grid).shape == (1280, 1)


def test_explicit_links_and_path_loading(tmp_path):
    data = {"name": "tiny", "inputs": ["x", "material"],
            "layers": [{"name": "in", "neurons": [[-1, 0], [1, 0]]},
                       {"name": "h", "neurons": [[0, 1]]},
                       {"name": "out", "neurons": [[0, 2]]}],
            "links": {"h": ["in"], "out": ["h"]}}
    s = substrate_from_dict(data)
    assert s.num_links == 2 + 1 and s.num_hidden == 1
    import yaml
    p = tmp_path / "tiny.yaml"
    p.write_text(yaml.safe_dump(data))
    assert load_substrate(str(p)).num_links == 3


BAD = [
    ({"layers": []}, "at least 2 layers"),
    ({"layers": [{"name": "in", "neurons": [[0, 0]]}]}, "at least 2 layers"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "out", "neurons": [[0, 1, 2]]}]}, "coordinates"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "out", "neurons": []}]}, "no neurons"),
    ({"inputs": ["x", "q"], "layers": [{"name": "in", "neurons": [[0, 0], [1, 0]]},
                                       {"name": "out", "neurons": [[0, 1]]}]}, "input 'q'"),
    ({"inputs": ["x", "y"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                       {"name": "out", "neurons": [[0, 1]]}]}, "2 inputs named"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "out", "neurons": [[0, 0]]}]}, "two neurons at"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "in", "neurons": [[0, 1]]}]}, "used twice"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "h", "neurons": [[0, 1]]},
                                  {"name": "out", "neurons": [[0, 2]]}],
      "links": {"h": ["out"], "out": ["h"]}}, "feed-forward"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "out", "neurons": [[0, 2]]}],
      "links": {"out": ["nowhere"]}}, "unknown layer 'nowhere'"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "h", "neurons": [[0, 1]]},
                                  {"name": "out", "neurons": [[0, 2]]}],
      "links": {"out": ["in"]}}, "'h' receives no links"),
    ({"inputs": ["x"], "layers": [{"name": "in", "neurons": [[0, 0]]},
                                  {"name": "out", "neurons": [[0, 2]]}],
      "links": "everything"}, "links 'everything'"),
    ({"layer": []}, "unknown key 'substrate.layer'"),
    ({"layers": [{"name": "in", "neurons": [["a", 0]]}]}, "expected a number"),
]


@pytest.mark.parametrize("data, words", BAD)
def test_bad_substrate_is_a_one_line_error(data, words):
    with pytest.raises(ConfigError) as e:
        substrate_from_dict(dict(data, name="bad"))
    msg = str(e.value)
    assert words in msg and "\n" not in msg


def test_bad_substrate_files_are_one_line_errors(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("layers: [\n")
    with pytest.raises(ConfigError, match="malformed YAML") as e:
        load_substrate(str(p))
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    q = tmp_path / "short.yaml"
    q.write_text("inputs: [x]\nlayers:\n  - {name: in, neurons: [[0, 0]]}\n")
    with pytest.raises(ConfigError, match="at least 2 layers") as e:
        load_substrate(str(q))
    assert str(q) in str(e.value)
    with pytest.raises(ConfigError, match="unknown substrate 'nope'.*paper"):
        load_substrate("nope")
    with pytest.raises(ConfigError, match="not found"):
        load_substrate(str(tmp_path / "missing.yaml"))
    with pytest.raises(ConfigError, match="^algorithm.substrate: unknown substrate 'nope'"):
        from_dict(HyperNEATConfig, {"substrate": "nope"}, prefix="algorithm.")


# ------------------------------------------------------------------ expression

def test_scaling_rules_by_hand():
    raw = np.array([-1.5, -1.0, -0.6, -0.2, 0.0, 0.1, 0.2, 0.6, 1.0, 2.0, np.nan, np.inf])
    w, keep = scale_weights(raw, 0.2, 3.0, "none")
    # sign(w) * 3 * (min(|w|, 1) - 0.2) / 0.8
    np.testing.assert_allclose(w, [-3, -3, -1.5, 0, 0, 0, 0, 1.5, 3, 3, 0, 3], atol=1e-12)
    np.testing.assert_array_equal(keep, [1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 1])
    w, keep = scale_weights(raw, 0.2, 3.0, "authors")
    # +-3 above 1 in magnitude, else 3 w; |w| <= 0.2 pruned
    np.testing.assert_allclose(w, [-3, -3, -1.8, 0, 0, 0, 0, 1.8, 3, 3, 0, 3], atol=1e-12)
    np.testing.assert_array_equal(keep, [1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 1])
    b = np.array([-5.0, -3.0, -1.5, -0.5, 0.0, 0.5, 2.0, 4.0])
    np.testing.assert_allclose(scale_biases(b, 3.0, "none"), [-3, -3, -3, -1.5, 0, 1.5, 3, 3])
    # authors: clipped to +-3 only beyond +-3, multiplied by 3 otherwise (so up to +-9)
    np.testing.assert_allclose(scale_biases(b, 3.0, "authors"), [-3, -9, -4.5, -1.5, 0, 1.5, 6, 3])


def test_expressed_weights_biases_and_pruning_by_hand():
    ex = Expresser(ExpressionOptions())
    sub, net = ex.substrate, ex.express(linear_cppn)
    # (-1,-1) -> (-2,0): raw -0.1 - 0.2 - 0.6 + 0 = -0.9 -> -3 * 0.7 / 0.8 = -2.625
    assert weight(net, sub, (-1, -1), (-2, 0)) == (pytest.approx(-2.625), True)
    # (0.5,-1) -> (0,3): raw 0.05 - 0.2 + 0 + 1.2 = 1.05 -> saturated 3
    assert weight(net, sub, (0.5, -1), (0, 3)) == (pytest.approx(3.0), True)
    # (-0.5,-1) -> (1,0): raw -0.05 - 0.2 + 0.3 = 0.05 -> pruned
    assert weight(net, sub, (-0.5, -1), (1, 0)) == (0.0, False)
    # (1,-1) -> (2,0): raw 0.1 - 0.2 + 0.6 = 0.5 -> 3 * 0.3 / 0.8 = 1.125
    assert weight(net, sub, (1, -1), (2, 0)) == (pytest.approx(1.125), True)
    # (-2,0) -> (-1,1): raw -0.2 + 0 - 0.3 + 0.4 = -0.1 -> pruned
    assert weight(net, sub, (-2, 0), (-1, 1)) == (0.0, False)
    # biases at (x, y, 0, 0): (2,0) -> 0.2 -> 0.6; (0,3) -> 0.6 -> 1.8; (-1,2) -> 0.3 -> 0.9
    assert bias(net, sub, (2, 0)) == pytest.approx(0.6)
    assert bias(net, sub, (0, 3)) == pytest.approx(1.8)
    assert bias(net, sub, (-1, 2)) == pytest.approx(0.9)
    assert np.all(net.bias[:4] == 0)                      # inputs have no bias
    # links that were never potential links (e.g. output -> input) stay absent
    assert not net.E[17].any() and not net.E[:, :4].any()


def test_authors_quirks_by_hand():
    ex = Expresser(ExpressionOptions(quirks="authors"))
    sub, net = ex.substrate, ex.express(linear_cppn)
    # the neuron at (1,-1) does not exist; (0.5,-1) is fed the material
    np.testing.assert_array_equal(sub.coords[:3], [[-1, -1], [-0.5, -1], [0.5, -1]])
    assert sub.inputs == ["x", "y", "material"]
    assert sub.num_links == 3 * 5 + 8 * 3 + 11 * 5 + 16 == 110
    assert (1.0, -1.0) not in [tuple(r) for r in sub.coords]
    # (-1,-1) -> (-2,0): raw -0.9 -> 3 * -0.9 = -2.7 (no rescaling from the threshold)
    assert weight(net, sub, (-1, -1), (-2, 0)) == (pytest.approx(-2.7), True)
    assert weight(net, sub, (0.5, -1), (0, 3)) == (pytest.approx(3.0), True)      # 1.05 > 1
    assert weight(net, sub, (-0.5, -1), (1, 0)) == (0.0, False)                 # 0.05 pruned
    # bias at (x, x, 0, 0): (2,0) -> 0.1*2 + 0.2*2 = 0.6 -> 1.8; (0,3) -> 0 -> 0;
    # (-1,2) -> 0.1*-1 + 0.2*-1 = -0.3 -> -0.9
    assert bias(net, sub, (2, 0)) == pytest.approx(1.8)
    assert bias(net, sub, (0, 3)) == pytest.approx(0.0)
    assert bias(net, sub, (-1, 2)) == pytest.approx(-0.9)
    assert net.activation_names == ("relu", "relu")


def test_one_vectorised_cppn_call():
    calls = []

    def cppn(X):
        calls.append(X.copy())
        return wavy_cppn(X)

    Expresser(ExpressionOptions()).express(cppn)
    assert len(calls) == 1 and calls[0].shape == (124 + 14, 4)
    # first the 124 links (source then target coordinates), then the 14 biases at (x, y, 0, 0)
    s = load_substrate("paper")
    src, dst = s.link_pairs
    np.testing.assert_array_equal(calls[0][:124], np.hstack([s.coords[src], s.coords[dst]]))
    np.testing.assert_array_equal(calls[0][124:], np.hstack([s.coords[4:], np.zeros((14, 2))]))


def test_threshold_is_inclusive():
    for quirks, n in (("none", 124), ("authors", 110)):
        ex = Expresser(ExpressionOptions(quirks=quirks))
        assert ex.express(lambda X: np.full((len(X), 1), 0.2)).stats()["connections"] == 0
        assert ex.express(lambda X: np.full((len(X), 1), -0.2000001)).stats()["connections"] == n


def _sam():
    from taichi_softbot import load_morphology
    return load_morphology("catheter_2")


def reference_offsets_clean(cppn, substrate, X):
    """Per-voxel loop, one neuron at a time, with scalar CPPN queries (independent of the
    vectorised code): the paper's expression with the documented clean scaling."""
    c = [tuple(map(float, r)) for r in substrate.coords]
    n_in = len(substrate.layers[0].neurons)
    layer_of = [li for li, l in enumerate(substrate.layers) for _ in l.neurons]
    q = lambda a, b: float(np.asarray(cppn(np.array([list(a) + list(b)])))[0, 0])
    incoming = {}
    for d in range(n_in, len(c)):
        links = []
        for s in range(d):
            if layer_of[s] < layer_of[d]:
                w = q(c[s], c[d])
                if abs(w) > 0.2:
                    links.append((s, math.copysign(3 * (min(abs(w), 1) - 0.2) / 0.8, w)))
        b = 3 * min(max(q(c[d], (0.0, 0.0)), -1.0), 1.0)
        incoming[d] = (links, b)
    col = {"x": 0, "y": 1, "z": 2, "material": 3}
    out = []
    for row in X:
        v = {i: row[col[name]] for i, name in enumerate(substrate.inputs)}
        for d in range(n_in, len(c)):
            links, b = incoming[d]
            z = b + sum(v[s] * w for s, w in links)
            v[d] = z if d == len(c) - 1 else max(z, 0.0)       # identity output, ReLU hidden
        out.append(v[len(c) - 1])
    return np.array(out)


def reference_offsets_authors(cppn, X):
    """Per-voxel loop in the manner of the authors' code: an input list that names the third
    input neuron twice (ids -1, -2, -3, -3), id-keyed link tables, bias at (x, x, 0, 0), their
    if/elif scaling chain, ReLU everywhere."""
    q = lambda *p: float(np.asarray(cppn(np.array([p])))[0, 0])
    inputs = [(-1, (-1.0, -1.0)), (-2, (-0.5, -1.0)), (-3, (0.5, -1.0)), (-3, (0.5, -1.0))]
    hidden, nid = [], 1
    for y, (lo, hi) in enumerate([(-2, 2), (-1, 1), (-2, 2)]):
        hidden.append([(nid + k, (float(x), float(y))) for k, x in enumerate(range(lo, hi + 1))])
        nid += hi - lo + 1
    order = [(h, [n for layer in hidden[:i] for n in layer]) for i, layer in enumerate(hidden)
             for h in layer] + [((0, (0.0, 3.0)), [n for layer in hidden for n in layer])]
    evals = []
    for (nid, (x, y)), earlier in order:
        table = dict(inputs)
        table.update(dict(earlier))
        links = []
        for k, (sx, sy) in table.items():
            w = q(sx, sy, x, y)
            if -0.2 <= w <= 0.2:
                continue
            links.append((k, 3.0 if w > 1 else -3.0 if w < -1 else 3.0 * w))
        b = q(x, x, 0.0, 0.0)
        b = -3.0 if b < -3 else 3.0 if b > 3 else 3.0 * b
        evals.append((nid, links, b))
    out = []
    for row in X:
        values = {}
        for (k, _), v in zip(inputs, row):
            values[k] = v
        for nid, links, b in evals:
            values[nid] = max(b + sum(values[k] * w for k, w in links), 0.0)
        out.append(values[0])
    return np.array(out)


@pytest.mark.parametrize("gain", [1.0, 2.5])      # 2.5: raw biases and weights beyond 1
@pytest.mark.parametrize("quirks", ["none", "authors"])
def test_all_voxels_at_once_equals_per_voxel_loop(quirks, gain):
    X = query_grid([_sam()])
    rows = np.random.default_rng(3).choice(len(X), size=160, replace=False)
    cppn = lambda Q: gain * wavy_cppn(Q)
    net = Expresser(ExpressionOptions(quirks=quirks)).express(cppn)
    fast = net.activate(X)[:, 0]
    if quirks == "none":
        ref = reference_offsets_clean(cppn, load_substrate("paper"), X[rows])
    else:
        ref = reference_offsets_authors(cppn, X[rows])
    np.testing.assert_allclose(fast[rows], ref, rtol=1e-12, atol=1e-12)
    assert np.ptp(fast) > 0.1                # a non-trivial network


def test_quirks_lose_z_and_clip_offsets_at_zero():
    X = query_grid([_sam()])
    clean = Expresser(ExpressionOptions()).express(wavy_cppn).activate(X)[:, 0]
    quirk = Expresser(ExpressionOptions(quirks="authors")).express(wavy_cppn).activate(X)[:, 0]
    shape = (20, 8, 8)
    q3, c3 = quirk.reshape(shape), clean.reshape(shape)
    mat = _sam().materials.astype(float)
    # authors: the output depends on (x, y, material) only: equal materials at equal (x, y)
    # give equal offsets whatever z is
    for x in range(20):
        for y in range(8):
            for m in np.unique(mat[x, y]):
                zs = mat[x, y] == m
                assert np.ptp(q3[x, y, zs]) == 0.0
    assert any(np.ptp(c3[x, y, mat[x, y] == mat[x, y, 0]]) > 1e-6
               for x in range(20) for y in range(8))   # the clean substrate sees z
    assert quirk.min() >= 0.0 and clean.min() < 0.0      # ReLU output vs identity output


def test_output_activation_option():
    X = query_grid([_sam()])
    ex = Expresser(ExpressionOptions(output_activation="relu"))
    assert ex.express(wavy_cppn).activate(X).min() >= 0.0
    ex = Expresser(ExpressionOptions(quirks="authors", output_activation="identity"))
    assert ex.express(wavy_cppn).activation_names == ("relu", "identity")
    with pytest.raises(ConfigError, match="unknown activation function 'nope'"):
        from_dict(ExpressionOptions, {"activation": "nope"})
    with pytest.raises(ConfigError, match="2-D"):
        authors_wiring(load_substrate("paper3d"))


def test_expressed_stats_by_hand():
    def cppn(X):
        x1, y1, x2, y2 = X.T
        on = ((y1 == -1) & (x2 == 0) & (y2 == 0)             # inputs -> hidden_1 (0,0)
              | (x1 == 0) & (y1 == 0) & (y2 == 3)            # hidden_1 (0,0) -> output
              | (y1 == -1) & (x2 == -1) & (y2 == 1)          # inputs -> hidden_2 (-1,1): dead end
              | (x1 == 2) & (y1 == 2) & (y2 == 3))           # hidden_3 (2,2) -> output: unfed
        return np.where(on, 0.9, 0.05)[:, None]

    st = Expresser(ExpressionOptions()).express(cppn).stats()
    assert st == {"connections": 4 + 1 + 4 + 1, "hidden": 1, "hidden_fed": 2,
                  "hidden_total": 13, "connections_used": 5}
    st = Expresser(ExpressionOptions(quirks="authors")).express(cppn).stats()
    assert st["connections"] == 3 + 1 + 3 + 1 and st["hidden"] == 1


# ------------------------------------------------------------------ decoder and optimiser

class HandOptimizer:
    name = "hand"

    def __init__(self, cppn, **options):
        self.expresser = Expresser(ExpressionOptions(**options))
        self.cppn = cppn

    def network(self, genome):
        return self.expresser.express(lambda X: self.cppn(X) * genome)


def test_decoder_clamps_and_matches_the_network(authors):
    dec = make_decoder("hyperneat", (20, 8, 8), {})
    assert DECODERS.get("hyperneat") is type(dec)
    opt = HandOptimizer(lambda X: 40.0 * wavy_cppn(X))      # big weights: offsets beyond 2 pi
    phases = dec.decode([1.0, -0.5], authors, opt)
    assert phases.shape == (2, 3, 20, 8, 8)
    assert np.abs(phases).max() == pytest.approx(2 * math.pi)
    for m, sam in enumerate(authors):
        raw = opt.network(1.0).activate(query_grid([sam]))[:, 0].reshape(20, 8, 8)
        np.testing.assert_array_equal(phases[0, m], np.clip(raw, -2 * math.pi, 2 * math.pi))
    with pytest.raises(ConfigError, match="needs an algorithm that expresses"):
        dec.decode([1.0], authors, object())
    neat = NEAT(None, np.random.default_rng(0), activation_options=["identity"])
    with pytest.raises(ConfigError, match="got 'neat'"):     # a plain CPPN is not a substrate
        dec.decode(neat.ask()[:1], authors, neat)
    with pytest.raises(ConfigError, match="unknown key"):
        make_decoder("hyperneat", (20, 8, 8), {"threshold": 0.3})


def test_hand_built_neat_genome_paints_the_substrate(rng):
    """CPPN = identity(0.1 + 0.5 x1 - 0.25 y1 + 0.2 x2 + 0.1 y2), a hand-built NEAT genome."""
    d = {"key": 0, "num_inputs": 4, "num_outputs": 1,
         "nodes": [{"key": 0, "activation": "identity", "aggregation": "sum", "bias": 0.1,
                    "response": 1.0}],
         "connections": [{"in": -i - 1, "out": 0, "weight": w, "enabled": True, "innovation": i}
                         for i, w in enumerate([0.5, -0.25, 0.2, 0.1])]}
    g = genome_from_dict(d)
    opt = HyperNEAT(HyperNEATConfig(), rng, activation_options=DICTIONARIES.get("fd"))
    net, sub = opt.network(g), opt.substrate
    # (-1,-1) -> (0,3): 0.1 - 0.5 + 0.25 + 0 + 0.3 = 0.15 -> pruned
    assert weight(net, sub, (-1, -1), (0, 3)) == (0.0, False)
    # (1,-1) -> (2,0): 0.1 + 0.5 + 0.25 + 0.4 = 1.25 -> 3
    assert weight(net, sub, (1, -1), (2, 0)) == (pytest.approx(3.0), True)
    # (-2,0) -> (-1,2): 0.1 - 1.0 - 0 - 0.2 + 0.2 = -0.9 -> -3 * 0.7 / 0.8 = -2.625
    assert weight(net, sub, (-2, 0), (-1, 2)) == (pytest.approx(-2.625), True)
    # bias of (0,1): 0.1 + 0 - 0.25 = -0.15 -> 3 * -0.15 = -0.45
    assert bias(net, sub, (0, 1)) == pytest.approx(-0.45)
    st = opt.genome_stats(g)
    assert st["cppn_nodes"] == 1 and st["cppn_connections"] == 4
    assert st["connections"] == net.stats()["connections"] and st["nodes"] == net.stats()["hidden"]
    assert opt.genome_to_dict(g)["substrate"]["links"]


def test_optimizer_contract(rng, authors):
    cls = OPTIMIZERS.get("hyperneat")
    assert cls is HyperNEAT and issubclass(cls, NEAT)
    assert cls.decoder == "hyperneat" and cls.config_class is HyperNEATConfig
    cfg = from_dict(HyperNEATConfig, {"pop_size": 8, "quirks": "authors"}, prefix="algorithm.")
    opt = cls(cfg, rng, num_inputs=4, num_outputs=1, activation_options=DICTIONARIES.get("rd"))
    assert opt.config.num_inputs == 4 and opt.config.num_outputs == 1
    dec = make_decoder("hyperneat", (20, 8, 8), {})
    for _ in range(3):
        genomes = opt.ask()
        phases = dec.decode(genomes, authors[:1], opt)
        assert phases.shape == (8, 1, 20, 8, 8) and phases.min() >= 0.0   # authors: ReLU output
        opt.tell(phases.mean(axis=(1, 2, 3, 4)))
    assert opt.best[1] > -math.inf
    st = opt.genome_stats(opt.best[0])
    assert set(st) >= {"nodes", "connections", "cppn_nodes", "cppn_connections"}
    assert 0 <= st["nodes"] <= 13 and 0 <= st["connections"] <= 110
    opt3 = cls(HyperNEATConfig(pop_size=4, substrate="paper3d"), rng,
               activation_options=DICTIONARIES.get("fd"))
    assert opt3.config.num_inputs == 6
    # the cppn decoder also queries what network() returns: the same phases
    genomes = opt.ask()[:2]
    via_cppn = make_decoder("cppn", (20, 8, 8), {}).decode(genomes, authors, opt)
    np.testing.assert_array_equal(via_cppn, dec.decode(genomes, authors, opt))
    with pytest.raises(ConfigError, match="2-D"):
        from_dict(HyperNEATConfig, {"substrate": "paper3d", "quirks": "authors"})
    with pytest.raises(ConfigError, match="weight_range"):
        from_dict(HyperNEATConfig, {"weight_range": 0})


def test_state_restore_continues_identically():
    def run(opt, k):
        out = []
        for _ in range(k):
            g = opt.ask()
            f = [float(opt.network(x).activate(np.array([[3.0, 4.0, 5.0, 3.0]]))[0, 0]) for x in g]
            out.append(f)
            opt.tell(f)
        return out

    import copy
    rng = np.random.default_rng(5)
    opt = HyperNEAT(HyperNEATConfig(pop_size=10), rng, activation_options=DICTIONARIES.get("fd"))
    run(opt, 2)
    state, rs = opt.state_dict(), copy.deepcopy(rng.bit_generator.state)
    a = run(opt, 3)
    rng2 = np.random.default_rng(0)
    opt2 = HyperNEAT(HyperNEATConfig(pop_size=10), rng2, activation_options=DICTIONARIES.get("fd"))
    opt2.load_state_dict(state)
    rng2.bit_generator.state = rs
    assert run(opt2, 3) == a
