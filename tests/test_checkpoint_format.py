"""Checkpoints that load no code: the codec, every built-in optimiser's state round trip, resume
equality through the command line, and old pickled checkpoints only behind --allow-pickle."""
import csv
import io
import json
import math
import pickle

import numpy as np
import pytest

from evolution import checkpoint_format as cf
from evolution.neat.genes import ConnectionGene
from evolution.run import main
from evolution.store import TIMING_COLUMNS, RunStore

BUILTIN = ["gradient", "hyperneat", "neat", "neat+gradient", "sga"]


def _doc(data: bytes):
    """(JSON document, arrays) of a checkpoint file, read without the codec."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return json.loads(arrays.pop("__document__").tobytes().decode()), arrays


def _same(a, b):
    """Checkpoint files with the same document and bit-identical arrays."""
    (da, aa), (db, ab) = _doc(a), _doc(b)
    assert da == db
    assert aa.keys() == ab.keys()
    for k in aa:
        assert aa[k].dtype == ab[k].dtype and aa[k].tobytes() == ab[k].tobytes(), k


# -- the codec --------------------------------------------------------------------------------
def test_values_types_and_shared_references_survive_a_round_trip():
    rng = np.random.default_rng(3)
    rng.random(5)
    shared = [1, 2]
    arr = np.arange(6, dtype=np.int16).reshape(2, 3)
    gene = ConnectionGene(-1, 0, 0.25, True, 7)
    state = {"f": [0.1, math.inf, -math.inf, math.nan, -0.0, 1e-300], "i": 2 ** 100,
             "t": (1, "a", None, True), "keys": {(1, 2): "x", 3: "y", "__z": 4},
             "a": arr, "a2": arr, "empty": np.zeros((0, 4)), "np": np.float32(1.5),
             "u": np.uint64(2 ** 63), "b": np.bool_(True), "shared": [shared, shared],
             "rng": rng, "gene": gene, "genes": {7: gene}}
    back = cf.loads(cf.dumps(state))
    assert back["f"][:3] == [0.1, math.inf, -math.inf] and math.isnan(back["f"][3])
    assert math.copysign(1, back["f"][4]) == -1 and back["f"][5] == 1e-300
    assert back["i"] == 2 ** 100 and back["t"] == (1, "a", None, True)
    assert back["keys"] == {(1, 2): "x", 3: "y", "__z": 4}
    assert back["a"].dtype == np.int16 and (back["a"] == arr).all() and back["a"] is back["a2"]
    assert back["empty"].shape == (0, 4)
    assert type(back["np"]) is np.float32 and back["np"] == 1.5
    assert type(back["u"]) is np.uint64 and back["u"] == 2 ** 63 and type(back["b"]) is np.bool_
    assert back["shared"][0] is back["shared"][1] and back["shared"][0] == [1, 2]
    assert back["rng"].random() == rng.random()
    g = back["gene"]
    assert type(g) is ConnectionGene and back["genes"][7] is g
    assert (g.inp, g.out, g.weight, g.enabled, g.innovation) == (-1, 0, 0.25, True, 7)
    _same(cf.dumps(state), cf.dumps(cf.loads(cf.dumps(state))))


def test_an_external_object_is_stored_by_name_and_restored_as_the_live_one():
    live = np.random.default_rng(0)
    data = cf.dumps({"opt": {"rng": live}}, externals={"run.rng": live})
    other = np.random.default_rng(1)
    assert cf.loads(data, externals={"run.rng": other})["opt"]["rng"] is other
    assert cf.loads(data)["opt"]["rng"] is None          # read for counters only


class NotAllowed:
    pass


def test_only_allowlisted_classes_are_written_or_read(tmp_path):
    with pytest.raises(cf.CheckpointFormatError, match="not on the allowlist"):
        cf.dumps({"x": NotAllowed()})
    with pytest.raises(cf.CheckpointFormatError):
        cf.dumps({"f": print})
    # a crafted file naming a class off the allowlist is refused, and nothing is imported
    doc = {"format": cf.FORMAT, "version": cf.FORMAT_VERSION,
           "state": {"__object__": "os:system", "state": {}}}
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(json.dumps(doc).encode(), np.uint8))
    with pytest.raises(cf.CheckpointFormatError, match="not allowed"):
        cf.loads(buf.getvalue())
    doc["version"] = 99
    buf = io.BytesIO()
    np.savez(buf, __document__=np.frombuffer(json.dumps(doc).encode(), np.uint8))
    with pytest.raises(cf.CheckpointFormatError, match="version 99"):
        cf.loads(buf.getvalue())
    for bad in (b"", b"PK\x03\x04junk", pickle.dumps({"a": 1})):
        with pytest.raises(cf.CheckpointFormatError, match="not a checkpoint"):
            cf.loads(bad)


# -- every built-in optimiser, through the command line ---------------------------------------
def _args(algo, small_file, out, generations, preset_file=None):
    a = ["--algo", algo, "--sams", str(small_file), "--seed", "4", "--generations",
         str(generations), "--out", str(out), "--quiet"]
    if preset_file:
        a += ["--preset", str(preset_file)]
    if algo != "gradient":
        a += ["--pop-size", "4"]
    if algo == "neat+gradient":
        a += ["--set", "algorithm.every=1", "--set", "algorithm.steps=2"]
    return a


def _rows(path):
    with open(path / "history.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS}
                for r in csv.DictReader(f)]


def _files(path):
    return {p.relative_to(path).as_posix(): p.read_bytes()
            for p in sorted(path.rglob("*.json"))}


@pytest.mark.parametrize("algo", BUILTIN)
def test_state_round_trips_and_a_resumed_run_ends_as_an_uninterrupted_one(
        algo, small_file, gradient_preset_file, tmp_path):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    # the gradient optimisers on the quick-to-compile short physical preset (conftest.py)
    preset = gradient_preset_file if "gradient" in algo else None
    assert main(_args(algo, small_file, ref, 4, preset)) == 0
    assert main(_args(algo, small_file, cut, 2, preset)) == 0
    # the optimiser state read back writes the same file again (nothing lost or changed)
    data = (cut / "checkpoint.npz").read_bytes()
    live = {"run.rng": np.random.default_rng()}
    _same(data, cf.dumps(cf.loads(data, live), live))
    assert main(["--resume", str(cut), "--generations", "4", "--quiet"]) == 0
    assert _rows(ref) == _rows(cut) and len(_rows(ref)) == 4
    assert _files(ref) == _files(cut)
    _same((ref / "checkpoint.npz").read_bytes(), (cut / "checkpoint.npz").read_bytes())
    assert not (cut / "checkpoint.pkl").exists()


def test_a_pickled_checkpoint_loads_only_with_allow_pickle(small_file, tmp_path, capsys):
    ref, old = tmp_path / "ref", tmp_path / "old"
    assert main(_args("neat", small_file, ref, 3)) == 0
    assert main(_args("neat", small_file, old, 2)) == 0
    state = RunStore(old).read_checkpoint()
    (old / "checkpoint.npz").unlink()               # as a folder of the pickled format
    (old / "checkpoint.pkl").write_bytes(pickle.dumps(state))
    capsys.readouterr()
    assert main(["--resume", str(old), "--generations", "3", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "checkpoint.pkl" in err and "--allow-pickle" in err
    assert (old / "checkpoint.pkl").exists() and len(_rows(old)) == 2      # nothing touched
    assert main(["--resume", str(old), "--generations", "3", "--allow-pickle", "--quiet"]) == 0
    assert _rows(old) == _rows(ref) and _files(old) == _files(ref)
    assert (old / "checkpoint.npz").is_file() and not (old / "checkpoint.pkl").exists()
