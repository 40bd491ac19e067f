"""The linearised lattice (validation/lattice_linear.py) that the refinement study uses: it must
be the engine's lattice to first order, so its static sag equals the engine's settled sag, and
its periodic response tends to the static response of the drive as the frequency goes to 0."""
import math

import numpy as np
import pytest

from taichi_softbot import Morphology, load_preset
from taichi_softbot.materials import ACTIVE, PASSIVE
from taichi_softbot.validation.cases import project_quantities
from taichi_softbot.validation.lattice_linear import linear_lattice, linear_quantities

P = load_preset("physical")


def bimorph():
    mats = np.full((8, 4, 4), PASSIVE, np.uint8)
    mats[:, :, :2] = ACTIVE
    return Morphology(mats, name="bimorph_8x4x4")


def test_linear_sag_equals_the_engines_settled_sag():
    m = bimorph()
    ll = linear_lattice(m, np.zeros(m.shape), P)
    proj, _ = project_quantities({"b": m}, P, "mass_spring", quantities=("sag_z",))
    assert ll.static_z(ll.gravity(P.gravity)) == pytest.approx(proj["b"]["sag_z"], rel=2e-3)


def test_periodic_response_tends_to_the_static_one_and_damping_is_second_order():
    m = bimorph()
    ll = linear_lattice(m, np.full(m.shape, 0.25), P)    # rest factor a cos(w t'), real
    static = 2 * abs(ll.weight @ ll.static(ll.act.imag)[:, 2])
    assert ll.periodic_z_amplitude(1e-3) == pytest.approx(static, rel=1e-9)
    w = 2 * math.pi / P.actuation_period
    undamped, damped = ll.periodic_z_amplitude(w), ll.periodic_z_amplitude(w, damped=True)
    tau = P.material_viscosity / P.youngs_modulus
    assert undamped > static                               # below resonance: amplified
    assert damped < undamped and abs(damped / undamped - 1) < 2 * (w * tau) ** 2


@pytest.mark.parametrize("volumetric", [False, True])
def test_linear_quantities_are_the_engines_at_n1(volumetric):
    """The validation quantities of the linearised lattice (validation/lattice_linear.py) are the
    engine's own: static sag, actuated tip and first z-bending mode from its time-stepped runs,
    with and without the volumetric term (which must move the actuated bend: nu 0.35 against
    the springs' 1/4)."""
    m = bimorph()
    p = P.replace(volumetric_stiffness=volumetric)
    lin = linear_quantities(m, p)
    proj, _ = project_quantities({"b": m}, p, "mass_spring",
                                 quantities=("sag_z", "actuated_tip", "mode1_hz"))
    assert lin["sag_z"] == pytest.approx(proj["b"]["sag_z"], rel=1e-4)
    assert np.allclose(lin["actuated_tip"], proj["b"]["actuated_tip"], rtol=0,
                       atol=5e-3 * np.abs(lin["actuated_tip"]).max())
    assert lin["mode1_hz"] == pytest.approx(proj["b"]["mode1_hz"], rel=5e-3)
    if volumetric:
        plain = linear_quantities(m, P)["actuated_tip"][2]
        assert lin["actuated_tip"][2] / plain - 1 > 0.05      # measured +7.9%


def test_iterative_solvers_equal_the_direct_one(monkeypatch):
    """Above DIRECT_DOFS the static loads are solved by AMG-preconditioned CG and the modes by
    LOBPCG: on a body small enough for the LU they must give the LU's answers."""
    from taichi_softbot.validation import lattice_linear

    m = bimorph()
    direct = linear_quantities(m, P)
    monkeypatch.setattr(lattice_linear, "DIRECT_DOFS", 0)
    iterative = linear_quantities(m, P)
    assert iterative["cg_iterations"], "the iterative path was not taken"
    assert iterative["sag_z"] == pytest.approx(direct["sag_z"], rel=1e-8)
    assert np.allclose(iterative["actuated_tip"], direct["actuated_tip"], rtol=1e-8, atol=1e-14)
    assert iterative["mode1_hz"] == pytest.approx(direct["mode1_hz"], rel=1e-8)


@pytest.mark.slow
def test_refined_lattice_bends_like_a_continuum_of_its_poisson_ratio():
    """A lattice of central springs on a cubic grid has Poisson's ratio 1/4 whatever is set
    (docs/engine-mass-spring.md). The actuated bend of the refined lattice (n = 3) must therefore
    converge to the FE continuum with nu = 1/4, not to the preset's nu = 0.35: the isotropic
    eigenstrain's stress E a / (1 - 2 nu) bends a bimorph more at the larger nu."""
    from taichi_softbot.validation.cases import fem_quantities

    m = bimorph()
    lat = linear_quantities(m, P.replace(nodes_per_edge=3))["actuated_tip"][2]
    fe = {nu: fem_quantities(m, P.replace(poisson_ratio=nu), 2)["actuated_tip"][2]
          for nu in (0.25, 0.35)}
    assert abs(lat / fe[0.25] - 1) < 0.02              # measured -1.2%
    assert lat / fe[0.35] - 1 < -0.03                  # measured -4.6%
    # with the volumetric term (springs at the shear modulus, the rest of lambda per cell) it
    # bends like the nu = 0.35 continuum instead
    vol = P.replace(nodes_per_edge=3, volumetric_stiffness=True)
    bulk = linear_quantities(m, vol)["actuated_tip"][2]
    assert abs(bulk / fe[0.35] - 1) < 0.015            # measured -0.8%


def test_convergence_benchmark_refuses_bad_refinements_in_one_line():
    """benchmarks/convergence.py: a malformed --fem / --linear list, both at once, an
    out-of-range --poisson-ratio, --volumetric with --fem, a --linear --volumetric below
    nu 1/4, or a malformed or unknown configuration end in one 'error:' line before anything
    is solved."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from convergence import main

    for argv in (["--fem", "1,x"], ["--linear", "0"], ["--fem", "1", "--linear", "1"],
                 ["--fem", "1", "--poisson-ratio", "0.6"], ["--poisson-ratio", "0.3"],
                 ["--fem", "1", "--volumetric"],
                 ["--linear", "1", "--volumetric", "--poisson-ratio", "0.2"],
                 ["--configs", "physical:x"], ["--configs", "physical:1:0"],
                 ["--configs", "nope:1:1"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        msg = str(e.value.code)
        assert msg.startswith("error: ") and "\n" not in msg, argv
