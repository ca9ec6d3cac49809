"""Wall boundary operators as py-pde boundary conditions."""

import numpy as np
import pde
import pytest
from pde.grids.boundaries.local import BCBase

from pde_powder.boundaries import WALL_BC_CLASSES, FreeSurfaceBC, MovingWallBC
from pde_powder.physics import fv_kernel as K
from pde_powder.physics.wall_rules import BC_PAR_SIZE


def _grid():
    return pde.CartesianGrid([(0, 0.03), (0, 0.2), (0, 0.05)], [3, 4, 5])


BC_DATA = {
    "x-": {"type": "no_slip"}, "x+": {"type": "no_slip"},
    "y-": {"type": "moving_wall", "speed": 0.13, "direction": [1, 0, 0], "waveform": "square",
           "period": 1.76},
    "y+": {"type": "moving_wall", "speed": -0.13, "direction": [1, 0, 0], "waveform": "square",
           "period": 1.76},
    "z-": {"type": "no_slip"}, "z+": {"type": "free_surface"},
}


def test_every_wall_bc_is_registered_with_py_pde():
    for name, cls in WALL_BC_CLASSES.items():
        assert BCBase._conditions[name] is cls


def test_py_pde_builds_our_bcs_from_names():
    bcs = _grid().get_boundary_conditions(BC_DATA, rank=1)
    assert isinstance(bcs[1].low, MovingWallBC) and bcs[1].low.speed == 0.13
    assert isinstance(bcs[2].high, FreeSurfaceBC)
    assert bcs[1].low.copy() == bcs[1].low
    assert bcs[1].low != bcs[1].high  # different speed


def test_numpy_ghost_cells_match_kernel_ghost_cells():
    """py-pde's set_ghost_cells with our BC objects == the fused kernel's fill (faces)."""
    grid = _grid()
    rng = np.random.default_rng(0)
    v = pde.VectorField(grid, rng.standard_normal((3,) + grid.shape))
    bcs = grid.get_boundary_conditions(BC_DATA, rank=1)
    t = 0.4
    full = np.zeros((3,) + tuple(n + 2 for n in grid.shape))
    full[:, 1:-1, 1:-1, 1:-1] = v.data
    bcs.set_ghost_cells(full, args={"t": t})

    kind = np.zeros(6, dtype=np.int64)
    par = np.zeros((6, BC_PAR_SIZE))
    for axis, pair in enumerate(bcs):
        for upper, bc in ((0, pair.low), (1, pair.high)):
            kind[2 * axis + upper], par[2 * axis + upper] = bc.kernel_code()
    pad = np.zeros((4,) + full.shape[1:])
    pad[0, 1:-1, 1:-1, 1:-1] = 0.55
    pad[1:, 1:-1, 1:-1, 1:-1] = v.data
    K.fill_ghosts(pad, t, kind, par)
    # compare the face ghost layers (py-pde leaves edges to us)
    inner = slice(1, -1)
    for axis in range(3):
        for g in (0, -1):
            idx = [slice(None), inner, inner, inner]
            idx[1 + axis] = g
            np.testing.assert_allclose(full[tuple(idx)], pad[1:][tuple(idx)], atol=1e-15)


def test_compiled_virtual_points_match_numpy_ghost_cells():
    """py-pde's numba ghost-cell setter (our make_virtual_point_evaluator) == numpy path,
    at t = 0.2 s and 1.1 s (both half periods of the square wave), from one compile."""
    import numba
    from numba.typed import Dict

    grid = _grid()
    rng = np.random.default_rng(1)
    v = pde.VectorField(grid, rng.standard_normal((3,) + grid.shape))
    bcs = grid.get_boundary_conditions(BC_DATA, rank=1)
    setter = pde.backends.get_backend("numba").make_ghost_cell_setter(bcs)

    @numba.njit
    def fill(arr, t):
        args = Dict.empty(key_type=numba.types.unicode_type, value_type=numba.types.float64)
        args["t"] = t
        setter(arr, args=args)

    walls = []
    for t in (0.2, 1.1):
        full = np.zeros((3,) + tuple(n + 2 for n in grid.shape))
        full[:, 1:-1, 1:-1, 1:-1] = v.data
        full2 = full.copy()
        bcs.set_ghost_cells(full, args={"t": t})
        fill(full2, t)
        inner = slice(1, -1)
        for axis in range(3):
            for g in (0, -1):
                idx = [slice(None), inner, inner, inner]
                idx[1 + axis] = g
                np.testing.assert_allclose(full2[tuple(idx)], full[tuple(idx)], atol=1e-15,
                                           err_msg=f"t = {t}, axis {axis}, side {g}")
        assert np.abs(full[:, 1:-1, 0, 1:-1]).max() > 0  # moving wall ghosts are non-trivial
        walls.append(full[:, 1:-1, 0, 1:-1])
    assert not np.allclose(walls[0], walls[1])  # the two times see opposite wall speeds


def test_moving_wall_rejects_bad_parameters():
    grid = _grid()
    with pytest.raises(ValueError, match="period"):
        MovingWallBC(grid, 1, False, speed=0.1, direction=[1, 0, 0], waveform="square", period=0.0)
    with pytest.raises(ValueError, match="tangential"):
        MovingWallBC(grid, 1, False, speed=0.1, direction=[0, 1, 0], waveform="square", period=1.0)
    with pytest.raises(ValueError, match="rank"):
        MovingWallBC(grid, 1, False, rank=0, speed=0.1)
