"""Voxelyze / VoxCAD / voxcraft-sim VXA files: a morphology, its phase offsets and the physics.

A VXA file is XML: ``<VXA>`` holds ``<Simulator>`` (integration, damping, collisions, stop
condition), ``<Environment>`` (boundary conditions, gravity, thermal drive) and ``<VXC>`` (the
lattice, a palette of materials and the voxel structure). In ``<Structure
Compression="ASCII_READABLE">`` each ``<Data><Layer>`` is one z layer of digits, x fastest then y;
each digit is a palette index, which we read as our material id (as in the authors' files). The
optional ``<PhaseOffset>`` has one layer per z of nx*ny comma-separated offsets in cycles.

The drive maps onto Voxelyze's thermal model: an active material has a non-zero CTE and the
environment temperature swings by ``TempAmplitude`` with period ``TempPeriod``, so a voxel's
linear strain amplitude is CTE * TempAmplitude (the paper: 0.01 * 14.4714 = 0.144714). The
clamp is written as box boundary conditions with all six DOF fixed. Preset values that VXA
cannot express (engine, settle/duration split, exact self-collision mode, ...) travel in a
``<TaichiSoftbot>`` element that Voxelyze and voxcraft-sim ignore.
"""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ..errors import MorphologyError
from ..materials import EMPTY, MATERIALS, PASSIVE
from ..morphology import Morphology

ACTIVE_CTE = 0.01        # 1/K, the authors' active-material expansion coefficient
TEMP_BASE = 25.0         # deg C, Voxelyze's base temperature (only differences matter)
DOF_ALL = 63             # Voxelyze bit mask: x, y, z translation and rotation all fixed
EXT_TAG = "TaichiSoftbot"
EXT_VERSION = "1"
_REL = 1e-12             # relative tolerance under which a derived value equals the stored one


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------
class _X:
    """A tiny XML element for writing (ElementTree cannot emit CDATA sections)."""

    def __init__(self, tag, text=None, cdata=False, **attrs):
        self.tag, self.text, self.cdata, self.attrs, self.children = tag, text, cdata, attrs, []

    def add(self, tag, text=None, cdata=False, **attrs) -> "_X":
        child = _X(tag, text, cdata, **attrs)
        self.children.append(child)
        return child

    def lines(self, depth=0) -> list[str]:
        pad = "  " * depth
        attrs = "".join(f" {k}={quoteattr(str(v))}" for k, v in self.attrs.items())
        if not self.children:
            if self.text is None:
                return [f"{pad}<{self.tag}{attrs}/>"]
            body = f"<![CDATA[{self.text}]]>" if self.cdata else escape(str(self.text))
            return [f"{pad}<{self.tag}{attrs}>{body}</{self.tag}>"]
        out = [f"{pad}<{self.tag}{attrs}>"]
        for c in self.children:
            out += c.lines(depth + 1)
        return out + [f"{pad}</{self.tag}>"]


def _num(v) -> str:
    """Shortest text that reads back to exactly the same float (or the int itself)."""
    if isinstance(v, (bool, np.bool_)):
        return "1" if v else "0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def _rgb(hex_color: str) -> tuple[float, float, float]:
    h = hex_color.lstrip("#")
    try:
        return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))  # type: ignore[return-value]
    except ValueError:
        return (0.6, 0.6, 0.6)


def fixed_boxes(fixed: np.ndarray) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Cover a boolean mask with boxes ((x0, y0, z0), (x1, y1, z1)), upper bounds exclusive.

    A mask that is itself a box (the x=0 slab) gives one box; otherwise one box per run of
    consecutive x along each (y, z) row, which covers any mask exactly.
    """
    idx = np.argwhere(fixed)
    if len(idx) == 0:
        return []
    lo, hi = idx.min(0), idx.max(0) + 1
    if fixed[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]].all():
        return [(tuple(int(v) for v in lo), tuple(int(v) for v in hi))]
    boxes = []
    nx, ny, nz = fixed.shape
    for z in range(nz):
        for y in range(ny):
            row = fixed[:, y, z]
            x = 0
            while x < nx:
                if row[x]:
                    x0 = x
                    while x < nx and row[x]:
                        x += 1
                    boxes.append(((x0, y, z), (x, y + 1, z + 1)))
                else:
                    x += 1
    return boxes


def _material_values(mid: int, preset) -> dict:
    mat = MATERIALS.get(mid)
    pick = lambda own, default: default if own is None else own  # noqa: E731
    return {
        "E": pick(getattr(mat, "youngs_modulus", None), preset.youngs_modulus),
        "density": pick(getattr(mat, "density", None), preset.density),
        "nu": pick(getattr(mat, "poisson_ratio", None), preset.poisson_ratio),
    }


def to_xml(m: Morphology, phases=None, preset=None, cte: float = ACTIVE_CTE) -> str:
    """The VXA text of morphology `m` with optional phase offsets [nx, ny, nz] (cycles) and the
    physical setup of `preset` (a Preset or preset name; default "paper")."""
    from ..preset import Preset, load_preset

    if not isinstance(preset, Preset):
        preset = load_preset() if preset is None else load_preset(preset)
    m.validate()
    nx, ny, nz = m.shape
    ids = sorted(set(np.unique(m.materials).tolist()) - {EMPTY})
    if ids and max(ids) > 9:
        raise MorphologyError(f"{m._where()}material id {max(ids)} cannot be written as one "
                              f"ASCII_READABLE digit (ids 0..9 only)")
    if phases is not None:
        phases = np.asarray(phases, dtype=np.float64)
        if phases.shape != m.shape:
            raise MorphologyError(f"{m._where()}phases have shape {phases.shape}, expected "
                                  f"{m.shape}")
        if not np.all(np.isfinite(phases)):
            raise MorphologyError(f"{m._where()}phases contain NaN or infinite values")
    if not cte > 0:
        raise MorphologyError(f"active-material CTE must be positive, got {cte!r}")
    temp_amp = preset.actuation_amplitude / cte   # K: CTE * TempAmplitude = strain amplitude

    root = _X("VXA", Version="1.1")
    sim = root.add("Simulator")
    integ = sim.add("Integration")
    integ.add("Integrator", 0)
    integ.add("DtFrac", _num(preset.dt_fraction))
    damp = sim.add("Damping")
    damp.add("BondDampingZ", _num(preset.bond_damping))
    damp.add("ColDampingZ", _num(preset.collision_damping))
    damp.add("SlowDampingZ", _num(preset.global_damping))
    col = sim.add("Collisions")
    col.add("SelfColEnabled", _num(preset.self_collision != "off"))
    col.add("ColSystem", 3)            # surface voxels within a horizon, as the authors ran
    col.add("CollisionHorizon", 2)
    stop = sim.add("StopCondition")
    stop.add("StopConditionType", 2)   # 2: stop after a simulated time
    stop.add("StopConditionValue", _num(preset.total_time))
    stop.add("ActuationStartTime", _num(preset.settle_time))
    formula = stop.add("StopConditionFormula").add("mtSUB")   # voxcraft-sim: stop when t - T > 0
    formula.add("mtVAR", "t")
    formula.add("mtCONST", _num(preset.total_time))
    sim.add("EnableExpansion", 1)      # voxcraft-sim clips expansion unless this is on

    env = root.add("Environment")
    bcs = env.add("Boundary_Conditions")
    boxes = fixed_boxes(m.fixed_region)
    bcs.add("NumBCs", len(boxes))
    for (x0, y0, z0), (x1, y1, z1) in boxes:
        r = bcs.add("FRegion")
        r.add("PrimType", 0)           # 0: box, in fractions of the workspace
        for tag, v in (("X", x0 / nx), ("Y", y0 / ny), ("Z", z0 / nz), ("dX", (x1 - x0) / nx),
                       ("dY", (y1 - y0) / ny), ("dZ", (z1 - z0) / nz), ("Radius", 0.0)):
            r.add(tag, _num(v))
        for tag, v in (("R", 0.4), ("G", 0.6), ("B", 0.4), ("alpha", 1.0)):
            r.add(tag, _num(v))
        r.add("DofFixed", DOF_ALL)
        for tag in ("ForceX", "ForceY", "ForceZ", "TorqueX", "TorqueY", "TorqueZ", "DisplaceX",
                    "DisplaceY", "DisplaceZ", "AngDisplaceX", "AngDisplaceY", "AngDisplaceZ"):
            r.add(tag, 0)
    grav = env.add("Gravity")
    grav.add("GravEnabled", _num(preset.gravity > 0))
    grav.add("GravAcc", _num(0.0 - preset.gravity))
    grav.add("FloorEnabled", _num(bool(preset.floor)))
    th = env.add("Thermal")
    th.add("TempEnabled", 1)
    th.add("TempAmplitude", _num(temp_amp))
    th.add("TempAmp", _num(TEMP_BASE + temp_amp))   # legacy name: base + amplitude
    th.add("TempBase", _num(TEMP_BASE))
    th.add("VaryTempEnabled", 1)
    th.add("TempPeriod", _num(preset.actuation_period))
    env.add("TimeBetweenTraces", _num(preset.sample_interval))

    vxc = root.add("VXC", Version="0.94")
    lat = vxc.add("Lattice")
    lat.add("Lattice_Dim", _num(preset.voxel_size))
    for tag in ("X_Dim_Adj", "Y_Dim_Adj", "Z_Dim_Adj"):
        lat.add(tag, 1)
    for tag in ("X_Line_Offset", "Y_Line_Offset", "X_Layer_Offset", "Y_Layer_Offset"):
        lat.add(tag, 0)
    vox = vxc.add("Voxel")
    vox.add("Vox_Name", "BOX")
    pal = vxc.add("Palette")
    # Palette index = material id: ids 1..max written in order, unused ids as inert placeholders.
    top = max([i for i in MATERIALS if i != EMPTY] + ids)
    for mid in range(1, top + 1):
        mat = MATERIALS.get(mid)
        el = pal.add("Material", ID=mid)
        el.add("MatType", 0)
        el.add("Name", mat.name if mat else f"unused_{mid}")
        disp = el.add("Display")
        for tag, v in zip(("Red", "Green", "Blue"), _rgb(mat.color if mat else "#999999")):
            disp.add(tag, _num(round(v, 4)))
        disp.add("Alpha", _num(1.0))
        mech = el.add("Mechanical")
        vals = _material_values(mid, preset)
        mech.add("MatModel", 0)        # linear elastic
        mech.add("Elastic_Mod", _num(vals["E"]))
        mech.add("Plastic_Mod", 0)
        mech.add("Yield_Stress", 0)
        mech.add("FailModel", 0)
        mech.add("Fail_Stress", 0)
        mech.add("Fail_Strain", 0)
        mech.add("Density", _num(vals["density"]))
        mech.add("Poissons_Ratio", _num(vals["nu"]))
        mech.add("CTE", _num(cte if (mat is not None and mat.actuated) else 0.0))
        mech.add("MaterialTempPhase", 0)
        mech.add("uStatic", _num(preset.static_friction))
        mech.add("uDynamic", _num(preset.dynamic_friction))
    st = vxc.add("Structure", Compression="ASCII_READABLE")
    st.add("X_Voxels", nx)
    st.add("Y_Voxels", ny)
    st.add("Z_Voxels", nz)
    data = st.add("Data")
    for z in range(nz):   # x fastest, then y
        data.add("Layer", "".join(str(int(v)) for v in m.materials[:, :, z].T.reshape(-1)),
                 cdata=True)
    if phases is not None:
        po = st.add("PhaseOffset")
        for z in range(nz):
            po.add("Layer", ", ".join(repr(float(v)) for v in phases[:, :, z].T.reshape(-1)),
                   cdata=True)

    ext = root.add(EXT_TAG, Version=EXT_VERSION)
    ext.add("Name", m.name)
    ext.add("Preset", json.dumps(preset.to_dict()), cdata=True)
    if m.meta:
        from .native import _plain
        ext.add("Meta", json.dumps(_plain(m.meta)), cdata=True)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + "\n".join(root.lines()) + "\n"


def write(m: Morphology, path, phases=None, preset=None, cte: float = ACTIVE_CTE) -> None:
    """Write `m` (and phase offsets, and the physics of `preset`) as a VXA file."""
    Path(path).write_text(to_xml(m, phases=phases, preset=preset, cte=cte))


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
class _Reader:
    """Reads one VXA / VXC document; every problem is a one-line MorphologyError naming the file."""

    def __init__(self, path: Path):
        self.path = path
        try:
            text = path.read_bytes()
        except OSError as exc:
            self.fail(f"cannot read: {exc.strerror or exc}")
        try:
            self.root = ET.fromstring(text)
        except ET.ParseError as exc:
            self.fail(f"not valid XML ({exc})")
        if self.root.tag == "VXA":
            self.vxc = self.need(self.root, "VXC")
        elif self.root.tag == "VXC":
            self.vxc = self.root
        else:
            self.fail(f"root element is <{self.root.tag}>, expected <VXA> or <VXC>")

    def fail(self, msg: str):
        raise MorphologyError(f"{self.path}: {' '.join(str(msg).split())}")

    def need(self, parent, tag: str):
        el = parent.find(tag)
        if el is None:
            self.fail(f"missing <{tag}> in <{parent.tag}>")
        return el

    def number(self, parent, tag: str, required=False, kind=float):
        el = parent.find(tag) if parent is not None else None
        if el is None or el.text is None or not el.text.strip():
            if required:
                self.fail(f"missing <{tag}> in <{parent.tag if parent is not None else '?'}>")
            return None
        try:
            v = float(el.text.strip())
        except ValueError:
            self.fail(f"<{tag}> is not a number: {el.text.strip()[:40]!r}")
        if not math.isfinite(v):
            self.fail(f"<{tag}> is not finite: {v}")
        if kind is int:
            if v != int(v):
                self.fail(f"<{tag}> must be a whole number, got {v}")
            return int(v)
        return v

    # -- structure --------------------------------------------------------------------------
    def shape(self, st) -> tuple[int, int, int]:
        dims = tuple(self.number(st, t, required=True, kind=int)
                     for t in ("X_Voxels", "Y_Voxels", "Z_Voxels"))
        if min(dims) < 1:
            self.fail(f"voxel counts must be positive, got {dims}")
        return dims  # type: ignore[return-value]

    def layers(self, parent, tag: str, nz: int) -> list[str]:
        el = self.need(parent, tag)
        layers = [(layer.text or "").strip() for layer in el.findall("Layer")]
        if len(layers) != nz:
            self.fail(f"<{tag}> has {len(layers)} layers, expected {nz} (Z_Voxels)")
        return layers

    def materials(self, st, shape) -> np.ndarray:
        nx, ny, nz = shape
        comp = st.get("Compression", "ASCII_READABLE")
        if comp != "ASCII_READABLE":
            self.fail(f"Structure compression {comp!r} is not supported (use ASCII_READABLE)")
        rows = []
        for z, s in enumerate(self.layers(st, "Data", nz)):
            if len(s) != nx * ny:
                self.fail(f"Data layer z={z} has {len(s)} characters, expected {nx * ny} "
                          f"({nx} x {ny})")
            if not (s.isascii() and s.isdigit()):
                bad = next(c for c in s if not (c.isascii() and c.isdigit()))
                self.fail(f"Data layer z={z} has a non-digit material {bad!r}")
            rows.append([int(c) for c in s])
        # layer z, index x + nx*y  ->  [z, y, x]  ->  [x, y, z]
        return np.array(rows, dtype=np.uint8).reshape(nz, ny, nx).transpose(2, 1, 0)

    def phases(self, st, shape):
        if st.find("PhaseOffset") is None:
            return None
        nx, ny, nz = shape
        out = np.zeros((nz, ny * nx))
        for z, s in enumerate(self.layers(st, "PhaseOffset", nz)):
            parts = [p for p in s.replace("\n", " ").split(",")]
            if parts and not parts[-1].strip():   # tolerate one trailing comma
                parts = parts[:-1]
            if len(parts) != nx * ny:
                self.fail(f"PhaseOffset layer z={z} has {len(parts)} values, expected "
                          f"{nx * ny} ({nx} x {ny})")
            try:
                out[z] = [float(p) for p in parts]
            except ValueError:
                bad = next(p for p in parts if not _is_float(p))
                self.fail(f"PhaseOffset layer z={z} has a value that is not a number: "
                          f"{bad.strip()[:30]!r}")
            if not np.all(np.isfinite(out[z])):
                self.fail(f"PhaseOffset layer z={z} has NaN or infinite values")
        return out.reshape(nz, ny, nx).transpose(2, 1, 0).copy()

    def palette(self) -> dict[int, dict]:
        pal = self.need(self.vxc, "Palette")
        out: dict[int, dict] = {}
        for pos, el in enumerate(pal.findall("Material"), start=1):
            try:
                mid = int(el.get("ID", pos))
            except ValueError:
                self.fail(f"palette material {pos} has a bad ID {el.get('ID')!r}")
            if mid in out:
                self.fail(f"palette defines material ID {mid} twice")
            mech = el.find("Mechanical")
            mt = self.number(el, "MatType", kind=int)
            out[mid] = {
                "name": (el.findtext("Name") or f"material_{mid}").strip(),
                "mat_type": 0 if mt is None else mt,
                "E": self.number(mech, "Elastic_Mod"),
                "nu": self.number(mech, "Poissons_Ratio"),
                "density": self.number(mech, "Density"),
                "cte": self.number(mech, "CTE") or 0.0,
                "u_static": self.number(mech, "uStatic"),
                "u_dynamic": self.number(mech, "uDynamic"),
                "mat_model": self.number(mech, "MatModel", kind=int),
            }
        return out

    def check_materials(self, mats: np.ndarray, palette: dict[int, dict]) -> list[int]:
        used = sorted(set(np.unique(mats).tolist()) - {EMPTY})
        unknown = [i for i in used if i not in MATERIALS]
        if unknown:
            self.fail(f"unknown material id(s) {unknown} in <Data>; known: {sorted(MATERIALS)}")
        for i in used:
            if i not in palette:
                self.fail(f"material id {i} is used in <Data> but not defined in <Palette>")
            p = palette[i]
            if p["mat_type"] != 0:
                self.fail(f"palette material {i} '{p['name']}' has MatType {p['mat_type']}; "
                          f"only single materials (0) are supported")
            if p["mat_model"] not in (None, 0):
                self.fail(f"palette material {i} '{p['name']}' has MatModel {p['mat_model']}; "
                          f"only linear elastic (0) is supported")
            active = p["cte"] != 0.0
            if active != MATERIALS[i].actuated:
                kind = "active (non-zero CTE)" if active else "passive (CTE 0)"
                self.fail(f"palette material {i} '{p['name']}' is {kind} but material id {i} is "
                          f"'{MATERIALS[i].name}' here")
        return used

    def fixed_region(self, mats: np.ndarray) -> np.ndarray:
        nx, ny, nz = mats.shape
        fixed = np.zeros(mats.shape, dtype=bool)
        env = self.root.find("Environment")
        bcs = env.find("Boundary_Conditions") if env is not None else None
        if bcs is None:
            return fixed
        # a voxel [i, i+1) (in voxels) touches a box [X, X+dX) (in workspace fractions) when the
        # open intervals overlap, as in Voxelyze; eps absorbs the fractions' rounding.
        eps = 1e-9
        cells = [np.arange(n) for n in (nx, ny, nz)]
        regions = bcs.findall("FRegion")
        count = self.number(bcs, "NumBCs", kind=int)
        if count is not None and count != len(regions):
            self.fail(f"<NumBCs> is {count} but <Boundary_Conditions> holds {len(regions)} "
                      f"<FRegion> elements")
        for k, reg in enumerate(regions):
            dof = self.number(reg, "DofFixed", kind=int) or 0
            loads = [self.number(reg, t) or 0.0 for t in
                     ("ForceX", "ForceY", "ForceZ", "TorqueX", "TorqueY", "TorqueZ",
                      "DisplaceX", "DisplaceY", "DisplaceZ", "AngDisplaceX", "AngDisplaceY",
                      "AngDisplaceZ")]
            if dof == 0:
                if any(loads):
                    self.fail(f"boundary condition {k} applies a force or displacement; "
                              f"forced regions are not supported")
                continue   # an inert region
            if dof != DOF_ALL:
                self.fail(f"boundary condition {k} fixes only some degrees of freedom "
                          f"(DofFixed {dof}); only fully fixed regions (63) are supported")
            if any(loads):
                self.fail(f"boundary condition {k} prescribes a displacement; only plain "
                          f"clamps are supported")
            prim = self.number(reg, "PrimType", required=True, kind=int)
            if prim != 0:
                self.fail(f"boundary condition {k} has PrimType {prim}; only boxes (0) are "
                          f"supported")
            lo = [self.number(reg, t) or 0.0 for t in ("X", "Y", "Z")]
            size = [self.number(reg, t) or 0.0 for t in ("dX", "dY", "dZ")]
            inside = [((c + 1) / n - a > eps) & ((a + d) - c / n > eps)
                      for c, n, a, d in zip(cells, (nx, ny, nz), lo, size)]
            fixed |= inside[0][:, None, None] & inside[1][None, :, None] & inside[2][None, None, :]
        return fixed

    # -- physics ----------------------------------------------------------------------------
    def physics(self, used: list[int], palette: dict[int, dict]) -> dict:
        """Preset values recovered from the standard Voxelyze elements (absent ones omitted)."""
        v: dict = {}
        put = lambda key, val: v.__setitem__(key, val) if val is not None else None  # noqa: E731
        put("voxel_size", self.number(self.vxc.find("Lattice"), "Lattice_Dim"))
        lat = self.vxc.find("Lattice")
        for t in ("X_Dim_Adj", "Y_Dim_Adj", "Z_Dim_Adj"):
            adj = self.number(lat, t)
            if adj not in (None, 1.0):
                self.fail(f"<{t}> is {adj}; only cubic lattices (1) are supported")
        # bulk values from the passive material if it is used, else the first used material
        ref = PASSIVE if PASSIVE in used else (used[0] if used else None)
        if ref is not None:
            p = palette[ref]
            put("youngs_modulus", p["E"])
            put("poisson_ratio", p["nu"])
            put("density", p["density"])
            put("static_friction", p["u_static"])
            put("dynamic_friction", p["u_dynamic"])
        sim = self.root.find("Simulator")
        if sim is not None:
            integ = sim.find("Integration")
            put("dt_fraction", self.number(integ, "DtFrac"))
            damp = sim.find("Damping")
            put("bond_damping", self.number(damp, "BondDampingZ"))
            put("collision_damping", self.number(damp, "ColDampingZ"))
            put("global_damping", self.number(damp, "SlowDampingZ"))
            sc = self.number(sim.find("Collisions"), "SelfColEnabled")
            if sc is not None:
                v["self_collision"] = "envelope" if sc else "off"
            stop = sim.find("StopCondition")
            settle = self.number(stop, "ActuationStartTime") or 0.0
            if self.number(stop, "StopConditionType", kind=int) == 2:
                total = self.number(stop, "StopConditionValue")
                if total is not None:
                    v["settle_time"] = settle
                    v["duration"] = total - settle
        env = self.root.find("Environment")
        if env is not None:
            grav = env.find("Gravity")
            if grav is not None:
                on = self.number(grav, "GravEnabled")
                acc = self.number(grav, "GravAcc")
                if on is not None:
                    if on and (acc or 0.0) > 0:
                        self.fail(f"<GravAcc> is {acc} (upwards); gravity must point along -z")
                    v["gravity"] = 0.0 - (acc or 0.0) if on else 0.0
                fl = self.number(grav, "FloorEnabled")
                if fl is not None:
                    v["floor"] = bool(fl)
            th = env.find("Thermal")
            if th is not None:
                put("actuation_period", self.number(th, "TempPeriod"))
                amp = self.number(th, "TempAmplitude")
                if amp is None:   # legacy files store base + amplitude as TempAmp
                    legacy = self.number(th, "TempAmp")
                    base = self.number(th, "TempBase")
                    amp = None if legacy is None else legacy - (TEMP_BASE if base is None else base)
                enabled = bool(self.number(th, "TempEnabled"))
                if enabled and not self.number(th, "VaryTempEnabled") and amp:
                    self.fail("VaryTempEnabled is 0 with a non-zero TempAmplitude: a constant "
                              "expansion is not a drive this framework models")
                ctes = sorted({abs(palette[i]["cte"]) for i in used if palette[i]["cte"] != 0})
                if len(ctes) > 1:
                    self.fail(f"active materials have different CTEs {ctes}; one drive "
                              f"amplitude is supported")
                if ctes and amp is not None:
                    v["actuation_amplitude"] = abs(ctes[0] * amp) if enabled else 0.0
            tbt = self.number(env, "TimeBetweenTraces")
            if tbt:
                v["sample_interval"] = tbt
        return v

    def extension(self) -> tuple[str | None, dict, dict]:
        ext = self.root.find(EXT_TAG)
        if ext is None:
            return None, {}, {}
        name = ext.findtext("Name")
        out = []
        for tag in ("Preset", "Meta"):
            text = ext.findtext(tag)
            if not text:
                out.append({})
                continue
            try:
                d = json.loads(text)
            except ValueError as exc:
                self.fail(f"<{EXT_TAG}><{tag}> is not valid JSON ({exc})")
            if not isinstance(d, dict):
                self.fail(f"<{EXT_TAG}><{tag}> must be a JSON object")
            out.append(d)
        return (name.strip() if name else None), out[0], out[1]


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _merge(standard: dict, stored: dict) -> dict:
    """Preset values: the stored (exact) ones where the standard elements agree with them, the
    standard ones where a Voxelyze tool changed them, and stored extras VXA cannot express."""
    out = dict(stored)
    for k, v in standard.items():
        s = stored.get(k)
        if k == "self_collision":
            same = (v == "off") == (s == "off") if s is not None else False
        elif isinstance(v, float) and isinstance(s, (int, float)) and not isinstance(s, bool):
            same = math.isclose(v, s, rel_tol=_REL, abs_tol=1e-15)
        else:
            same = v == s
        out[k] = s if same else v
    return out


def read_full(path) -> tuple[Morphology, np.ndarray | None, dict]:
    """(morphology, phase offsets [nx, ny, nz] in cycles or None, preset values as a dict).

    The dict uses Preset field names, so ``load_preset("paper").replace(**values)`` rebuilds
    the physical setup (see `read_preset`).
    """
    path = Path(path)
    r = _Reader(path)
    st = r.need(r.vxc, "Structure")
    shape = r.shape(st)
    mats = r.materials(st, shape)
    palette = r.palette()
    used = r.check_materials(mats, palette)
    phases = r.phases(st, shape)
    name, stored, meta = r.extension()
    m = Morphology(mats, name=name or path.stem, fixed_region=r.fixed_region(mats),
                   source=str(path), meta=meta)
    if m.n_voxels and not m.fixed.any():
        r.fail("no voxel lies in a fully fixed boundary condition (FRegion with DofFixed 63): "
               "nothing is clamped")
    m.validate()
    return m, phases, _merge(r.physics(used, palette), stored)


def read(path) -> Morphology:
    """The morphology of a VXA / VXC file (materials and fixed region)."""
    return read_full(path)[0]


def read_preset(path, base="paper"):
    """The Preset a VXA file describes: `base` with every value the file carries."""
    from ..preset import load_preset
    from ..errors import PresetError

    _, _, values = read_full(path)
    try:
        return load_preset(base).replace(**values)
    except TypeError as exc:
        raise PresetError(f"{path}: preset values do not fit the Preset fields ({exc})") from None
