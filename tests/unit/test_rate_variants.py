"""Scene-specialised rate variants against the full fused kernel and the numpy twin.

For every term that a variant can drop, the reduced rate equals the full rate to
round-off on a state where that term vanishes (zero gravity; a flow along a periodic
axis with no variation along it, for advection and continuity; a field without
variation along a one-cell periodic axis; a component that is zero and undriven), and
differs from it where the term does not vanish (so the comparison is not vacuous).
Each variant also matches the independent numpy twin with the same switches on a
random state.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pde_powder.physics import fv_kernel as K
from pde_powder.physics.rate_variants import RateTerms, render_variant, specialised_rate

from .test_kernel import BC_CASES, F, P, W, _boundaries, _material, _random_state

DX = np.array([0.004, 0.003, 0.005])
G = np.array([0.3, -0.2, -9.81])
POWDER, NEWTONIAN = K.KIND_POWDER, K.KIND_NEWTONIAN


def _rate(terms, state, t, dx, g, mat, bc_kind, bc_par):
    return specialised_rate(terms)(state, t, dx, g, mat, bc_kind, bc_par)


def _periodic(bcs):
    return tuple(bcs[2 * a] == P for a in range(3))


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


# Each all-terms variant is its own compile (material and periodic axes are compile-time
# constants). The material switch acts in the pressure law and viscosities, the periodic
# switches in the ghost fill and the wall masking of the fluxes, so each value of each
# switch is covered once, in 4 cases rather than the 8 of the full product: each periodic
# pattern of BC_CASES once, each material twice.
ALL_TERMS_CASES = [(POWDER, BC_CASES[0]), (NEWTONIAN, BC_CASES[1]), (POWDER, BC_CASES[2]),
                   (NEWTONIAN, BC_CASES[3])]


@pytest.mark.parametrize("kind, bcs", ALL_TERMS_CASES,
                         ids=["powder-device", "newtonian-plates", "powder-periodic",
                              "newtonian-mixed"])
def test_all_terms_variant_is_bit_identical_to_the_full_kernel(kind, bcs):
    """With every switch on, the variant is the full kernel (same expression order)."""
    rng = np.random.default_rng(11)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(kind)
    terms = RateTerms(powder=kind == POWDER, periodic=_periodic(bcs))
    for t in (0.0, 0.3):
        np.testing.assert_array_equal(
            _rate(terms, state, t, DX, G, mat, bc_kind, bc_par),
            K.evolution_rate(state, t, DX, G, mat, bc_kind, bc_par))


def test_viscous_switch_is_honoured_like_the_full_kernel():
    rng = np.random.default_rng(12)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    mat = _material(POWDER)
    mat[K.MAT_VISCOUS] = 0.0
    np.testing.assert_array_equal(
        _rate(RateTerms(powder=True), state, 0.2, DX, G, mat, bc_kind, bc_par),
        K.evolution_rate(state, 0.2, DX, G, mat, bc_kind, bc_par))


# ---------------------------------------------------------------------------- gravity
def test_no_gravity_variant_equals_full_rate_at_zero_gravity_and_twin():
    rng = np.random.default_rng(13)
    state = _random_state(rng)
    bc_kind, bc_par = _boundaries(BC_CASES[0])
    mat = _material(POWDER)
    terms = RateTerms(powder=True, gravity=False)
    zero = np.zeros(3)
    _close(_rate(terms, state, 0.4, DX, zero, mat, bc_kind, bc_par),
           K.evolution_rate(state, 0.4, DX, zero, mat, bc_kind, bc_par))
    # the variant ignores g: it is the twin at g = 0 whatever g is passed
    _close(_rate(terms, state, 0.4, DX, G, mat, bc_kind, bc_par),
           K.evolution_rate_np(state, 0.4, DX, zero, mat, bc_kind, bc_par))


# ------------------------------------------------------------------ advection, continuity
def _unidirectional_state(rng, shape=(4, 6, 5)):
    """v = (v_x(y, z), 0, 0), eps(y, z): with x periodic, the mass flux and the momentum
    advection cancel exactly (nothing varies along the flow)."""
    state = np.zeros((4,) + shape)
    state[0] = 0.55 + 0.05 * rng.random((1,) + shape[1:])
    state[1] = 0.1 * rng.standard_normal((1,) + shape[1:])
    return state


ADVECTION_CASES = [
    (POWDER, RateTerms(powder=True, advection=False, periodic=(True, False, False))),
    (NEWTONIAN, RateTerms(powder=False, continuity=False, periodic=(True, False, False))),
]


@pytest.mark.parametrize("kind, terms", ADVECTION_CASES, ids=["stokes-powder",
                                                             "incompressible-newtonian"])
def test_dropped_transport_terms_equal_full_rate_where_they_vanish(kind, terms):
    rng = np.random.default_rng(14)
    bc_kind, bc_par = _boundaries([P, P, W, W, W, F])
    bc_par[2:5, 1:4] = [1.0, 0.0, 0.0]  # the walls slide along x: v stays along x
    mat = _material(kind)
    state = _unidirectional_state(rng)
    full = K.evolution_rate(state, 0.3, DX, G, mat, bc_kind, bc_par)
    assert np.abs(full[1]).max() > 1.0  # not vacuous: the flow is forced
    _close(_rate(terms, state, 0.3, DX, G, mat, bc_kind, bc_par), full)
    # on a general state the dropped term is not zero: the variant is its twin
    state = _random_state(rng, (4, 6, 5))
    reduced = _rate(terms, state, 0.3, DX, G, mat, bc_kind, bc_par)
    assert np.abs(reduced - K.evolution_rate(state, 0.3, DX, G, mat, bc_kind, bc_par)).max() > 1e-6
    _close(reduced, K.evolution_rate_np(state, 0.3, DX, G, mat, bc_kind, bc_par,
                                        advection=terms.advection,
                                        continuity=terms.continuity))


# ------------------------------------------------------------------ axes and components
def test_one_cell_periodic_axis_needs_no_face_loop():
    """A (1, ny, nz) field with x periodic: the variant without x faces is exact."""
    rng = np.random.default_rng(15)
    state = _random_state(rng, (1, 7, 6))
    bcs = [P, P, W, W, W, F]
    bc_kind, bc_par = _boundaries(bcs)
    mat = _material(POWDER)
    terms = RateTerms(powder=True, axes=(False, True, True), periodic=_periodic(bcs))
    reduced = _rate(terms, state, 0.3, DX, G, mat, bc_kind, bc_par)
    _close(reduced, K.evolution_rate(state, 0.3, DX, G, mat, bc_kind, bc_par))
    _close(reduced, K.evolution_rate_np(state, 0.3, DX, G, mat, bc_kind, bc_par))


PLATES_TERMS = RateTerms(powder=False, gravity=False, axes=(False, True, False),
                         periodic=(True, False, True), components=(True, True, False))


def test_plates_variant_one_axis_two_components():
    """The plates variant (only y faces, v_z not evolved) on a (1, ny, 1) state with
    v_z = 0 and walls sliding along x: equal to the full rate, which keeps v_z = 0."""
    rng = np.random.default_rng(16)
    state = _random_state(rng, (1, 12, 1))
    state[3] = 0.0
    bc_kind, bc_par = _boundaries([P, P, W, W, P, P])
    bc_par[2:4, 1:4] = [1.0, 0.0, 0.0]
    mat = _material(NEWTONIAN)
    zero = np.zeros(3)
    full = K.evolution_rate(state, 0.3, DX, zero, mat, bc_kind, bc_par)
    assert np.all(full[3] == 0.0)  # v_z really stays zero
    reduced = _rate(PLATES_TERMS, state, 0.3, DX, zero, mat, bc_kind, bc_par)
    _close(reduced, full)
    _close(reduced, K.evolution_rate_np(state, 0.3, DX, zero, mat, bc_kind, bc_par))


def test_axis_can_be_skipped_only_when_periodic():
    with pytest.raises(ValueError, match="periodic"):
        RateTerms(powder=True, axes=(False, True, True))


def test_variant_source_has_the_switches():
    src = render_variant(PLATES_TERMS)
    assert f"MATERIAL = {NEWTONIAN}\n" in src and "AXES = (False, True, False)\n" in src
    assert "PERIODIC_AT_RUN_TIME = False\n" in src and "PERIODIC = (True, False, True)\n" in src
    assert "COMPONENTS = (True, True, False)\n" in src and "GRAVITY = False\n" in src


def test_second_process_loads_the_variant_from_the_cache():
    """After this process compiled the plates variant, a fresh interpreter compiles
    nothing for it (numba reports cache hits only)."""
    rng = np.random.default_rng(17)
    state = _random_state(rng, (1, 12, 1))
    bc_kind, bc_par = _boundaries([P, P, W, W, P, P])
    _rate(PLATES_TERMS, state, 0.1, DX, np.zeros(3), _material(NEWTONIAN), bc_kind, bc_par)
    code = (
        "import numpy as np\n"
        "from pde_powder.physics.rate_variants import RateTerms, variant_module\n"
        "from tests.unit.test_rate_variants import PLATES_TERMS, _boundaries, _material\n"
        "from tests.unit.test_kernel import P, W\n"
        "m = variant_module(PLATES_TERMS)\n"
        "k, p = _boundaries([P, P, W, W, P, P])\n"
        "s = np.zeros((4, 1, 12, 1)); s[0] = 1.0\n"
        "m.evolution_rate(s, 0.1, np.ones(3), np.zeros(3), _material(0), k, p)\n"
        "fs = [m.evolution_rate, m.face_fluxes, m.fill_ghosts, m._faces_along, m.cell_pressure]\n"
        "print(sum(len(f.stats.cache_misses) for f in fs), "
        "sum(sum(f.stats.cache_hits.values()) for f in fs))\n"
    )
    root = Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root)
    misses, hits = map(int, res.stdout.split())
    assert misses == 0 and hits >= 1


def test_serial_variants_drop_only_the_parallel_flag():
    """With one numba thread the variants compile without parallel regions; the source is
    otherwise the parallel one, line for line."""
    par, ser = render_variant(PLATES_TERMS, parallel=True), render_variant(PLATES_TERMS, parallel=False)
    assert "parallel=True" in par and "parallel=True" not in ser
    assert ser == par.replace("parallel=True", "parallel=False")
    assert "def rk4_advance(" in par  # the compiled RK4 loop is part of every variant
