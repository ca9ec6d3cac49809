"""Scene-specialised rates: one compiled variant of :mod:`.fv_reduced` per term set.

:class:`RateTerms` says which terms a rate contains; :func:`specialised_rate` returns
the compiled ``evolution_rate(state, t, dx, gravity, mat, bc_kind, bc_par)`` of that
combination (same arguments and units as :func:`.fv_kernel.evolution_rate`).

How a variant is made and cached: the template :mod:`.fv_reduced` holds its term
switches as module constants between two marker lines. :func:`render_variant` copies
the template with those constants replaced, :func:`variant_module` writes the copy as
``<numba cache dir>/variants/fv_rate_<key>.py`` (only if missing or different, so its
time stamp, which numba's cache checks, stays put) and imports it. numba treats
module globals as compile-time constants, so the switches' branches are folded away,
and it caches the module's kernels on disk like any other file. The cache key of a
variant is therefore its file name (the term key) inside the cache folder, which is
itself named by a hash of all physics sources (:mod:`pde_powder.physics`): a second
run of the same scene compiles nothing; an edit of a kernel source starts a new
folder.

Switches (module constants of the template):

- ``MATERIAL``: the kind code of :mod:`.materials` (pressure law and viscosities), or -1:
  read ``mat[MAT_KIND]`` at run time (one branch per face);
- ``GRAVITY``: add the body force g (m/s^2);
- ``ADVECTION``: the inertial transport ``rho_s eps_f u_n v_f`` of momentum and the
  product-rule term ``-v deps/dt`` (both off together: Stokes flow, ``rho eps dv/dt =
  -div T + rho eps g``);
- ``CONTINUITY``: the volume-fraction update; off: ``deps/dt = 0`` (eps frozen at its
  initial field; the velocity divergence is not constrained);
- ``AXES[a]``: a face loop along axis a. An axis with one cell that is periodic has
  no variation, so its face fluxes cancel exactly and its tangential derivatives
  vanish exactly: the loop, the derivative column and its ghost layer are skipped;
- ``PERIODIC[a]``: periodic axis (ghost copy, no wall masking of the mass flux), or, with
  ``PERIODIC_AT_RUN_TIME``, read from ``bc_kind`` at every call;
- ``COMPONENTS[c]``: velocity component c is evolved; a dropped component is one that
  stays identically zero (its rate is written as 0).
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numba

from . import cache_lock
from .materials import KIND_NEWTONIAN, KIND_POWDER, material_kind

TEMPLATE = Path(__file__).with_name("fv_reduced.py")
_BLOCK = re.compile(r"# >>> terms[^\n]*\n.*?# <<< terms\n", re.S)
#: the compiled RK4 time loop, appended to every variant below its ``rate`` import block
LOOP_TEMPLATE = Path(__file__).with_name("rk_loop.py")
_RATE_IMPORT = "# <<< rate\n"

_LOADED: dict[str, object] = {}


@dataclass(frozen=True)
class RateTerms:
    """The terms of a compiled rate (all True: the full rate of the given material).

    Attributes:
        powder (bool): a frictional material (True) or the Newtonian fluid (False); the
            frictional kind is ``code``
        gravity (bool): body force g
        advection (bool): inertial momentum transport (False: Stokes flow)
        continuity (bool): volume-fraction update (False: eps frozen)
        axes (3 bools): face loop along x, y, z (False only for a one-cell periodic axis)
        periodic (3 bools): periodic axes
        components (3 bools): evolved velocity components (False: stays identically 0)
        code (int or None): the material kind code of :mod:`.materials`; None: powder
            (``powder`` True) or newtonian. A code given sets ``powder`` to
            ``code != KIND_NEWTONIAN``.
    """

    powder: bool = True
    gravity: bool = True
    advection: bool = True
    continuity: bool = True
    axes: tuple[bool, bool, bool] = (True, True, True)
    periodic: tuple[bool, bool, bool] = (False, False, False)
    components: tuple[bool, bool, bool] = (True, True, True)
    code: int | None = None

    def __post_init__(self):
        if self.code is not None:
            object.__setattr__(self, "code", material_kind(self.code).code)
            object.__setattr__(self, "powder", self.code != KIND_NEWTONIAN)
        for name in ("axes", "periodic", "components"):
            value = tuple(bool(x) for x in getattr(self, name))
            if len(value) != 3:
                raise ValueError(f"RateTerms.{name} must have three entries, got {value}")
            object.__setattr__(self, name, value)
        for a in range(3):
            if not self.axes[a] and not self.periodic[a]:
                raise ValueError(f"RateTerms: axis {'xyz'[a]} can only be skipped when it is "
                                 "periodic (a one-cell periodic axis has no variation)")

    @property
    def key(self) -> str:
        """Short name of the combination, e.g. ``powder-g1a1c1-axes111-per000-v111``."""
        bits = lambda t: "".join("1" if x else "0" for x in t)  # noqa: E731
        name = material_kind(self.material).name.replace("-", "_")
        return (f"{name}-g{int(self.gravity)}"
                f"a{int(self.advection)}c{int(self.continuity)}-axes{bits(self.axes)}"
                f"-per{bits(self.periodic)}-v{bits(self.components)}")

    @property
    def material(self) -> int:
        """The material kind code of :mod:`.materials` that the variant compiles in."""
        if self.code is not None:
            return self.code
        return KIND_POWDER if self.powder else KIND_NEWTONIAN

    def is_full(self) -> bool:
        """True if no term is dropped (the variant computes what fv_kernel computes)."""
        return (self.gravity and self.advection and self.continuity and all(self.axes)
                and all(self.components))


def serial_variants() -> bool:
    """True when numba runs one thread (``NUMBA_NUM_THREADS=1``, as in the tests): the
    variants are then compiled without parallel regions (less to compile, the same loops,
    and one thread gains nothing from a parallel region); their files get the suffix
    ``_serial``."""
    return numba.config.NUMBA_NUM_THREADS <= 1


def render_variant(terms: RateTerms, parallel: bool | None = None) -> str:
    """Source of the variant ``terms``: the template with its switch block replaced
    (``parallel``: keep the template's parallel loops; default ``not serial_variants()``)."""
    block = (
        "# >>> terms (generated by pde_powder.physics.rate_variants for "
        f"{terms.key})\n"
        f"MATERIAL = {terms.material}\n"
        f"GRAVITY = {terms.gravity}\n"
        f"ADVECTION = {terms.advection}\n"
        f"CONTINUITY = {terms.continuity}\n"
        f"AXES = {terms.axes}\n"
        "PERIODIC_AT_RUN_TIME = False\n"
        f"PERIODIC = {terms.periodic}\n"
        f"COMPONENTS = {terms.components}\n"
        "# <<< terms\n"
    )
    source = TEMPLATE.read_text(encoding="utf-8")
    new, count = _BLOCK.subn(block, source, count=1)
    if count != 1:
        raise RuntimeError(f"{TEMPLATE}: term block markers not found")
    loop = LOOP_TEMPLATE.read_text(encoding="utf-8")
    if loop.count(_RATE_IMPORT) != 1:
        raise RuntimeError(f"{LOOP_TEMPLATE}: rate import markers not found")
    # the loop's own imports (numba, np) are the template's; its rate is the variant's
    new = new + "\n\n# --- compiled time loop (from rk_loop.py)\n" + loop.split(_RATE_IMPORT)[1]
    if parallel is None:
        parallel = not serial_variants()
    return new if parallel else new.replace("parallel=True", "parallel=False")


def variants_dir() -> Path:
    """Folder of the generated variant files (inside numba's cache folder)."""
    base = numba.config.CACHE_DIR or os.path.join(tempfile.gettempdir(), "pde_powder_numba")
    return Path(base) / "variants"


def _write_if_changed(path: Path, text: str) -> None:
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return  # keep the time stamp: numba's cache index is keyed on it
    path.parent.mkdir(parents=True, exist_ok=True)
    # write and rename, so a concurrent run never imports half a file
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


def variant_module(terms: RateTerms):
    """The imported module of the variant ``terms`` (generated on first use)."""
    serial = serial_variants()
    key = terms.key + ("-serial" if serial else "")
    if key in _LOADED:
        return _LOADED[key]
    name = "fv_rate_" + key.replace("-", "_")
    path = variants_dir() / f"{name}.py"
    with cache_lock.held(f"{path}.lock"):  # a second writer would change its time stamp
        _write_if_changed(path, render_variant(terms, parallel=not serial))
    spec = importlib.util.spec_from_file_location(f"pde_powder_variant_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    _LOADED[key] = module
    return module


def specialised_rate(terms: RateTerms):
    """Compiled ``evolution_rate(state, t, dx, gravity, mat, bc_kind, bc_par)`` of the
    variant ``terms`` (d[eps, v]/dt in 1/s and m/s^2; compiled on first call, then
    loaded from the disk cache)."""
    return variant_module(terms).evolution_rate
