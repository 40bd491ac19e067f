"""The uniformly actuated SAM under Voxelyze's model and under the lattice, with drag off:
the tip after 0.5 s of the 4 Hz drive at phase 0.25 in every voxel (1 cm voxels, E 5 MPa,
rho 1000 kg/m^3, gravity on), traced at the corner voxel and at the x = 19 face.

    python -m taichi_softbot.validation.voxelyze_difference --json [--morphology catheter_2]

Runs (one batch each, through the public Simulator):
- voxel_body: the `paper-clean` model (Voxelyze's face bonds, its bond and global damping,
  no collisions) at the physical scale, Poisson's ratio 0.25 (the lattice's);
- mass_spring: the `physical` lattice with the water's drag off and Voxelyze's damping
  (bond_damping 1, global_damping 0.01, no Kelvin-Voigt), so that the damping is the same,
  joined across faces only (the preset's `joins: face`) and as the corner lattice
  (`joins: all`, which joins voxels touching along an edge or at a corner);
- each driven with gravity, gravity alone, and driven without gravity (x = 19 face trace).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np


def configs():
    from taichi_softbot import load_preset
    scale = dict(voxel_size=0.01, density=1000.0, youngs_modulus=5e6, gravity=9.81,
                 duration=0.5, sample_interval=0.005, settle_time=0.0, viscosity=0.0,
                 fluid_density=0.0, self_collision="off")
    # Poisson's ratio matched to the corner lattice's 0.25 (voxel_body uses it in torsion only)
    vb = load_preset("paper-clean").replace(poisson_ratio=0.25, **scale)
    ms = load_preset("physical").replace(**scale)
    ms_vx = ms.replace(material_viscosity=0.0, bond_damping=1.0, global_damping=0.01)
    return {"voxel_body (Voxelyze model)": vb,
            "mass_spring (Voxelyze damping, face joins)": ms_vx,
            "mass_spring (Voxelyze damping, joins all: corner lattice)": ms_vx.replace(
                joins="all")}


def run(morph_name: str = "catheter_2") -> dict:
    from taichi_softbot import Simulator
    from taichi_softbot.library import load_morphology
    from taichi_softbot.validation.cases import rest_point
    m = load_morphology(morph_name)
    out = {"morphology": morph_name, "phase": 0.25, "rows": [],
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
           "load_average_start": list(os.getloadavg())}
    ph = np.full((1,) + m.shape, 0.25)
    for label, p in configs().items():
        row = {"model": label, "engine": p.engine}
        for spec in ("x_face",):
            for key, drive, g in (("driven", True, True), ("sag", False, True),
                                  ("drive_only", True, False)):
                q = p.replace(free_end=spec, gravity=p.gravity if g else 0.0,
                              actuation_amplitude=p.actuation_amplitude if drive else 0.0)
                t0 = time.perf_counter()
                res = Simulator(q).run([m], ph)
                tr = res.trace[0]
                rest = rest_point(m, spec) * q.voxel_size
                key = f"{spec}_{key}"
                row[key + "_dz_mm"] = float((tr[-1, 3] - rest[2]) * 1e3)
                row[key + "_dx_mm"] = float((tr[-1, 1] - rest[0]) * 1e3)
                row[key + "_wall_s"] = time.perf_counter() - t0
                row["dt"], row["steps"] = res.dt, res.steps
        out["rows"].append(row)
    out["load_average_end"] = list(os.getloadavg())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--morphology", default="catheter_2")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    out = run(a.morphology)
    print(json.dumps(out, indent=None if a.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
