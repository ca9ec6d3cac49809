"""py-pde PDE class for dense compressible powder (or Newtonian) flow.

State: FieldCollection [eps (ScalarField), v (VectorField, m/s)] on a 3D
:class:`pde.CartesianGrid` spanning [0, W] x [0, L] x [0, H] (m).

The evolution rate is the fused finite-volume kernel of
:mod:`pde_powder.physics.fv_kernel` (numba, cached on disk), with its numpy
twin as :meth:`PowderFlowPDE.evolution_rate`. By default the compiled rate is a
variant specialised to the scene (:meth:`PowderFlowPDE.rate_terms`,
:mod:`pde_powder.physics.rate_variants`): only the terms, axes and velocity
components the scene needs, decided once, when the rate is built. Boundary conditions are py-pde
BC objects of :mod:`pde_powder.boundaries`; the kernel reads their
``kernel_code`` so the wall waveform is evaluated inside the compiled rate and
nothing here hard-codes which wall moves.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from pde import CartesianGrid, FieldCollection
from pde.pdes.base import PDEBase

from ..boundaries import bc_data_for_wall
from ..boundaries.walls import PowderWallBC
from ..physics import fv_kernel as K
from ..physics import materials, wall_rules
from ..physics import stick_layer as S
from ..physics.rate_variants import RateTerms, specialised_rate
from . import limits

SIDES = ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")
PYPDE_SIDE = {"x_lo": "x-", "x_hi": "x+", "y_lo": "y-", "y_hi": "y+", "z_lo": "z-", "z_hi": "z+"}


def make_grid(scene) -> CartesianGrid:
    """Cartesian grid of a scene: bounds [0, size_a] (m), cells, periodic axes."""
    bounds = [(0.0, float(s)) for s in scene.box.size]
    return CartesianGrid(bounds, list(scene.grid.cells), periodic=list(scene.periodic))


def pack_material(material) -> np.ndarray:
    """Material parameters as the float vector the kernels read (the packing of its kind in
    :data:`pde_powder.physics.materials.MATERIAL_KINDS`; MAT_* indices there)."""
    return materials.pack_material(material)


def pack_boundaries(bcs) -> tuple[np.ndarray, np.ndarray]:
    """(bc_kind (6,), bc_par (6, 7)) of py-pde boundary conditions ``bcs`` of the velocity,
    each side periodic or a :class:`~pde_powder.boundaries.walls.PowderWallBC`; the codes are
    checked against :data:`pde_powder.physics.wall_rules.WALL_KINDS`."""
    kind = np.zeros(6, dtype=np.int64)
    par = np.zeros((6, wall_rules.BC_PAR_SIZE))
    par[:, 1] = 1.0
    par[:, 5] = 1.0
    for axis, bc_axis in enumerate(bcs):
        for upper, bc in ((False, bc_axis.low), (True, bc_axis.high)):
            side = 2 * axis + int(upper)
            if bc.periodic:
                kind[side] = wall_rules.BC_PERIODIC
            elif isinstance(bc, PowderWallBC):
                kind[side], par[side] = bc.kernel_code()
            else:
                raise TypeError(
                    f"side {SIDES[side]}: {bc!r} is not a pde_powder boundary operator; "
                    "use moving_wall, no_slip, free_surface or periodic"
                )
    wall_rules.check_boundary_codes(kind, par, names=tuple(f"walls.{s}" for s in SIDES))
    return kind, par


class PowderFlowPDE(PDEBase):
    """Continuity + momentum with a frictional (powder) or Newtonian stress.

    Args:
        material: a scene material (``PowderMaterial`` or ``NewtonianMaterial``)
        walls: mapping side name (``x_lo`` ... ``z_hi``) -> py-pde BC data for v
            (use :func:`pde_powder.boundaries.bc_data_for_wall`)
        gravity: (3,) m/s^2
        rate (str): implementation behind :meth:`evolution_rate` (py-pde's numpy
            backend): ``"numba"`` (compiled kernel, default) or ``"numpy"`` (twin)
        inertia (bool): keep the advective momentum transport (False: Stokes flow)
        incompressible (bool): freeze eps (no continuity update)
        zero_velocity (3 bools): velocity components that are zero everywhere in the
            initial state (the scene knows; a component also undriven by walls and
            gravity along a one-cell periodic axis then stays zero and is not evolved)
        specialise (bool): compile only the terms the PDE needs (False: full kernel)
        stick_layers (6 bools, sides x_lo ... z_hi): sides whose first cell layer carries
            the wall velocity (:mod:`pde_powder.physics.stick_layer`): its rate of v is the
            wall acceleration and the post-step hook (:meth:`make_post_step_hook`) sets it
            to the wall velocity after every step
    """

    explicit_time_dependence = True

    def __init__(self, material, walls: dict[str, Any], gravity=(0.0, 0.0, -9.81), *,
                 rate: str = "numba", inertia: bool = True, incompressible: bool = False,
                 zero_velocity=(False, False, False), specialise: bool = True,
                 stick_layers=(False,) * 6):
        super().__init__()
        self.material = material
        self.walls = dict(walls)
        self.gravity = np.array(gravity, dtype=float)
        if rate not in ("numba", "numpy"):
            raise ValueError(f"rate = {rate!r}; allowed: 'numba', 'numpy'")
        self.rate = rate
        self.mat = pack_material(material)
        self.inertia = bool(inertia)
        self.incompressible = bool(incompressible)
        self.zero_velocity = tuple(bool(z) for z in zero_velocity)
        self.specialise = bool(specialise)
        self.stick_layers = tuple(bool(x) for x in stick_layers)
        if len(self.stick_layers) != 6:
            raise ValueError(f"stick_layers needs 6 entries ({', '.join(SIDES)})")
        #: the solver whose steps the post-step hook follows (:meth:`bind_solver`)
        self.solver = None
        self._codes_cache: dict[Any, tuple] = {}
        self._rate_cache: dict[Any, Any] = {}

    @classmethod
    def from_scene(cls, scene, **kwargs) -> "PowderFlowPDE":
        """Build the PDE of a scene (material, walls, gravity)."""
        walls = {side: bc_data_for_wall(getattr(scene.walls, side)) for side in SIDES}
        model = scene.model
        opts = {"inertia": model.inertia, "incompressible": model.incompressible,
                "specialise": model.specialise,
                "zero_velocity": tuple(v == 0.0 for v in scene.initial.velocity),
                "stick_layers": tuple(bool(getattr(getattr(scene.walls, side), "stick_layer",
                                                   None)) for side in SIDES)}
        opts.update(kwargs)
        return cls(scene.material, walls, scene.gravity, **opts)

    # ------------------------------------------------------------------
    def velocity_bcs(self, grid: CartesianGrid):
        """py-pde boundary conditions of the velocity on ``grid``."""
        data = {PYPDE_SIDE[s]: self.walls[s] for s in SIDES}
        return grid.get_boundary_conditions(data, rank=1)

    def kernel_codes(self, grid: CartesianGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(dx, bc_kind, bc_par) arrays for the fused kernel on ``grid`` (unknown boundary
        codes raise ValueError here, before any kernel is built)."""
        key = (grid.shape, tuple(grid.axes_bounds), tuple(grid.periodic))
        if key not in self._codes_cache:
            kind, par = pack_boundaries(self.velocity_bcs(grid))
            dx = np.array(grid.discretization, dtype=float)
            self._codes_cache[key] = (dx, kind, par)
        return self._codes_cache[key]

    def kernel_args(self, grid: CartesianGrid) -> tuple:
        """All arguments after (state_data, t) of the kernel functions."""
        dx, kind, par = self.kernel_codes(grid)
        return dx, self.gravity, self.mat, kind, par

    # ------------------------------------------------------------------
    def rate_terms(self, grid: CartesianGrid) -> tuple[RateTerms, dict[str, str]]:
        """The terms of the compiled rate on ``grid`` and, per term, why.

        Returns (terms, reasons): ``reasons`` maps "material", "gravity", "advection",
        "continuity", "axis x|y|z" and "component vx|vy|vz" to a sentence.
        """
        dx, kind, par = self.kernel_codes(grid)
        code = int(self.mat[K.MAT_KIND])
        why: dict[str, str] = {}
        why["material"] = {
            K.KIND_POWDER: "powder: pressure law, J2 invariant and frictional viscosities",
            K.KIND_MU_I: "mu-i: powder pressure law, J2 invariant and mu(I) viscosities",
        }.get(code, "newtonian: constant viscosity, no frictional invariants")
        gravity = bool(np.any(self.gravity != 0.0))
        why["gravity"] = (f"on: g = {tuple(float(x) for x in self.gravity)} m/s^2" if gravity
                          else "dropped: gravity is zero")
        why["advection"] = ("on: inertia (model.inertia = true)" if self.inertia
                            else "dropped: Stokes flow (model.inertia = false)")
        why["continuity"] = ("dropped: eps frozen (model.incompressible = true)"
                             if self.incompressible else "on: compressible (eps evolves)")
        periodic = tuple(bool(p) for p in grid.periodic)
        axes = []
        for a in range(3):
            one_cell = grid.shape[a] == 1
            active = not (one_cell and periodic[a])
            axes.append(active)
            name = f"axis {'xyz'[a]}"
            if not active:
                why[name] = "no face loop: one periodic cell, nothing varies along it"
            else:
                walls = "periodic, no wall work" if periodic[a] else "walls"
                why[name] = f"face loop over {grid.shape[a] + 1} faces ({walls})"
        components = []
        for c in range(3):
            driven = [SIDES[side] for side in range(6)
                      if kind[side] != K.BC_PERIODIC and par[side, 0] * par[side, 1 + c] != 0.0]
            reasons = []
            if axes[c]:
                reasons.append(f"it can vary along its own axis {'xyz'[c]} (face loop)")
            if not self.zero_velocity[c]:
                reasons.append("the initial velocity has it (or is not known)")
            if self.gravity[c] != 0.0:
                reasons.append("gravity has it")
            if driven:
                reasons.append(f"moving walls drive it ({', '.join(driven)})")
            components.append(bool(reasons))
            name = f"component v{'xyz'[c]}"
            why[name] = ("evolved: " + "; ".join(reasons) if reasons else
                         "not evolved: starts at zero and nothing drives it, stays zero")
        terms = RateTerms(code=code, gravity=gravity, advection=self.inertia,
                          continuity=not self.incompressible, axes=tuple(axes),
                          periodic=periodic, components=tuple(components))
        return terms, why

    def compiled_rate(self, grid: CartesianGrid):
        """The compiled rate function (state_data, t, *kernel_args) used on ``grid``:
        the scene-specialised variant, or the full fused kernel when ``specialise`` is
        False and nothing is dropped on purpose (inertia, incompressible)."""
        key = (grid.shape, tuple(grid.axes_bounds), tuple(grid.periodic))
        if key not in self._rate_cache:  # decided once per grid, not per step
            if not self.specialise:
                if not self.inertia or self.incompressible:
                    raise ValueError(
                        "model.specialise = false needs model.inertia = true and "
                        "model.incompressible = false (the full kernel has all terms)")
                self._rate_cache[key] = K.evolution_rate
            else:
                self._rate_cache[key] = specialised_rate(self.rate_terms(grid)[0])
        return self._rate_cache[key]

    def evolution_rate(self, state: FieldCollection, t: float = 0) -> FieldCollection:
        """d[eps, v]/dt (1/s, m/s^2) evaluated with the implementation ``self.rate``."""
        args = self.kernel_args(state.grid)
        if self.rate == "numba":
            data = self.compiled_rate(state.grid)(state.data, float(t), *args)
        else:
            data = K.evolution_rate_np(state.data, float(t), *args, advection=self.inertia,
                                       continuity=not self.incompressible)
        layers = self.stick_arrays(state.grid)
        if layers is not None:
            impose = S.impose_rate if self.rate == "numba" else S.impose_rate_np
            impose(data, *layers, float(t))
        out = state.copy()
        out.data[...] = data
        return out

    def make_evolution_rate(self, state: FieldCollection, backend="numba"):
        """Compiled rhs(state_data, t) for py-pde's numba backend."""
        dx, gravity, mat, kind, par = self.kernel_args(state.grid)
        rate = self.compiled_rate(state.grid)
        layers = self.stick_arrays(state.grid)
        if layers is None:
            @numba.njit
            def rhs(state_data, t):
                return rate(state_data, t, dx, gravity, mat, kind, par)

            return rhs
        cells, spar = layers
        impose = S.impose_rate

        @numba.njit
        def rhs_layers(state_data, t):
            return impose(rate(state_data, t, dx, gravity, mat, kind, par), cells, spar, t)

        return rhs_layers

    # ------------------------------------------------------------------
    def stick_arrays(self, grid: CartesianGrid):
        """(cells, spar) of the stick layers on ``grid`` (:mod:`~pde_powder.physics.
        stick_layer`), or None when no side has one; ValueError naming the key when a layer
        is on a side that is not a wall or the grid is too thin for it."""
        if not any(self.stick_layers):
            return None
        key = ("stick", grid.shape, tuple(grid.axes_bounds), tuple(grid.periodic))
        if key not in self._codes_cache:
            dx, kind, par = self.kernel_codes(grid)
            names = tuple(f"walls.{s}.stick_layer" for s in SIDES)
            for side in range(6):
                if self.stick_layers[side] and kind[side] != wall_rules.BC_WALL:
                    raise ValueError(f"{names[side]}: a stick layer needs a wall (moving or "
                                     f"no_slip), side code {kind[side]} is "
                                     f"{wall_rules.allowed_codes()[int(kind[side])]!r}")
            spar = S.pack_layers(self.stick_layers, par)
            walled = tuple(bool(k != wall_rules.BC_PERIODIC) for k in kind)
            cells = S.layer_cells(grid.shape, self.stick_layers, spar, walled, names)
            self._codes_cache[key] = (cells, spar)
        return self._codes_cache[key]

    def impose_stick_layers(self, data: np.ndarray, t: float, grid: CartesianGrid) -> None:
        """Set the stick layers' velocities in ``data`` (4, nx, ny, nz) to their walls'
        velocity just after ``t`` (s), in place (nothing without layers)."""
        layers = self.stick_arrays(grid)
        if layers is not None:
            S.impose_velocity_np(data, *layers, float(t))

    def bind_solver(self, solver) -> None:
        """Tell the PDE which solver steps it: py-pde's fixed-step loops call the post-step
        hook with the time at the start of the step, its adaptive ones (and ours) with the
        time at the end; the hook reads which from the solver when it is made."""
        self.solver = solver

    def make_post_step_hook(self, state: FieldCollection, backend="numpy"):
        """py-pde post-step hook: after every step the stick layers carry their walls'
        velocity just after the step's end (so a square-wave switch on a step's end takes
        effect from the next step on). Raises NotImplementedError without stick layers
        (py-pde then uses no hook) and RuntimeError when no solver is bound
        (:meth:`bind_solver`; :func:`pde_powder.stepping.make_solver` binds it)."""
        layers = self.stick_arrays(state.grid)
        if layers is None:
            raise NotImplementedError("no stick layers: no post-step hook")
        if self.solver is None:
            raise RuntimeError(
                "PowderFlowPDE with stick layers: make the solver with "
                "pde_powder.stepping.make_solver (or call pde.bind_solver(solver)) so that "
                "the post-step hook knows when a step ends")
        adaptive = bool(getattr(self.solver, "adaptive", False))
        offset = 0.0 if adaptive else float(self.solver.info["dt"])
        cells, spar = layers
        impose = S.impose_velocity  # compiled: py-pde's numba backend jit-compiles the hook

        def hook(state_data, t, post_step_data):
            impose(state_data, cells, spar, t + offset)
            return state_data, post_step_data

        return hook, 0.0

    def stick_layer_forces(self, state: FieldCollection, t: float = 0.0) -> dict[str, np.ndarray]:
        """Constraint force (N, 3) on the stick layer of each side that has one: the force
        the wall applies to hold it (:func:`~pde_powder.physics.stick_layer.
        constraint_forces`, with the unconstrained rate of the numpy twin)."""
        layers = self.stick_arrays(state.grid)
        if layers is None:
            return {}
        free = K.evolution_rate_np(state.data, float(t), *self.kernel_args(state.grid),
                                   advection=self.inertia, continuity=not self.incompressible)
        volume = float(np.prod(state.grid.discretization))
        forces = S.constraint_forces_np(state.data[0], free, *layers, float(t),
                                        self.material.rho_s, volume)
        return {SIDES[s]: forces[s] for s in range(6) if self.stick_layers[s]}

    # ------------------------------------------------------------------
    def face_fluxes(self, state: FieldCollection, t: float = 0.0):
        """Face fluxes (fx, fy, fz) of the scheme: component 0 volume-fraction flux
        (m/s), 1..3 momentum flux (Pa); numpy twin, for diagnostics."""
        return K.face_fluxes_np(state.data, float(t), *self._flux_args(state.grid),
                                advection=self.inertia)

    def _flux_args(self, grid):
        dx, gravity, mat, kind, par = self.kernel_args(grid)
        return dx, mat, kind, par

    def pressure_stiffness(self, eps: np.ndarray) -> np.ndarray:
        """dP/deps (Pa) of the material at the volume fractions ``eps``."""
        return limits.pressure_stiffness(self.material, eps)

    def stability_limits(self, state: FieldCollection, t: float = 0.0) -> dict[str, float]:
        """Explicit step limits (s): advective, acoustic and viscous
        (:func:`pde_powder.model.limits.explicit_step_limits`)."""
        return limits.explicit_step_limits(self, state, t)

    def face_viscosities(self, state: FieldCollection, t: float = 0.0):
        """[(mu, kap) on x-, y-, z-faces] in Pa s, computed as in the kernel (numpy)."""
        return K.face_viscosities_np(state.data, float(t), *self._flux_args(state.grid))

    # ------------------------------------------------------------------
    def mass(self, state: FieldCollection) -> float:
        """Total solid mass (kg): rho_s * sum(eps) * cell volume."""
        return float(self.material.rho_s * state.data[0].sum() * float(np.prod(state.grid.discretization)))

    def kinetic_energy(self, state: FieldCollection) -> float:
        """Total kinetic energy (J)."""
        rho = self.material.rho_s * state.data[0]
        return float(0.5 * np.sum(rho * np.sum(state.data[1:] ** 2, axis=0)) * float(np.prod(state.grid.discretization)))
