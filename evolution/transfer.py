"""`python -m evolution.transfer EXP [--sets other,authors,heldout] [--preset P]`: champions
re-simulated on morphologies they were not evolved on.

Each run's champion genome (champion.json) is decoded afresh for every morphology of each set,
as the run's own decoder does during evolution (a CPPN is queried at the new voxels; a direct
genome gives the same phases on every morphology), and simulated under the run's preset (or
--preset). Sets: any set name, plus `other`, the run's other group (nf-X <-> nw-X, nf <-> nw).
All champions of a set go through the simulator in one call. Writes RUN/transfer.csv in each
run folder (columns run, set, morphology, fitness; fitness NaN for a failed simulation).
EXP is an experiment folder (its runs/*/) or one run folder.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from taichi_softbot.errors import ConfigError, SoftbotError

COLUMNS = ["run", "set", "morphology", "fitness"]
DEFAULT_SETS = "other,authors,heldout"


def run_folders(exp: Path) -> list[Path]:
    """Run folders holding a champion: EXP itself, or EXP/runs/* (sorted)."""
    exp = Path(exp)
    if not exp.is_dir():
        raise ConfigError(f"{exp}: not a folder")
    if (exp / "champion.json").is_file():
        return [exp]
    runs = sorted(p for p in (exp / "runs").glob("*") if (p / "champion.json").is_file())
    if not runs:
        raise ConfigError(f"{exp}: no run folder with a champion.json (in it or in runs/*)")
    return runs


def other_group(sams: str) -> str | None:
    """The complementary group of a run's group name: nf-paper <-> nw-paper, nf <-> nw."""
    from .config import group_label
    label = group_label(sams)
    for a, b in (("nf", "nw"), ("nw", "nf")):
        if label == a or label.startswith(a + "-"):
            return b + label[len(a):]
    return None


def champion_genome(champ: dict, optimizer):
    """The champion's genome object, rebuilt from its JSON description."""
    desc = champ.get("genome")
    if not isinstance(desc, dict):
        raise ConfigError("champion.json has no genome description")
    for obj in (optimizer, getattr(optimizer, "neat", None)):
        fn = getattr(obj, "genome_from_dict", None)
        if callable(fn):
            return fn(desc)
    if "values" in desc:
        return np.asarray(desc["values"], dtype=np.float64)
    raise ConfigError(f"cannot rebuild a '{getattr(optimizer, 'name', '?')}' genome from "
                      f"champion.json (keys {sorted(desc)})")


class Champion:
    """One run's champion with what decodes and simulates it."""

    def __init__(self, folder: Path):
        from .config import resolve_config
        from .store import RunStore
        self.folder = folder
        self.run = folder.name
        where = f"{folder}"
        try:
            store = RunStore(folder)
            self.resolved = resolve_config(store.read_config())
            self.champ = json.loads((folder / "champion.json").read_text())
            if not isinstance(self.champ, dict):
                raise ConfigError("champion.json is not a JSON object")
            # the generator only seeds a fresh population; decoding uses none of it
            self.optimizer = self.resolved.make_optimizer(np.random.default_rng(0))
            self.genome = champion_genome(self.champ, self.optimizer)
        except SoftbotError as exc:
            raise type(exc)(f"{where}: {exc}") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{where}: cannot read the run ({exc})") from None
        self.sams = self.resolved.run.sams

    def phases(self, morphs) -> np.ndarray:
        """Phase offsets (cycles) [M, nx, ny, nz] of the champion on morphs."""
        canvas = self.resolved.decoder.canvas
        if tuple(morphs[0].shape) != tuple(canvas):
            raise ConfigError(f"{self.folder}: decoder canvas {canvas} but the set's "
                              f"morphologies are {morphs[0].shape}")
        with np.errstate(all="ignore"):
            return np.asarray(self.resolved.decoder.decode([self.genome], morphs,
                                                           self.optimizer)[0], dtype=np.float64)


def transfer(exp, sets: str = DEFAULT_SETS, preset: str | None = None,
             quiet: bool = True) -> dict[str, list[dict]]:
    """Simulate every champion on every set; returns run -> rows, written to transfer.csv."""
    from taichi_softbot import Simulator

    from .config import load_group
    from .store import atomic_write_bytes

    names = [s.strip() for s in sets.split(",") if s.strip()]
    if not names:
        raise ConfigError("--sets names no set")
    champs = [Champion(p) for p in run_folders(Path(exp))]
    targets: dict[str, list[str]] = {}       # run -> its sets, in --sets order, once each
    per_set: dict[tuple, list[dict]] = {}    # (run, set) -> rows
    sims: dict[str, Simulator] = {}
    cache: dict[str, list] = {}
    # one batch per (set, preset, metric): all champions of the set together
    batches: dict[tuple, list[Champion]] = {}
    presets: dict[str, object] = {}          # preset key -> Preset
    for c in champs:
        # --preset: that preset under the run's task (its environment over it)
        p = c.resolved.task.physics(preset) if preset else c.resolved.preset
        mine = targets.setdefault(c.run, [])
        for name in names:
            target = other_group(c.sams) if name == "other" else name
            if target is None:
                if not quiet:
                    print(f"{c.run}: group '{c.sams}' has no other group; 'other' skipped",
                          file=sys.stderr)
                continue
            if target in mine:
                continue
            mine.append(target)
            pkey = json.dumps(p.to_dict(), sort_keys=True, default=str)
            presets[pkey] = p
            key = (target, pkey, c.resolved.metric)
            batches.setdefault(key, []).append(c)
    for (target, pkey, metric), members in batches.items():
        if target not in cache:
            cache[target] = load_group(target)
        morphs = cache[target]
        sim = sims.setdefault(pkey, Simulator(presets[pkey]))
        batch_m = [m for _ in members for m in morphs]
        batch_p = np.concatenate([c.phases(morphs) for c in members])
        fit = sim.run(batch_m, batch_p).fitness(metric)
        for i, c in enumerate(members):
            per_set[(c.run, target)] = [
                {"run": c.run, "set": target, "morphology": m.name,
                 "fitness": repr(f) if math.isfinite(f) else "nan"}
                for m, f in zip(morphs, (float(v) for v in fit[i * len(morphs):
                                                               (i + 1) * len(morphs)]))]
        if not quiet:
            print(f"{target}: {len(members)} champions x {len(morphs)} morphologies under "
                  f"{presets[pkey].name}", file=sys.stderr)
    rows = {c.run: [r for t in targets[c.run] for r in per_set[(c.run, t)]] for c in champs}
    for c in champs:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows[c.run])
        atomic_write_bytes(c.folder / "transfer.csv", buf.getvalue().encode())
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evolution.transfer", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("experiment", help="experiment folder (runs/*/) or one run folder")
    ap.add_argument("--sets", default=DEFAULT_SETS,
                    help=f"comma-separated set names; 'other' = the run's other group "
                         f"(default {DEFAULT_SETS})")
    ap.add_argument("--preset", default=None, help="simulate under this preset, not the run's")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        rows = transfer(a.experiment, a.sets, a.preset, quiet=a.quiet)
    except SoftbotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not a.quiet:
        n = sum(len(r) for r in rows.values())
        print(f"{len(rows)} runs, {n} rows: transfer.csv in each run folder", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
