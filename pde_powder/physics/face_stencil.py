"""The face stencil of the finite-volume scheme: one source for every face loop.

On the face between the cells L and R (normal axis a) the velocity gradient is
``grad[c, b] = d v_c / d x_b`` with the compact normal difference for b = a and the mean
of the two cells' central differences for b != a; the viscous part of the momentum flux
is ``-mu (grad[a, c] + grad[c, a])`` (plus ``-lam div v`` for c = a), i.e. ``2 mu D`` with
``D = -sym(grad v)``. The face loops (:mod:`.fv_reduced` for the fused rate and its
variants, :mod:`.viscous_ops` for the frozen-viscosity operators) differ in how they load
the cell values (a 3x3 array per face, or scalars from 1D rows, which the compiler
vectorises), and in which entries they need; every entry and flux term they compute
comes from the inlined scalar functions here, so all loops give the same bits.

Flat indexing: a padded grid (nx+2, ny+2, nz+2) flattened in C order; :func:`face_layout`
gives the strides and the flat index of the left cell of face 0.
"""

from __future__ import annotations

import numba


@numba.njit(inline="always", cache=True)
def face_layout(a, shape):
    """Flat-index layout of the faces normal to axis ``a`` on a padded grid of interior
    ``shape``: strides st0, st1 of axes 0, 1 (axis 2 has stride 1), the stride along a,
    and the offsets o0, o1, o2 of the left cell of face 0."""
    st0 = (shape[1] + 2) * (shape[2] + 2)
    st1 = shape[2] + 2
    sa = st0 if a == 0 else (st1 if a == 1 else 1)
    return st0, st1, sa, (0 if a == 0 else 1), (0 if a == 1 else 1), (0 if a == 2 else 1)


@numba.njit(inline="always", cache=True)
def normal_derivative(v_left, v_right, inv_d):
    """d v / d x_a (1/s) across the face: ``(v_R - v_L) / dx_a``."""
    return (v_right - v_left) * inv_d


@numba.njit(inline="always", cache=True)
def tangential_derivative(left_minus, left_plus, right_minus, right_plus, inv_d):
    """d v / d x_b (1/s) along the face (b != a): the mean of the central differences of
    the two cells, from their neighbours at -b and +b."""
    return 0.25 * inv_d * (left_plus - left_minus + right_plus - right_minus)


@numba.njit(inline="always", cache=True)
def shear_flux(mu, g_ac, g_ca):
    """The ``2 mu D_ac`` part of the face stress (Pa): ``-mu (grad[a, c] + grad[c, a])``."""
    return -mu * (g_ac + g_ca)
