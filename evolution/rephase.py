"""`python -m evolution.rephase RUN_DIR --out DIR`: a champion's phases decoded back.

An exported run (`python -m evolution.export`, e.g. results/grid-paper/runs/*) keeps each
champion's genome but not its phase arrays. This decodes the genome again on the run's own
morphologies and writes DIR/champion.json (with `phases` per morphology, as the run store
writes it) and DIR/config.yaml, so that `python -m taichi_softbot show DIR` draws and
re-simulates the champion under the run's preset.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from taichi_softbot.errors import ConfigError, SoftbotError

from .store import atomic_write_bytes, morphology_keys
from .transfer import Champion


def rephase(run: Path, out: Path) -> Path:
    """Write out/champion.json (the run's champion with its phases) and out/config.yaml."""
    from taichi_softbot import load_set
    run, out = Path(run), Path(out)
    if not (run / "champion.json").is_file():
        raise ConfigError(f"{run}: not a run folder (no champion.json)")
    if out.resolve() == run.resolve():
        raise ConfigError(f"--out {out}: must not be the run folder itself")
    champ = Champion(run)
    morphs = load_set(champ.sams)
    phases = champ.phases(morphs)
    rec = dict(champ.champ)
    rec.pop("phases_omitted", None)
    rec["phases"] = {k: np.asarray(p, dtype=np.float64).tolist()
                     for k, p in zip(morphology_keys(morphs), phases)}
    rec["phases_decoded_from"] = str(run)
    try:
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run / "config.yaml", out / "config.yaml")
        atomic_write_bytes(out / "champion.json", json.dumps(rec).encode())
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    return out / "champion.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m evolution.rephase", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a run folder (champion.json and config.yaml)")
    ap.add_argument("--out", required=True, help="folder to write champion.json and config.yaml")
    ap.add_argument("--quiet", action="store_true", help="no line on success")
    a = ap.parse_args(argv)
    try:
        path = rephase(Path(a.run), Path(a.out))
    except SoftbotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not a.quiet:
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
