"""Presets: the physical setup of a simulation (engine, material, drive, damping, environment).

A preset is a plain dataclass loaded from YAML (``configs/presets/NAME.yaml``). Units are SI;
phase offsets are in cycles. `load_preset("paper")` is the default everywhere.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Literal

from .dataconf import apply_overrides, from_dict, load_yaml, to_dict
from .errors import PresetError

DEFAULT_PRESET = "paper"
FREE_ENDS = ("corner", "x_face", "com")     # named traced points (else an [x, y, z] voxel)


@dataclass
class Preset:
    name: str = "custom"
    description: str = ""
    # Engine: "voxel_body" (Voxelyze-style 6-DOF voxels joined by beams) or "mass_spring"
    # (corner-node spring lattice); more engines register under taichi_softbot.engines.
    engine: str = "voxel_body"
    precision: Literal["f32", "f64"] = "f64"
    # Material (defaults of every material; see materials.py for per-material overrides)
    voxel_size: float = 0.05            # m, edge L of a voxel
    density: float = 1.0e6              # kg/m^3
    youngs_modulus: float = 5.0e6       # Pa
    poisson_ratio: float = 0.35
    static_friction: float = 1.0        # floor contact
    dynamic_friction: float = 0.5
    # Drive: active voxel edge L * (1 + amplitude * sin(2 pi (t / period + phi))), t from the
    # end of the settle phase, phi per voxel in cycles.
    actuation_amplitude: float = 0.144714   # linear strain (CTE 0.01 * temp amplitude 14.4714)
    actuation_period: float = 0.25          # s (4 Hz)
    # Time
    settle_time: float = 0.0            # s of drive-off settling (under gravity) before t = 0
    duration: float = 0.07              # s simulated after the settle phase
    sample_interval: float = 0.01       # s between free-end trace samples
    dt: float | None = None             # s; None: dt_fraction / (2 pi sqrt(k_max / m_min))
    dt_fraction: float = 0.9
    # Damping, as ratios of critical damping (per voxel: these change with the voxel size)
    bond_damping: float = 1.0           # dashpot in every bond / spring
    global_damping: float = 0.01        # drag to ground on every voxel
    # Material damping per unit volume (mass_spring): Kelvin-Voigt viscosity eta, stress
    # C : (strain + (eta / E) strain rate); independent of voxel size and refinement
    material_viscosity: float = 0.0     # Pa s
    # mass_spring lattice refinement: lattice nodes per voxel edge (n^3 cells per voxel)
    nodes_per_edge: int = 1
    # mass_spring: which voxels share lattice nodes. "face": only voxels joined through faces
    # (voxels touching along an edge or at a corner get their own node copies there; the
    # continuum's and Voxelyze's topology); "all": every voxel with a corner at a lattice
    # point (the corner-node lattice, which joins edge and corner contacts)
    joins: Literal["face", "all"] = "face"
    # mass_spring: a volumetric stiffness per cell, (lambda - mu) V (J - (1 + s)^3)^2 / 2, with
    # the springs at the shear modulus, so that the lattice has the material's Poisson ratio
    # (needs poisson_ratio in [0.25, 0.5)); off: the central-force lattice's 1/4
    volumetric_stiffness: bool = False
    collision_damping: float = 0.8      # floor and physical contact
    # Environment
    gravity: float = 0.0                # m/s^2 along -z (9.81 to switch on)
    viscosity: float = 0.0              # Pa s of the surrounding fluid (0: none)
    fluid_density: float = 0.0          # kg/m^3 of the fluid (quadratic drag; 0: none)
    drag_coefficient: float = 1.0       # quadratic drag coefficient of an exposed face
    floor: bool = False
    floor_height: float = 0.0           # m, z of the floor plane when floor is on
    # Self-collision: "off", "envelope" (Voxelyze's 1.5 L spheres, what the paper ran) or
    # "contact" (only voxels that really touch).
    self_collision: Literal["off", "envelope", "contact"] = "off"
    # Traced point: "corner" (the highest-index voxel, (nx-1, ny-1, nz-1) as the authors),
    # "x_face" (centroid of the x = nx-1 face), an explicit [x, y, z] voxel, or "com" (the
    # mass-weighted centre of all filled voxels, for free bodies).
    free_end: str | list[int] = "corner"
    # A pair whose displacement exceeds this many voxel edges is stopped and reported as failed
    runaway_limit: float = 50.0
    metric: str = "dz"                  # default fitness metric (see metrics.py)

    def check(self) -> None:
        positive = ["voxel_size", "density", "youngs_modulus", "actuation_period",
                    "duration", "sample_interval", "dt_fraction", "runaway_limit"]
        for k in positive:
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise PresetError(f"preset '{self.name}': {k} must be a positive number, got {v!r}")
        nonneg = ["settle_time", "bond_damping", "global_damping", "collision_damping", "gravity",
                  "viscosity", "fluid_density", "drag_coefficient", "static_friction",
                  "dynamic_friction", "actuation_amplitude", "material_viscosity"]
        for k in nonneg:
            v = getattr(self, k)
            if not (v >= 0 and math.isfinite(v)):
                raise PresetError(f"preset '{self.name}': {k} must be >= 0, got {v!r}")
        if not -1.0 < self.poisson_ratio < 0.5:
            raise PresetError(f"preset '{self.name}': poisson_ratio must be in (-1, 0.5), "
                              f"got {self.poisson_ratio}")
        if not (isinstance(self.nodes_per_edge, int) and 1 <= self.nodes_per_edge <= 8):
            raise PresetError(f"preset '{self.name}': nodes_per_edge must be an integer "
                              f"1..8, got {self.nodes_per_edge!r}")
        if not isinstance(self.volumetric_stiffness, bool):
            raise PresetError(f"preset '{self.name}': volumetric_stiffness must be true or "
                              f"false, got {self.volumetric_stiffness!r}")
        if self.volumetric_stiffness and not 0.25 <= self.poisson_ratio < 0.5:
            raise PresetError(f"preset '{self.name}': volumetric_stiffness needs poisson_ratio "
                              f"in [0.25, 0.5) (the springs alone give 0.25), got "
                              f"{self.poisson_ratio}")
        if self.joins not in ("face", "all"):
            raise PresetError(f"preset '{self.name}': joins must be 'face' or 'all', got "
                              f"{self.joins!r}")
        if self.dt is not None and not self.dt > 0:
            raise PresetError(f"preset '{self.name}': dt must be positive or null, got {self.dt}")
        if self.actuation_amplitude >= 1:
            raise PresetError(f"preset '{self.name}': actuation_amplitude must be < 1 "
                              f"(a linear strain), got {self.actuation_amplitude}")
        if isinstance(self.free_end, str):
            if self.free_end not in FREE_ENDS:
                raise PresetError(f"preset '{self.name}': free_end {self.free_end!r} is not "
                                  f"allowed; allowed: 'corner', 'x_face', 'com', [x, y, z]")
        elif len(self.free_end) != 3:
            raise PresetError(f"preset '{self.name}': free_end must be [x, y, z]")

    def replace(self, **changes) -> "Preset":
        out = dataclasses.replace(self, **changes)
        out.check()
        return out

    def to_dict(self) -> dict:
        return to_dict(self)

    @property
    def voxel_mass(self) -> float:
        return self.density * self.voxel_size ** 3

    @property
    def total_time(self) -> float:
        return self.settle_time + self.duration


def preset_dirs() -> list[Path]:
    dirs = []
    try:
        import taichi_softbot_configs
        dirs.append(Path(taichi_softbot_configs.__path__[0]) / "presets")
    except ImportError:
        pass
    return dirs


def preset_names() -> list[str]:
    names = {p.stem for d in preset_dirs() if d.is_dir() for p in d.glob("*.yaml")}
    names |= {ep.name for ep in entry_points(group="taichi_softbot.presets")}
    return sorted(names)


def preset_from_dict(data: dict, name: str = "custom") -> Preset:
    data = dict(data)
    base = data.pop("base", None)
    if base is not None:
        merged = load_preset(base).to_dict()
        merged.update(data)
        data = merged
    data.setdefault("name", name)
    return from_dict(Preset, data, err=PresetError)


def load_preset(name_or_path: "str | Path | Preset" = DEFAULT_PRESET, overrides=None) -> Preset:
    """A preset by name (configs/presets, entry points) or YAML path, with 'key=value' overrides.

    A YAML file may start from another preset with ``base: NAME`` and change a few keys.
    """
    if isinstance(name_or_path, Preset):
        data = name_or_path.to_dict()
    else:
        key = str(name_or_path)
        path = Path(key)
        if not (path.suffix in (".yaml", ".yml") and path.is_file()):
            path = next((d / f"{key}.yaml" for d in preset_dirs() if (d / f"{key}.yaml").is_file()),
                        None)
        if path is not None:
            data = load_yaml(path, err=PresetError)
            data.setdefault("name", path.stem)
        else:
            eps = [ep for ep in entry_points(group="taichi_softbot.presets") if ep.name == key]
            if not eps:
                known = preset_names()
                if not known:       # e.g. an editable install that points at another checkout
                    where = ", ".join(str(d) for d in preset_dirs()) or "no folder"
                    raise PresetError(f"unknown preset '{key}': no presets found (looked in "
                                      f"{where}); reinstall with pip install -e .")
                raise PresetError(f"unknown preset '{key}'; known: {', '.join(known)}")
            obj = eps[0].load()
            data = obj.to_dict() if isinstance(obj, Preset) else dict(obj)
            data.setdefault("name", key)
    if overrides:
        data = apply_overrides(data, overrides, err=PresetError)
    return preset_from_dict(data, name=str(data.get("name", "custom")))


VXA_PRESET = "vxa"       # `--preset vxa`: the physics of the morphology's own VXA file


def vxa_preset(m, overrides=None) -> Preset:
    """The Preset a VXA morphology's own file describes (`--preset vxa`): gravity, floor,
    drive (temperature period, |CTE| x temperature amplitude), damping, time step fraction,
    stop time, trace interval, voxel size and the materials' E, density, Poisson ratio and
    friction, as `formats.vxa.preset_values` reads them, over a base for what the file does
    not say: `locomotion` for a free body (mass_spring, the centre of mass traced,
    com_displacement), `paper` for a clamped one. The drive is off before ActuationStartTime
    (voxcraft-sim) or, without it, InitCmTime (evosoro measures the centre of mass from then):
    that is the settle phase, and the trace starts at its end. Then 'key=value' `overrides`."""
    from .formats.vxa import preset_values

    env = m.environment
    if env is None:
        raise PresetError(f"{m.where}--preset {VXA_PRESET} takes the physics of a VXA file "
                          f"(<Simulator>, <Environment>); this morphology was not read from one")
    values = preset_values(env, m.table, m.used_ids)
    settle = env.actuation_start_time if env.actuation_start_time is not None \
        else env.init_cm_time
    if env.stop_time is not None and settle:
        if not settle < env.stop_time:
            raise PresetError(f"{m.where}the settle phase ({settle} s, ActuationStartTime or "
                              f"InitCmTime) does not end before the stop time "
                              f"({env.stop_time} s)")
        values["settle_time"] = float(settle)
        values["duration"] = env.stop_time - settle
    base = load_preset("locomotion" if m.is_free else "paper").to_dict()
    data = {**base, **values, "name": VXA_PRESET,
            "description": f"the physics of {m.source or m.name}"}
    if overrides:
        data = apply_overrides(data, overrides, err=PresetError)
    return preset_from_dict(data, name=VXA_PRESET)
