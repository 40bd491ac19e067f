"""Sensitivity maps: d fitness / d phase per voxel (m per cycle), saved as .npy and drawn on the
morphology in 3-D and as per-layer (z) slices on a diverging colour map."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .errors import SoftbotError  # noqa: E402
from .morphology import Morphology  # noqa: E402

MM = 1e3


def overlay_colors(m: Morphology, values: np.ndarray, alpha: float = 0.9,
                   passive_alpha: float = 0.05):
    """RGBA per cell: active voxels on a diverging map of `values` (symmetric about 0),
    passive voxels faint grey; and the colour norm."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape != m.shape:
        raise SoftbotError(f"overlay has shape {values.shape}, the morphology {m.shape}")
    vmax = float(np.nanmax(np.abs(np.where(m.active, values, 0.0)))) or 1.0
    norm = plt.Normalize(-vmax, vmax)
    rgba = np.zeros(m.shape + (4,))
    rgba[m.filled] = (0.6, 0.6, 0.6, passive_alpha)
    rgba[m.active] = plt.get_cmap("coolwarm")(norm(values[m.active]))
    rgba[m.active, 3] = alpha
    return rgba, norm


def draw_3d(m: Morphology, values: np.ndarray, path, title: str, label: str) -> None:
    rgba, norm = overlay_colors(m, values)
    fig = plt.figure(figsize=(7, 3.6))
    ax = fig.add_subplot(projection="3d")
    ax.voxels(m.filled, facecolors=rgba, edgecolor=(0, 0, 0, 0.15), linewidth=0.2)
    ax.set_box_aspect(m.shape)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title(title, fontsize=9)
    fig.colorbar(plt.cm.ScalarMappable(cmap="coolwarm", norm=norm), ax=ax, shrink=0.6,
                 pad=0.15, label=label)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def draw_layers(m: Morphology, values: np.ndarray, path, title: str, label: str) -> None:
    """One xy panel per z layer; empty cells blank, passive cells hatched grey."""
    _, norm = overlay_colors(m, values)
    nz = m.shape[2]
    cols = min(nz, 4)
    rows = -(-nz // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 1.8 * rows + 0.6), squeeze=False)
    for z in range(rows * cols):
        ax = axes[z // cols][z % cols]
        ax.set_axis_off()
        if z >= nz:
            continue
        img = np.where(m.active[:, :, z], values[:, :, z], np.nan).T
        pas = (m.filled & ~m.active)[:, :, z].T
        ax.imshow(np.where(pas, 0.5, np.nan), cmap="Greys", vmin=0, vmax=1, origin="lower")
        im = ax.imshow(img, cmap="coolwarm", norm=norm, origin="lower")
        ax.set_title(f"z = {z}", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label=label)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def sensitivity_map(preset, morph: Morphology, phase: np.ndarray, out: Path,
                    metric: str | None = None, arch: str = "cpu") -> dict:
    """Compute d fitness / d phase, write sensitivity.npy, the 3-D and per-layer pictures and
    a JSON summary into `out`; returns the summary."""
    from .grad import value_and_grad
    metric = metric or preset.metric
    fit, g = value_and_grad(preset, [morph], np.asarray(phase)[None], metric=metric, arch=arch)
    fit, g = float(fit[0]), g[0]
    if not np.isfinite(fit):
        raise SoftbotError(f"{morph.name}: the run failed (NaN fitness); no sensitivity map")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "sensitivity.npy", g)
    np.save(out / "phases.npy", np.asarray(phase, dtype=np.float64))
    label = f"d {metric} / d phase [mm per cycle]"
    title = (f"{morph.name}, preset {preset.name}: {metric} = {fit * MM:+.4f} mm; "
             f"|grad| max {np.abs(g).max() * MM:.3g} mm/cycle")
    draw_3d(morph, g * MM, out / "sensitivity_3d.png", title, label)
    draw_layers(morph, g * MM, out / "sensitivity_layers.png", title, label)
    act = morph.active
    summary = {"morphology": morph.name, "preset": preset.name, "metric": metric,
               "fitness": fit, "grad_norm": float(np.linalg.norm(g)),
               "grad_max_abs": float(np.abs(g).max()),
               "grad_mean_active": float(g[act].mean()) if act.any() else 0.0,
               "files": ["sensitivity.npy", "phases.npy", "sensitivity_3d.png",
                         "sensitivity_layers.png"]}
    (out / "sensitivity.json").write_text(json.dumps(summary, indent=1))
    return summary
