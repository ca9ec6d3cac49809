"""The OpenFOAM peer case: the glycerin box as an icoFoam case, and how to run and read it.

:func:`write_case` writes the case with the same mesh as our ``glycerin-box`` run
(blockMesh, one block, uniform cells, so cell centres coincide with ours), a fixed step and
end time, nu = 1.41 / 1261 m^2/s, and the walls of the glycerin box:

* y = 0 / y = L: ``uniformFixedValue`` with a ``table`` square wave of +-v0 along x
  (y = 0 starts at +v0, y = L at -v0), switching at multiples of T/2 through a linear
  ramp of +-``RAMP_S`` (the table value at the switch is the mean 0, as our waveform);
* x = 0, x = W, z = 0: ``noSlip``; z = H: ``slip`` (flat shear-free lid);
* p: ``zeroGradient`` everywhere, pRefCell 0 (closed box).

Time: ``backward`` (second order), space: Gauss linear, PISO with 2 correctors.
:func:`foam_tools` finds the executables and the environment Debian's package needs
(``apt-get install -y openfoam``, OpenFOAM v1912: ``WM_PROJECT_DIR=/usr/share/openfoam``;
mpirun as root needs ``OMPI_ALLOW_RUN_AS_ROOT``); :func:`run_icofoam` meshes, decomposes,
runs and reconstructs; :func:`read_foam_u` reads a written velocity field.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from pde_powder.scene.builtins import H, L, T, V0, W

NU = 1.41 / 1261.0
"""float: glycerin's kinematic viscosity (m^2/s): mu 1.41 Pa s over rho 1261 kg/m^3"""
RAMP_S = 1e-6
"""float: half-width (s) of the linear ramp of the wall table at a switch"""
TOOLS = ("blockMesh", "icoFoam", "decomposePar", "reconstructPar", "mpirun")
INSTALL_HINT = ("install OpenFOAM (Debian/Ubuntu: `apt-get install -y openfoam`, "
                "OpenFOAM v1912) or run the benchmark with --tiny")


class PeerMissing(RuntimeError):
    """OpenFOAM (or one of its tools) is not installed."""


HEADER = """/*--------------------------------*- C++ -*----------------------------------*\\
  written by pde_powder benchmarks/openfoam_peer.py
\\*---------------------------------------------------------------------------*/
FoamFile
{{
    version     2.0;
    format      ascii;
    class       {cls};
    object      {obj};
}}
"""


def _vec(v) -> str:
    """OpenFOAM vector literal."""
    return "(" + " ".join(f"{x:.10g}" for x in v) + ")"


def square_table(speed: float, t_end: float) -> str:
    """OpenFOAM table of (t (speed s(t) 0 0)): +speed on (0, T/2), -speed on (T/2, T) ..."""
    rows = [(0.0, speed)]
    j = 1
    while j * T / 2 < t_end + T / 2:
        tj = j * T / 2
        before = speed * (-1) ** (j - 1)
        rows += [(tj - RAMP_S, before), (tj + RAMP_S, -before)]
        j += 1
    return "table\n        (\n" + "".join(
        f"            ({t:.10g} {_vec((s, 0.0, 0.0))})\n" for t, s in rows) + "        )"


def block_mesh_dict(grid) -> str:
    """blockMeshDict: one block of ``grid`` uniform cells over the box (m)."""
    pts = [(0, 0, 0), (W, 0, 0), (W, L, 0), (0, L, 0), (0, 0, H), (W, 0, H), (W, L, H), (0, L, H)]
    nx, ny, nz = grid
    vertices = "".join(f"    {_vec(p)}\n" for p in pts)
    return HEADER.format(cls="dictionary", obj="blockMeshDict") + f"""
convertToMeters 1;

vertices
(
{vertices});

blocks
(
    hex (0 1 2 3 4 5 6 7) ({nx} {ny} {nz}) simpleGrading (1 1 1)
);

edges ();

boundary
(
    wallYlo {{ type wall; faces ((0 1 5 4)); }}
    wallYhi {{ type wall; faces ((3 7 6 2)); }}
    wallsX  {{ type wall; faces ((0 4 7 3) (1 2 6 5)); }}
    floor   {{ type wall; faces ((0 3 2 1)); }}
    lid     {{ type wall; faces ((4 5 6 7)); }}
);

mergePatchPairs ();
"""


def u_file(t_end: float) -> str:
    """0/U: at rest; the two moving walls follow the square-wave table to ``t_end`` (s)."""
    return HEADER.format(cls="volVectorField", obj="U") + f"""
dimensions      [0 1 -1 0 0 0 0];

internalField   uniform (0 0 0);

boundaryField
{{
    wallYlo
    {{
        type            uniformFixedValue;
        uniformValue    {square_table(+V0, t_end)};
    }}
    wallYhi
    {{
        type            uniformFixedValue;
        uniformValue    {square_table(-V0, t_end)};
    }}
    wallsX  {{ type noSlip; }}
    floor   {{ type noSlip; }}
    lid     {{ type slip; }}
}}
"""


def p_file() -> str:
    """0/p: kinematic pressure (m^2/s^2), zero gradient on every wall."""
    return HEADER.format(cls="volScalarField", obj="p") + """
dimensions      [0 2 -2 0 0 0 0];

internalField   uniform 0;

boundaryField
{
    ".*" { type zeroGradient; }
}
"""


def control_dict(t_end: float, dt: float, write_steps: int) -> str:
    """controlDict: fixed step ``dt`` (s) to ``t_end`` (s), a time directory every
    ``write_steps`` steps (so the written times are exact multiples of the step)."""
    return HEADER.format(cls="dictionary", obj="controlDict") + f"""
application     icoFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         {t_end:.10g};
deltaT          {dt:.10g};
writeControl    timeStep;
writeInterval   {write_steps};
purgeWrite      0;
writeFormat     ascii;
writePrecision  12;
writeCompression off;
timeFormat      general;
timePrecision   10;
runTimeModifiable false;
"""


FV_SCHEMES = HEADER.format(cls="dictionary", obj="fvSchemes") + """
ddtSchemes      { default backward; }
gradSchemes     { default Gauss linear; }
divSchemes      { default none; div(phi,U) Gauss linear; }
laplacianSchemes { default Gauss linear orthogonal; }
interpolationSchemes { default linear; }
snGradSchemes   { default orthogonal; }
"""

FV_SOLUTION = HEADER.format(cls="dictionary", obj="fvSolution") + """
solvers
{
    p     { solver PCG; preconditioner DIC; tolerance 1e-08; relTol 0.05; }
    pFinal { $p; relTol 0; }
    U     { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-08; relTol 0; }
}

PISO
{
    nCorrectors     2;
    nNonOrthogonalCorrectors 0;
    pRefCell        0;
    pRefValue       0;
}
"""


def transport_properties() -> str:
    """constant/transportProperties: glycerin's kinematic viscosity (m^2/s)."""
    return HEADER.format(cls="dictionary", obj="transportProperties") + f"""
transportModel  Newtonian;
nu              [0 2 -1 0 0 0 0] {NU:.10g};
"""


def decompose_par_dict(ranks: int) -> str:
    """decomposeParDict: ``ranks`` slabs along y (the long axis)."""
    return HEADER.format(cls="dictionary", obj="decomposeParDict") + f"""
numberOfSubdomains {ranks};
method          simple;
coeffs          {{ n (1 {ranks} 1); delta 0.001; }}
"""


def write_case(case: Path, grid, t_end: float, dt: float, write_steps: int,
               ranks: int = 1) -> list[str]:
    """Write the icoFoam case into ``case``: the glycerin box on ``grid`` cells to
    ``t_end`` (s) at step ``dt`` (s), written every ``write_steps`` steps, decomposed for
    ``ranks`` MPI ranks when ``ranks > 1``; returns the files written (relative)."""
    files = {
        "system/blockMeshDict": block_mesh_dict(grid),
        "system/controlDict": control_dict(t_end, dt, write_steps),
        "system/fvSchemes": FV_SCHEMES,
        "system/fvSolution": FV_SOLUTION,
        "constant/transportProperties": transport_properties(),
        "0/U": u_file(t_end),
        "0/p": p_file(),
    }
    if ranks > 1:
        files["system/decomposeParDict"] = decompose_par_dict(ranks)
    for rel, text in files.items():
        path = case / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return sorted(files)


def read_foam_u(path: Path, n_cells: int) -> np.ndarray:
    """internalField of an ascii OpenFOAM volVectorField -> (n_cells, 3)."""
    text = path.read_text()
    m = re.search(r"internalField\s+nonuniform\s+List<vector>\s*(\d+)\s*\((.*?)\)\s*;",
                  text, re.S)
    if m is None:
        m0 = re.search(r"internalField\s+uniform\s+\(([^)]*)\)", text)
        return np.tile(np.array(m0.group(1).split(), float), (n_cells, 1))
    vals = re.findall(r"\(([^()]*)\)", m.group(2))
    return np.array([v.split() for v in vals], float)


def foam_tools() -> tuple[dict[str, str], dict[str, str]]:
    """(tool name -> path of each of :data:`TOOLS`, environment to run them in).

    Sets ``WM_PROJECT_DIR`` to Debian's ``/usr/share/openfoam`` when unset (without it
    every tool stops with "Could not find mandatory etc entry 'controlDict'"), and lets
    Open MPI run as root. Raises :class:`PeerMissing` naming the missing tools."""
    paths = {name: shutil.which(name) for name in TOOLS}
    missing = [name for name, path in paths.items() if path is None]
    if missing:
        raise PeerMissing(f"OpenFOAM peer: {', '.join(missing)} not found on PATH; "
                          + INSTALL_HINT)
    env = dict(os.environ)
    if "WM_PROJECT_DIR" not in env:
        for guess in ("/usr/share/openfoam", "/usr/lib/openfoam/openfoam1912"):
            if Path(guess, "etc", "controlDict").is_file():
                env["WM_PROJECT_DIR"] = guess
                break
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
    env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    return paths, env


def _call(args, env, case: Path, log: str) -> None:
    proc = subprocess.run(args, env=env, capture_output=True, text=True)
    (case / f"log.{log}").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr)[-1500:]
        raise RuntimeError(f"OpenFOAM peer: {' '.join(map(str, args))} exited "
                           f"{proc.returncode}; log {case / ('log.' + log)}:\n{tail}")


def run_icofoam(case: Path, ranks: int = 1) -> float:
    """Mesh and run the written case on ``ranks`` MPI ranks (1: serial); returns the
    icoFoam wall time (s, meshing and (de)composition excluded). Raises RuntimeError
    with the log tail when a tool fails."""
    paths, env = foam_tools()
    _call([paths["blockMesh"], "-case", str(case)], env, case, "blockMesh")
    if ranks > 1:
        _call([paths["decomposePar"], "-force", "-case", str(case)], env, case,
              "decomposePar")
        args = [paths["mpirun"], "-np", str(ranks), paths["icoFoam"], "-parallel",
                "-case", str(case)]
    else:
        args = [paths["icoFoam"], "-case", str(case)]
    t0 = time.perf_counter()
    _call(args, env, case, "icoFoam")
    wall = time.perf_counter() - t0
    if ranks > 1:
        _call([paths["reconstructPar"], "-case", str(case)], env, case, "reconstructPar")
    return wall


def time_dirs(case: Path) -> dict[float, Path]:
    """time (s) -> folder of every written time of the case (0 excluded)."""
    out = {}
    for p in case.iterdir():
        if p.is_dir():
            try:
                t = float(p.name)
            except ValueError:
                continue
            if math.isfinite(t) and t > 0:
                out[t] = p
    return out


def read_velocity(case: Path, t: float, grid) -> np.ndarray:
    """The velocity written at time ``t`` (s), as our layout (3, nx, ny, nz) in m/s;
    blockMesh numbers cells x fastest, then y, then z."""
    dirs = time_dirs(case)
    near = min(dirs, key=lambda s: abs(s - t), default=None)
    if near is None or abs(near - t) > 1e-9 * max(1.0, t):
        raise RuntimeError(f"OpenFOAM peer: no time {t} in {case} (written: {sorted(dirs)})")
    nx, ny, nz = grid
    u = read_foam_u(dirs[near] / "U", nx * ny * nz)
    return u.reshape(nz, ny, nx, 3).transpose(3, 2, 1, 0)
