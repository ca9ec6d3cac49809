"""OpenFOAM peer: the glycerin-box run as an icoFoam case (incompressible, PISO), for
wall time and solution difference against ours.

Writes an icoFoam case into ``out_dir/openfoam_glycerin_box/`` with the same mesh as our
``glycerin-box`` run (blockMesh, one block, ``GRID`` cells, uniform grading, so cell
centres coincide with ours), the same end time (``T_END``) and fixed step (our automatic
dt), nu = 1.41 / 1261 m^2/s, and the walls of spec section 4:

* y = 0 / y = L: ``uniformFixedValue`` with a ``table`` square wave of +-v0 along x
  (y = 0 starts at +v0, y = L at -v0), switching at multiples of T/2 through a linear
  ramp of +-``RAMP_S`` (the table value at the switch is the mean 0, as our waveform);
* x = 0, x = W, z = 0: ``noSlip``; z = H: ``slip`` (flat shear-free lid);
* p: ``zeroGradient`` everywhere, pRefCell 0 (closed box).

If ``icoFoam`` and ``blockMesh`` are on PATH, the case is meshed and run (wall time by
``time.perf_counter``), the last time directory's ``U`` is read (blockMesh orders cells
x fastest, then y, then z) and compared with our final state: ``max |v - v_foam| / v0``.
Otherwise it is skipped with a message and ``"skipped": "icoFoam not found"`` in the
JSON; the case is written either way, and our run is timed either way (median of
``REPEATS`` after a warm-up). Note the models differ: ours is weakly compressible (c =
2.6 m/s, Mach 0.05), icoFoam incompressible, so a difference of order Mach^2 plus the
acoustic transient of the impulsive start is expected besides discretisation error.

Writes ``openfoam_peer.json`` into ``out_dir`` and prints a summary.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from benchmarks.stepper_comparison import _json_safe, machine_info
from pde_powder.scene import load_scene
from pde_powder.scene.builtins import H, L, T, V0, W
from pde_powder.simulation import Simulation

GRID = [7, 56, 13]
GRID_TINY = [2, 8, 4]
T_END = T / 4
T_END_TINY = T / 64
NU = 1.41 / 1261.0
RAMP_S = 1e-6
REPEATS = 3
CASE_DIR = "openfoam_glycerin_box"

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
    return HEADER.format(cls="volScalarField", obj="p") + """
dimensions      [0 2 -2 0 0 0 0];

internalField   uniform 0;

boundaryField
{
    ".*" { type zeroGradient; }
}
"""


def control_dict(t_end: float, dt: float) -> str:
    return HEADER.format(cls="dictionary", obj="controlDict") + f"""
application     icoFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         {t_end:.10g};
deltaT          {dt:.10g};
writeControl    runTime;
writeInterval   {t_end:.10g};
purgeWrite      0;
writeFormat     ascii;
writePrecision  12;
writeCompression off;
timeFormat      general;
timePrecision   10;
runTimeModifiable false;
"""


FV_SCHEMES = HEADER.format(cls="dictionary", obj="fvSchemes") + """
ddtSchemes      { default Euler; }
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
    return HEADER.format(cls="dictionary", obj="transportProperties") + f"""
transportModel  Newtonian;
nu              [0 2 -1 0 0 0 0] {NU:.10g};
"""


def write_case(case: Path, grid, t_end: float, dt: float) -> list[str]:
    files = {
        "system/blockMeshDict": block_mesh_dict(grid),
        "system/controlDict": control_dict(t_end, dt),
        "system/fvSchemes": FV_SCHEMES,
        "system/fvSolution": FV_SOLUTION,
        "constant/transportProperties": transport_properties(),
        "0/U": u_file(t_end),
        "0/p": p_file(),
    }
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


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    grid = GRID_TINY if tiny else GRID
    t_end = T_END_TINY if tiny else T_END
    scene = load_scene("glycerin-box", [
        "grid.cells=[" + ",".join(map(str, grid)) + "]", f"run.t_end={t_end!r}",
        f"run.save_every={t_end!r}", "diagnostics.progress=false",
        'diagnostics.trackers=["instability_guard"]'])
    sim = Simulation(scene, progress=False)
    dt = float(sim.dt)
    case = out_dir / CASE_DIR
    files = write_case(case, grid, t_end, dt)
    results = {"benchmark": "openfoam_peer", "tiny": bool(tiny), "machine": machine_info(),
               "grid": grid, "t_end": t_end, "dt": dt, "nu": NU, "case_dir": str(case),
               "case_files": files}
    # ours: warm-up, then median of repeats
    tw = time.perf_counter()
    ours = Simulation(scene, progress=False).run()
    first_s = time.perf_counter() - tw
    walls = [Simulation(scene, progress=False).run().wall_time
             for _ in range(1 if tiny else REPEATS)]
    results["ours"] = {"stepper": scene.run.stepper, "wall_s": statistics.median(walls),
                       "wall_repeats": walls, "first_run_s": first_s,
                       "max_speed": float(np.max(np.abs(ours.state.data[1:])))}
    ico, bm = shutil.which("icoFoam"), shutil.which("blockMesh")
    if ico is None or bm is None:
        results["skipped"] = "icoFoam not found" if ico is None else "blockMesh not found"
        print(f"openfoam_peer: {results['skipped']} on PATH: case written to {case}, "
              "not run")
    else:
        subprocess.run([bm, "-case", str(case)], check=True, capture_output=True)
        t0 = time.perf_counter()
        proc = subprocess.run([ico, "-case", str(case)], capture_output=True, text=True)
        foam_s = time.perf_counter() - t0
        results["openfoam"] = {"wall_s": foam_s, "returncode": proc.returncode,
                               "log_tail": proc.stdout[-2000:]}
        times = [p for p in case.iterdir() if p.is_dir() and _is_number(p.name)
                 and float(p.name) > 0]
        if proc.returncode == 0 and times:
            last = max(times, key=lambda p: float(p.name))
            n = int(np.prod(grid))
            uf = read_foam_u(last / "U", n)
            # blockMesh: cell index i + nx (j + ny k); ours (3, nx, ny, nz)
            v = ours.state.data[1:].transpose(3, 2, 1, 0).reshape(n, 3)
            results["openfoam"].update(
                time_dir=last.name,
                max_diff_over_v0=float(np.max(np.abs(v - uf))) / V0,
                wall_ratio_ours_to_openfoam=results["ours"]["wall_s"] / foam_s)
    (out_dir / "openfoam_peer.json").write_text(json.dumps(_json_safe(results), indent=2),
                                               encoding="utf-8")
    print(f"glycerin-box {grid}, t_end {t_end:.4g} s, dt {dt:.3g} s: ours "
          f"{results['ours']['wall_s']:.3f} s (median), OpenFOAM: "
          + (results.get("skipped") or f"{results['openfoam']['wall_s']:.3f} s"))
    print(f"wrote {out_dir / 'openfoam_peer.json'} and {case}/")
    return results


def _is_number(s: str) -> bool:
    try:
        return math.isfinite(float(s))
    except ValueError:
        return False
