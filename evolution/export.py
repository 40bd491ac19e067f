"""`python -m evolution.export EXP DEST`: copy an experiment's small outputs for committing
(results/<grid>/), never its checkpoints or caches.

    python -m evolution.export experiments/grid-paper results/grid-paper
    python -m evolution.export EXP DEST --phases        # keep the champions' phase arrays

What is copied (an allow-list; nothing else, whatever lies in the folders):

    experiment.yaml, index.csv, robustness.csv, transfer.csv   the experiment's own files
    runs/<id>/config.yaml, history.csv, transfer.csv           each run of index.csv
    runs/<id>/champion.json                                    the champion's genome, fitness,
        per-morphology fitness and genome stats; its phase arrays (about 230 kB of the
        file, re-derivable from the genome: python -m evolution.transfer decodes it afresh)
        are dropped unless --phases
    runs/<id>/champions/gen_*.json                             only with --champions
    report/report.md, report/figures/*.png|pdf, report/tables/*.csv

DEST gets a MANIFEST.csv (path, bytes). DEST must be empty, absent, or an earlier export
(its MANIFEST.csv's files are replaced). `python -m evolution.analyze DEST` works on the
copy (it needs no phases).
"""
from __future__ import annotations

import csv
import io
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from taichi_softbot.errors import OneLineParser, SoftbotError, one_line, os_error_line

EXPERIMENT_FILES = ("experiment.yaml", "index.csv", "robustness.csv", "transfer.csv")
RUN_FILES = ("config.yaml", "history.csv", "transfer.csv")
REPORT_PATTERNS = ("report.md", "figures/*.png", "figures/*.pdf", "tables/*.csv")
MANIFEST = "MANIFEST.csv"


class ExportError(SoftbotError):
    """An experiment that cannot be exported, or a destination that is not safe to fill."""


@dataclass
class Exported:
    dest: Path
    files: list = field(default_factory=list)      # (relative path, bytes)

    @property
    def total_bytes(self) -> int:
        return sum(b for _, b in self.files)


def _run_dirs(exp: Path) -> list[Path]:
    """The run folders of index.csv (its path column, else runs/<run_id>), inside EXP."""
    index = exp / "index.csv"
    try:
        with open(index, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ExportError(f"{index}: cannot read ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ExportError(f"{index}: not a CSV text file ({type(exc).__name__})") from None
    root = exp.resolve()
    out = []
    for i, r in enumerate(rows, start=2):
        rel = r.get("path") or (f"runs/{r['run_id']}" if r.get("run_id") else None)
        if not rel:
            raise ExportError(f"{index}: line {i}: no run_id or path")
        p = (exp / rel)
        if root not in p.resolve().parents:
            raise ExportError(f"{index}: line {i}: run path '{rel}' lies outside {exp}")
        if p.is_dir():
            out.append(p)
    return out


def slim_champion(data: bytes) -> bytes:
    """The champion JSON without its phase arrays (`phases` becomes null)."""
    try:
        rec = json.loads(data)
    except ValueError as exc:
        raise ExportError(f"not a champion JSON ({exc})") from None
    if not isinstance(rec, dict):
        raise ExportError("not a champion JSON (expected an object)")
    if "phases" in rec:
        rec["phases"] = None
        rec["phases_omitted"] = "decode the genome (python -m evolution.rephase RUN_DIR --out DIR)"
    return json.dumps(rec, allow_nan=False).encode() + b"\n"


def _prepare(dest: Path, exp: Path) -> None:
    """Refuse a destination that is EXP itself, inside it, or a folder of other files; clear
    the files of an earlier export."""
    d, e = dest.resolve(), exp.resolve()
    if d == e or e in d.parents:
        raise ExportError(f"{dest}: the destination lies inside the experiment {exp}")
    if not dest.exists():
        return
    if not dest.is_dir():
        raise ExportError(f"{dest}: exists and is not a folder")
    man = dest / MANIFEST
    if man.is_file():
        with open(man, newline="") as f:
            for row in csv.DictReader(f):
                p = dest / (row.get("path") or "")
                if row.get("path") and d in p.resolve().parents and p.is_file():
                    p.unlink()
        man.unlink()
        for sub in sorted((p for p in dest.rglob("*") if p.is_dir()), reverse=True):
            if not any(sub.iterdir()):
                sub.rmdir()
    elif any(dest.iterdir()):
        raise ExportError(f"{dest}: not empty and not an earlier export (no {MANIFEST})")


def export(exp_dir, dest, phases: bool = False, champions: bool = False) -> Exported:
    """Copy the allow-listed files of experiment `exp_dir` to `dest` (see the module doc)."""
    exp, dest = Path(exp_dir), Path(dest)
    if not exp.is_dir():
        raise ExportError(f"{exp}: no such experiment folder")
    if not (exp / "index.csv").is_file():
        raise ExportError(f"{exp}: no index.csv; is this an experiment folder "
                          f"(python -m evolution.experiment)?")
    _prepare(dest, exp)
    res = Exported(dest)

    def put(rel: Path, data: bytes) -> None:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        res.files.append((rel.as_posix(), len(data)))

    for name in EXPERIMENT_FILES:
        if (exp / name).is_file():
            put(Path(name), (exp / name).read_bytes())
    for run in _run_dirs(exp):
        rel = run.relative_to(exp)
        for name in RUN_FILES:
            if (run / name).is_file():
                put(rel / name, (run / name).read_bytes())
        files = [run / "champion.json"]
        if champions:
            files += sorted((run / "champions").glob("gen_*.json"))
        for p in files:
            if p.is_file():
                data = p.read_bytes()
                try:
                    put(p.relative_to(exp), data if phases else slim_champion(data))
                except ExportError as exc:
                    raise ExportError(f"{p}: {one_line(exc)}") from None
    report = exp / "report"
    for pat in REPORT_PATTERNS:
        for p in sorted(report.glob(pat)):
            if p.is_file():
                put(p.relative_to(exp), p.read_bytes())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["path", "bytes"])
    w.writerows(res.files)
    (dest / MANIFEST).write_text(buf.getvalue())
    return res


def human(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n} B"


_Parser = OneLineParser


def main(argv=None) -> int:
    p = _Parser(prog="python -m evolution.export",
                description="Copy an experiment's small outputs (no checkpoints) to DEST.")
    p.add_argument("experiment", help="experiment folder")
    p.add_argument("dest", help="destination folder, e.g. results/grid-paper")
    p.add_argument("--phases", action="store_true",
                   help="keep the champions' phase arrays (about 230 kB per champion)")
    p.add_argument("--champions", action="store_true",
                   help="also copy every generation's champion (champions/gen_*.json)")
    a = p.parse_args(argv)
    try:
        res = export(a.experiment, a.dest, a.phases, a.champions)
    except SoftbotError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot export: {os_error_line(exc)}", file=sys.stderr)
        return 2
    print(f"exported {len(res.files)} files, {human(res.total_bytes)} ({res.total_bytes} bytes) "
          f"to {res.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
