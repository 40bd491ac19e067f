"""`python -m taichi_softbot show RUN_DIR|CHAMPION.json`: pictures of one evolved design.

Writes (headless, Agg) into --out (default RUN_DIR/show):
    <sam>_morphology.png   voxels in 3-D, actuated ones coloured by phase offset (cycles mod 1)
    <sam>_trajectory.png   the free end in the yz plane and z(t), re-simulated with the run's
                           preset (traced every step; the preset's own samples marked)
    network.png            the CPPN (activation names) and, for HyperNEAT, the expressed substrate
    <sam>_voxels.gif       --animate: the simulated voxels over the run (engine records,
                           at most FRAMES frames), displacements scaled as the title says

The genome is drawn from the champion JSON alone (no import of `evolution`), so the command
also works on champions copied out of their run folder (then with the paper preset).
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .errors import SoftbotError  # noqa: E402

MM = 1e3
INPUT_NAMES = ["x", "y", "z", "material"]


class ShowError(SoftbotError):
    """A path that is not a run folder or champion file, or a champion that cannot be shown."""


# -- inputs ------------------------------------------------------------------------------------
def locate(target) -> tuple[dict, Path, Path | None]:
    """(champion record, champion path, run folder or None) of a run folder or a champion
    JSON (champion.json or champions/gen_XXXX.json of a run)."""
    p = Path(target)
    if p.is_dir():
        champ = p / "champion.json"
        if not champ.is_file():
            what = "run folder without champion.json (no generation finished?)" \
                if (p / "config.yaml").is_file() else "not a run folder (no champion.json)"
            raise ShowError(f"{p}: {what}")
        run = p
    elif p.is_file():
        champ = p
        run = next((d for d in (p.parent, p.parent.parent) if (d / "config.yaml").is_file()),
                   None)
    else:
        raise ShowError(f"{p}: no such run folder or champion file")
    try:
        rec = json.loads(champ.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ShowError(f"{champ}: not a champion JSON ({type(exc).__name__})") from None
    if isinstance(rec, dict) and rec.get("phases") is None and "phases_omitted" in rec:
        raise ShowError(f"{champ}: an exported champion without its phases; decode them with "
                        f"`python -m evolution.rephase RUN_DIR --out DIR`, then show DIR")
    if not isinstance(rec, dict) or not isinstance(rec.get("phases"), dict) or not rec["phases"]:
        raise ShowError(f"{champ}: not a champion JSON (no 'phases' per morphology)")
    return rec, champ, run


def run_setup(run: Path | None, rec: dict):
    """(preset, metric, {morphology key: Morphology}) from the run's config.yaml (preset,
    preset_overrides, sams, metric), or the paper preset and library look-ups without one."""
    from .library import load_morphology, load_set
    from .preset import load_preset, preset_from_dict
    if run is None:
        preset = load_preset("paper")
        morphs = {}
        for k in rec["phases"]:
            try:
                morphs[k] = load_morphology(k)
            except SoftbotError:
                pass
        return preset, preset.metric, morphs
    from .dataconf import load_yaml
    cfg = load_yaml(run / "config.yaml", err=ShowError)
    r = cfg.get("run") or {}
    base = load_preset(r.get("preset") or "paper")
    over = cfg.get("preset_overrides") or {}
    preset = preset_from_dict({**base.to_dict(), **over}, name=base.name) if over else base
    ms = load_set(r.get("sams") or "authors")
    keys, morphs = [], {}
    for i, m in enumerate(ms):     # the run store's keys: file stem, else label, made unique
        k = Path(m.source).stem if m.source else (m.name or f"morphology_{i}")
        base_k, n = k, 1
        while k in keys:
            n += 1
            k = f"{base_k}_{n}"
        keys.append(k)
        morphs[k] = m
    return preset, r.get("metric") or preset.metric, morphs


# -- simulation --------------------------------------------------------------------------------
_SIMS: dict = {}


def simulate(preset, morph, phases, arch: str = "cpu"):
    """Free-end trace sampled after every step, the indices of the preset's own samples in it,
    and the pair's status and failure reason. Sampling does not change the dynamics, so the
    preset's metric on trace[idx] is what the run scored."""
    from .engines.base import sample_times
    from .simulator import Simulator
    dense = preset.replace(sample_interval=1e-12)     # every step is a sample
    key = (repr(dense), arch)
    if key not in _SIMS:              # one engine (fields, compiled kernels) per preset
        _SIMS[key] = Simulator(dense, arch=arch)
    sim = _SIMS[key]
    res = sim.run([morph], np.asarray(phases)[None])
    trace = res.trace[0]
    dt = res.dt
    _, own = sample_times(dt, preset.total_time, preset.sample_interval,
                          start=preset.settle_time)
    times = np.array(own) * dt
    idx = np.array([int(np.argmin(np.abs(trace[:, 0] - t))) for t in times])
    return trace, idx, res.status[0], res.reasons[0]


# -- pictures ----------------------------------------------------------------------------------
def morphology_png(m, phases, path: Path, title: str) -> None:
    from .plotting import draw_morphology
    fig = plt.figure(figsize=(7, 3.6))
    ax = fig.add_subplot(projection="3d")
    draw_morphology(m, ax=ax, phases=phases, title=title, passive_alpha=0.05)
    sm = plt.cm.ScalarMappable(cmap="twilight", norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.15, label="phase offset [cycles mod 1]")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def trajectory_png(trace, idx, path: Path, title: str) -> None:
    t, y, z = trace[:, 0], (trace[:, 2] - trace[0, 2]) * MM, (trace[:, 3] - trace[0, 3]) * MM
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.plot(y, z, "-", color="tab:blue", lw=1.2)
    a.plot(y[idx], z[idx], "o", color="tab:red", ms=4, label="preset's trace samples")
    a.plot(y[0], z[0], "k^", ms=6, label="start")
    a.set_xlabel("y - y0 [mm]")
    a.set_ylabel("z - z0 [mm]")
    a.set_title("free end in the yz plane", fontsize=10)
    a.axis("equal")
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
    b.plot(t, z, "-", color="tab:blue", label="z - z0")
    b.plot(t, y, "--", color="tab:gray", label="y - y0")
    b.plot(t[idx], z[idx], "o", color="tab:red", ms=4)
    b.set_xlabel("t [s]")
    b.set_ylabel("displacement [mm]")
    b.set_title("free end over time", fontsize=10)
    b.grid(alpha=0.3)
    b.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _layers(node_keys, inputs, edges) -> dict:
    """Depth of each node: inputs 0, others 1 + the deepest predecessor (enabled edges)."""
    pred = defaultdict(list)
    for a, b in edges:
        pred[b].append(a)
    depth = {k: 0 for k in inputs}
    def d(k, seen=()):
        if k in depth:
            return depth[k]
        if k in seen:            # a cycle (recurrent genome): cut it
            return 1
        ps = [d(p, seen + (k,)) for p in pred[k]]
        depth[k] = 1 + max(ps, default=0)
        return depth[k]
    for k in node_keys:
        d(k)
    return depth


def draw_cppn(genome: dict, ax) -> None:
    """CPPN diagram: inputs at the bottom, output at the top, hidden nodes layered by depth;
    nodes labelled with their activation, edges coloured by sign (red +, blue -), width ~|w|,
    disabled connections dotted grey."""
    n_in = int(genome.get("num_inputs", 4))
    n_out = int(genome.get("num_outputs", 1))
    inputs = list(range(-1, -n_in - 1, -1))
    nodes = {int(n["key"]): n for n in genome.get("nodes", [])}
    conns = genome.get("connections", [])
    en = [(int(c["in"]), int(c["out"])) for c in conns if c.get("enabled", True)]
    depth = _layers(list(nodes), inputs, en)
    top = max([depth.get(k, 1) for k in nodes] + [1])
    for k in range(n_out):
        depth[k] = top + (1 if any(depth.get(h, 0) >= top for h in nodes if h >= n_out) else 0)
    rows = defaultdict(list)
    for k in inputs + sorted(nodes):
        rows[depth.get(k, 1)].append(k)
    pos = {}
    for lvl, ks in rows.items():
        for i, k in enumerate(ks):
            pos[k] = (i - (len(ks) - 1) / 2.0, float(lvl))
    wmax = max([abs(float(c.get("weight", 1.0))) for c in conns] + [1e-9])
    for c in conns:
        a, b = int(c["in"]), int(c["out"])
        if a not in pos or b not in pos:
            continue
        (x0, y0), (x1, y1) = pos[a], pos[b]
        w = float(c.get("weight", 0.0))
        if c.get("enabled", True):
            ax.annotate("", (x1, y1), (x0, y0), arrowprops=dict(
                arrowstyle="-|>", color="tab:red" if w >= 0 else "tab:blue",
                lw=0.5 + 2.5 * abs(w) / wmax, shrinkA=12, shrinkB=12, alpha=0.8))
        else:
            ax.plot([x0, x1], [y0, y1], ":", color="0.7", lw=0.8)
    for k, (x, y) in pos.items():
        if k < 0:
            label, fc = INPUT_NAMES[-k - 1] if -k <= len(INPUT_NAMES) else f"in{-k}", "0.85"
        else:
            n = nodes[k]
            label = str(n.get("activation", "?"))
            fc = "#f6c85f" if k < n_out else "#a6d8f0"
        ax.text(x, y, label, ha="center", va="center", fontsize=8,
                bbox=dict(boxstyle="round,pad=0.35", fc=fc, ec="0.3", lw=0.6))
    xs = [p[0] for p in pos.values()] or [0]
    ax.set_xlim(min(xs) - 0.8, max(xs) + 0.8)
    ax.set_ylim(-0.6, max(p[1] for p in pos.values()) + 0.6)
    ax.axis("off")
    n_hidden = sum(1 for k in nodes if k >= n_out)
    ax.set_title(f"CPPN: {n_hidden} hidden node(s), {len(en)} enabled connection(s)",
                 fontsize=10)


def draw_substrate(sub: dict, ax) -> None:
    """The expressed HyperNEAT substrate at its neuron coordinates, links by sign and |w|."""
    xy = np.asarray(sub.get("coords", []), dtype=float)
    if xy.ndim != 2 or xy.shape[0] == 0:
        ax.axis("off")
        return
    xy = xy[:, :2]
    links = sub.get("links", [])
    wmax = max([abs(float(l[2])) for l in links] + [1e-9])
    for a, b, w in links:
        (x0, y0), (x1, y1) = xy[int(a)], xy[int(b)]
        ax.plot([x0, x1], [y0, y1], color="tab:red" if w >= 0 else "tab:blue",
                lw=0.3 + 2.0 * abs(w) / wmax, alpha=0.6)
    n_in = len(sub.get("inputs", []))
    names = list(sub.get("inputs", []))
    for i, (x, y) in enumerate(xy):
        last = i == len(xy) - 1
        lab = names[i] if i < n_in else (sub.get("output_activation", "out") if last
                                          else sub.get("activation", ""))
        ax.text(x, y, lab, ha="center", va="center", fontsize=7,
                bbox=dict(boxstyle="round,pad=0.3", fc="0.85" if i < n_in else
                          ("#f6c85f" if last else "#a6d8f0"), ec="0.3", lw=0.5))
    ax.set_xlim(xy[:, 0].min() - 0.6, xy[:, 0].max() + 0.6)
    ax.set_ylim(xy[:, 1].min() - 0.5, xy[:, 1].max() + 0.5)
    ax.axis("off")
    ax.set_title(f"substrate '{sub.get('substrate', '')}': {len(links)} expressed links",
                 fontsize=10)


def network_png(genome: dict, path: Path) -> bool:
    """Draw the genome's networks; False (nothing written) for genomes without one (SGA)."""
    if not isinstance(genome, dict) or "nodes" not in genome or "connections" not in genome:
        return False
    sub = genome.get("substrate") if isinstance(genome.get("substrate"), dict) else None
    fig, axes = plt.subplots(1, 2 if sub else 1, figsize=(12 if sub else 6, 4.5), squeeze=False)
    draw_cppn(genome, axes[0][0])
    if sub:
        draw_substrate(sub, axes[0][1])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


FRAMES = 120          # frames of an animation (records are bounded: engines/base.MAX_FRAMES)


def voxel_frames(preset, m, phases, arch: str = "cpu", frames: int = FRAMES):
    """Every filled voxel's simulated centre at <= `frames` times spread over the run
    (Simulator.run(record_frames=...)): (centres [F, V, 3] m, times [F] s, voxels [V, 3])."""
    from .simulator import Simulator
    key = (repr(preset), arch)
    if key not in _SIMS:
        _SIMS[key] = Simulator(preset, arch=arch)
    res = _SIMS[key].run([m], np.asarray(phases)[None], record_frames=frames)
    vox = res.frame_voxels[0]
    keep = vox[:, 0] >= 0
    return res.frames[0][:, keep].astype(np.float64), res.frame_times, vox[keep]


def voxel_gif(m, phases, preset, path: Path, title: str, arch: str = "cpu",
              exaggerate: float | None = None) -> float:
    """An animation of the simulated voxels (passive ones see-through, actuated ones coloured
    by phase); displacements from rest scaled by `exaggerate` (None: so that the largest is
    half the body's height), stated in the title. Returns the factor."""
    from matplotlib.animation import FuncAnimation, PillowWriter
    from .materials import MATERIALS
    centres, times, ijk = voxel_frames(preset, m, phases, arch)
    rest = (ijk + 0.5) * preset.voxel_size
    d = centres - rest[None]
    finite = np.isfinite(d).all(axis=(1, 2))
    peak = float(np.abs(d[finite]).max()) if finite.any() else 0.0
    if exaggerate is None:
        exaggerate = max(1.0, 0.5 * m.shape[2] * preset.voxel_size / peak) if peak > 0 else 1.0
    shown = rest[None] + exaggerate * d
    table = m.table
    base = np.array([matplotlib.colors.to_rgba(table[int(v)].color or "grey", 0.06)
                     for v in m.materials[tuple(ijk.T)]])   # see-through passive voxels
    act = m.active[tuple(ijk.T)]
    cyc = plt.get_cmap("twilight")(np.mod(np.asarray(phases)[tuple(ijk.T)], 1.0))
    base[act] = cyc[act]
    fig = plt.figure(figsize=(6, 3.6))
    ax = fig.add_subplot(projection="3d")
    pts = shown[finite].reshape(-1, 3)
    lo, hi = (pts.min(0), pts.max(0)) if len(pts) else (rest.min(0), rest.max(0))
    size0 = 2200.0 / max(m.shape)

    def frame(f):
        ax.cla()
        c = shown[f]
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=base, s=size0, marker="s", depthshade=False,
                   edgecolors="none")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(np.maximum(hi - lo, 1e-9))
        ax.view_init(elev=15, azim=-70)
        ax.set_title(f"{title}  t = {times[f]:.3f} s\nsimulated voxel centres, displacements "
                     f"x{exaggerate:.0f}", fontsize=8)
        return []

    anim = FuncAnimation(fig, frame, frames=len(times), blit=False)
    anim.save(path, writer=PillowWriter(fps=12))
    plt.close(fig)
    return exaggerate


# -- command -----------------------------------------------------------------------------------
def _overlay(path, m) -> np.ndarray:
    """The --overlay array, checked before any work: numbers of the morphology's shape."""
    try:
        ov = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise ShowError(f"{path}: cannot read a .npy overlay: {exc}") from None
    if not isinstance(ov, np.ndarray) or ov.dtype.kind not in "biuf" or ov.shape != m.shape:
        raise ShowError(f"{path}: overlay must be a numeric array of shape {m.shape} "
                        f"[x, y, z], got {getattr(ov, 'dtype', '?')} {getattr(ov, 'shape', '')}")
    return ov.astype(np.float64)


def main(args) -> int:
    """The `show` subcommand (args: target, morphology, out, animate, arch)."""
    rec, champ_path, run = locate(args.target)
    preset, metric, morphs = run_setup(run, rec)
    names = list(rec["phases"])
    name = args.morphology or names[0]
    if name not in rec["phases"]:
        raise ShowError(f"{champ_path}: no morphology '{name}' in the champion; it has: "
                        f"{', '.join(names)}")
    if name not in morphs:
        raise ShowError(f"{champ_path}: morphology '{name}' not found"
                        + (" in the run's SAM set" if run else
                           " in the library (no config.yaml next to the champion)"))
    m = morphs[name]
    try:
        phases = np.asarray(rec["phases"][name], dtype=np.float64)
    except (TypeError, ValueError):
        raise ShowError(f"{champ_path}: phases of '{name}' are not an array of numbers "
                        f"[x][y][z]") from None
    if phases.shape != m.shape:
        raise ShowError(f"{champ_path}: phases of '{name}' have shape {phases.shape}, the "
                        f"morphology {m.shape}")
    ov = _overlay(args.overlay, m) if getattr(args, "overlay", None) else None
    out = Path(args.out) if args.out else ((run or champ_path.parent) / "show")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ShowError(f"{out}: cannot create the output folder "
                        f"({exc.strerror or type(exc).__name__})") from None
    trace, idx, status, reason = simulate(preset, m, phases, getattr(args, "arch", "cpu"))
    from .metrics import evaluate_metric
    fit = float(evaluate_metric(metric, trace[idx][None])[0]) if status == "ok" else math.nan
    stored = (rec.get("fitness_per_morphology") or {}).get(name)
    title = (f"{name}: {metric} = {fit * MM:+.4f} mm (preset {preset.name}"
             + (f", stored {stored * MM:+.4f} mm" if stored is not None else "") + ")")
    written = []
    p = out / f"{name}_morphology.png"
    morphology_png(m, phases, p, f"{name}: {m.n_voxels} voxels, {m.n_active} active; "
                                 f"generation {rec.get('generation', '?')}")
    written.append(p)
    p = out / f"{name}_trajectory.png"
    trajectory_png(trace, idx, p, title + ("" if status == "ok" else f" FAILED: {reason}"))
    written.append(p)
    p = out / "network.png"
    if network_png(rec.get("genome"), p):
        written.append(p)
    else:
        print("no network to draw: the genome is a plain vector (sga)")
    if ov is not None:
        from .sensitivity import draw_3d
        p = out / f"{name}_overlay.png"
        draw_3d(m, ov, p, f"{name}: {Path(args.overlay).name}", Path(args.overlay).stem)
        written.append(p)
    if args.animate:
        p = out / f"{name}_voxels.gif"
        voxel_gif(m, phases, preset, p, name, getattr(args, "arch", "cpu"))
        written.append(p)
    print(title + ("" if status == "ok" else f"; simulation failed: {reason}"))
    for p in written:
        print(f"  {p}")
    return 0 if status == "ok" else 1
