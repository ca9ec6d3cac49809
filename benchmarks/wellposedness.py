"""Well-posedness stress test (spec section 6): growth rate of small perturbations of a
steadily sheared, uncapped powder versus resolution (from the semi-discrete spectrum,
which has no dt) and versus dt (RK4 runs at fixed resolution and fixed dt / dt_limit), for an isochoric, a dilating and a compacting base state.

Set-up (:func:`make_scene`): a 2D x-y box of side ``L = 2 cm``, periodic in x (and in z,
one cell), walls y = 0 and y = L moving at +U and -U (``waveform = "constant"``,
U = 1 cm/s), so the base shear rate is ``2 U / L = 1 /s`` as in the spec's linear analysis;
gravity 0, uniform eps0 = 0.58, ``material = {kind="powder"}`` (no viscosity cap).
The initial velocity is the steady base flow ``v_x = U (1 - 2 y / L)`` plus

* isochoric: ``v_y = 0`` (an exact steady state of the scheme);
* dilating / compacting: ``v_y = d (y - L/2)`` with ``d = +DIV_RATE`` / ``-DIV_RATE``
  (``div v = d``, 10 % of the shear rate). The walls cannot move apart in this code
  (fixed geometry), and this model has no critical state (P depends on eps only, so
  shear alone does not dilate), so the divergence is put into the initial velocity:
  away from the walls a uniform dilation with uniform stress is an inertial solution,
  while near the walls v_y -> 0 sends waves inwards. These are part of the base run and
  cancel in the perturbation (below), but they make the dilating / compacting base only
  approximately uniform.

Two measurements:

1. Semi-discrete spectrum (:func:`spectrum`, no time step at all): the compiled rate
   linearised about the base state at t = 0 (frozen coefficients), split into one block per
   x-wavenumber; ``sigma_max`` = the largest Re(lambda) over k >= 1, also restricted to
   interior modes (at least half of the eigenvector's energy in the middle half of the box;
   the wall modes see the non-uniform start-up base of the dilating / compacting cases),
   for n x n grids with n in ``SPECTRUM_N``. Growth that rises with n here is spatial
   ("physical", of the discretised model) by construction.
2. Time-stepping runs (:func:`measure`) at n = ``DT_CHECK_N`` with RK4 at
   ``RUN_DT_FRACTIONS`` times the forward-Euler viscous limit of the base state
   (``PowderFlowPDE.stability_limits``): a seeded noise of relative size 1e-6 on eps, v_x
   and v_y; each case run with and without the noise at the same fixed step, the
   difference is the (linear) perturbation. Its amplitude ``A(t)`` is the l2 norm of
   (delta eps, delta v / U) over the x-Fourier modes with ``|k_x| >= n/4`` (the mean-in-x
   mode is excluded: there the eps noise drives a secular, linear-in-time change of v_x
   because the rate-independent shear stress does not resist a change of the shear rate).
   ``sigma`` (1/s) is the least-squares slope of ``ln A`` over the second half of the
   samples; ``sigma_predicted_rk4`` is ``max ln|R_RK4(lambda dt)| / dt`` over the
   spectrum, and ``base_drift`` how far the unperturbed run left its initial state.

3. Materials (:data:`MATERIALS`, isochoric base): the spectrum of mu(I) (glass beads) without
   and with Barker & Gray's regularisation beside the powder's. Here I = 3.8e-4, below the
   switch I_1^N = 0.019: plain mu(I) is ill-posed, the regularised branch is not.

Reading the result: physical (ill-posed) growth is grid-dependent and dt-independent;
numerical growth depends on dt and the stepper. The spec expects sigma_max to rise
x1.6-1.8 per doubling (isochoric), ~x2 (dilating) and to stay bounded (compacting).
Physical rates of 1-100 /s are out of reach of explicit runs here (windows of 0.01-1 s at
steps of 1e-7 s and below), hence the spectrum.

Writes ``wellposedness.json`` and ``wellposedness.png`` into ``out_dir``, prints a table.
"""

from __future__ import annotations

import json
import logging
import math
import time
import warnings
from pathlib import Path

import numpy as np
import pde

from benchmarks.stepper_comparison import _json_safe, machine_info
from pde_powder.diagnostics import SimulationUnstable
from pde_powder.scene import load_scene
from pde_powder.simulation import Simulation

BOX = 0.02            #: m, side of the square x-y box
U = 0.01              #: m/s, wall speed; base shear rate 2 U / BOX = 1 /s
EPS0 = 0.58
DIV_RATE = 0.1        #: 1/s, |div v| of the dilating / compacting base
NOISE = 1e-6
BASES = {"isochoric": 0.0, "dilating": +DIV_RATE, "compacting": -DIV_RATE}
SPECTRUM_N = (6, 12, 24, 48, 96)
SPECTRUM_N_TINY = (6, 12)
RUN_DT_FRACTIONS = (0.5, 0.25, 6.0)
DT_CHECK_N = 6
DT_CHECK_N_TINY = 6
T_END = 4e-4          #: s, run length (fit over the second half)
T_END_TINY = 2e-4
N_SAMPLES = 20
SIGMA_ZERO = 1e-6     #: 1/s; |Re(lambda)| below this is round-off of a neutral mode
POWDER = 'material={kind="powder"}'
#: the materials of the isochoric comparison: name -> scene override
MATERIALS = {"powder": POWDER, "mu-i none": 'material={kind="mu-i",regularisation="none"}',
             "mu-i barker-gray": 'material={kind="mu-i",regularisation="barker-gray"}'}


def make_scene(n: int, t_end: float, dt: float | None = None, stepper: str = "runge-kutta",
               material: str = POWDER):
    """The periodic shear box on n x n x 1 cells (module docstring), material ``material``."""
    ov = [f"box.size=[{BOX!r},{BOX!r},{BOX / n!r}]", f"grid.cells=[{n},{n},1]",
          "gravity=[0,0,0]", material,
          f'initial={{kind="uniform",eps={EPS0!r}}}',
          'walls.x_lo={kind="periodic"}', 'walls.x_hi={kind="periodic"}',
          'walls.z_lo={kind="periodic"}', 'walls.z_hi={kind="periodic"}',
          f'walls.y_lo={{kind="moving",speed={U!r},direction=[1,0,0],waveform="constant"}}',
          f'walls.y_hi={{kind="moving",speed={-U!r},direction=[1,0,0],waveform="constant"}}',
          f"run.t_end={t_end!r}", f"run.save_every={t_end!r}", f'run.stepper="{stepper}"',
          "run.adaptive=false",
          "diagnostics.progress=false", 'diagnostics.trackers=["instability_guard"]']
    if dt is not None:
        ov.append(f"run.dt={float(dt)!r}")
    return load_scene("paper-box", ov)


def base_state(sim: Simulation, div_rate: float) -> None:
    """Put the base flow into ``sim.state0`` in place."""
    y = sim.grid.cell_coords[..., 1]
    sim.state0.data[1] = U * (1.0 - 2.0 * y / BOX)
    sim.state0.data[2] = div_rate * (y - BOX / 2)
    sim.state0.data[3] = 0.0


def viscous_limit(n: int, div_rate: float) -> float:
    sim = Simulation(make_scene(n, T_END), progress=False)
    base_state(sim, div_rate)
    return float(sim.pde.stability_limits(sim.state0)["viscous"])


def _run(n, t_end, dt, div_rate, noise, seed=1):
    with warnings.catch_warnings():
        # the automatic limits see the scene's rest state (q = gdot_min); the base flow's
        # limit (viscous_limit) is the one that applies
        warnings.simplefilter("ignore")
        sim = Simulation(make_scene(n, t_end, dt), progress=False)
    base_state(sim, div_rate)
    if noise:
        rng = np.random.default_rng(seed)
        d = sim.state0.data
        d[0] += noise * rng.standard_normal(d[0].shape)
        d[1:3] += noise * U * rng.standard_normal(d[1:3].shape)
    store = pde.MemoryStorage()
    log = logging.getLogger("pde.solvers.controller")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            res = sim.run(extra_trackers=[store.tracker(t_end / N_SAMPLES)])
    finally:
        log.setLevel(level)
    return np.array(store.times), np.array([f.data for f in store]), res.wall_time


def perturbation_amplitude(d: np.ndarray, n: int) -> np.ndarray:
    """A(t) of the module docstring from d = perturbed - base, shape (nt, 4, nx, ny, 1)."""
    d = d[:, :3].copy()
    d[:, 1:] /= U
    F = np.fft.rfft(d, axis=2)
    k = np.arange(F.shape[2])
    hi = k >= max(1, n // 4)
    return np.sqrt(np.sum(np.abs(F[:, :, hi]) ** 2, axis=(1, 2, 3, 4)))


def growth_rate(times: np.ndarray, amp: np.ndarray) -> float:
    """Least-squares slope of ln(amp) over the second half of the samples (1/s), chosen
    by index: a time threshold would move a sample in or out of the window with dt."""
    sel = slice(len(times) // 2, None)
    return float(np.polyfit(times[sel], np.log(amp[sel]), 1)[0])


def measure(n: int, div_rate: float, dt_fraction: float, t_end: float) -> dict:
    """Time-stepping measurement: sigma of A(t) from a perturbed and a base run."""
    lim = viscous_limit(n, div_rate)
    dt = dt_fraction * lim
    try:
        t, a, wall_a = _run(n, t_end, dt, div_rate, NOISE)
        _, b, wall_b = _run(n, t_end, dt, div_rate, 0.0)
    except SimulationUnstable as exc:     # numerical blow-up: the guard stopped the run
        return {"n": n, "dx": BOX / n, "dt": dt, "dt_over_viscous": dt_fraction,
                "viscous_limit": lim, "t_end": t_end, "sigma": math.inf,
                "amplification": math.inf, "times": [], "amplitude": [], "wall_s": math.nan,
                "finite": False, "base_drift": math.inf, "blew_up": str(exc)[:120]}
    amp = perturbation_amplitude(a - b, n)
    sigma = growth_rate(t, amp)
    return {"n": n, "dx": BOX / n, "dt": dt, "dt_over_viscous": dt_fraction,
            "viscous_limit": lim, "t_end": t_end, "sigma": sigma,
            "amplification": float(amp[-1] / amp[0]), "times": t.tolist(),
            "amplitude": amp.tolist(), "wall_s": wall_a + wall_b,
            "finite": bool(np.all(np.isfinite(a))),
            "base_drift": float(np.max(np.abs(b[-1, 1:] - b[0, 1:]))) / U}


def spectrum(n: int, div_rate: float, h: float = 1e-6, material: str = POWDER) -> dict:
    """Eigenvalues (1/s) of the semi-discrete operator linearised about the base state
    at t = 0 (frozen coefficients), one block per x-wavenumber k = 0 .. n/2.

    The base is uniform in x and x is periodic, so the Jacobian commutes with x-shifts:
    the responses to unit perturbations in the column x = 0 (central differences of the
    compiled rate, ``h`` relative to eps and to U) give every block by an FFT over x.
    Unknowns: eps, v_x / U, v_y / U (v_z is decoupled). Returns k -> (eigenvalues,
    interior fraction of each eigenvector's energy, rows n/4 <= j < 3n/4).
    """
    from pde_powder.physics import fv_kernel as K
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(make_scene(n, T_END, material=material), progress=False)
    base_state(sim, div_rate)
    u0 = sim.state0.data.copy()
    args = sim.pde.kernel_args(sim.grid)
    scale = np.array([1.0, U, U])[:, None, None]
    m = 3 * n
    resp = np.empty((m, 3, n, n))                     # column j -> (field, x, y)
    for f in range(3):
        for j in range(n):
            col = []
            for sgn in (1.0, -1.0):
                d = u0.copy()
                d[f, 0, j, 0] += sgn * h * scale[f, 0, 0]
                col.append(K.evolution_rate(d, 0.0, *args)[:3, :, :, 0] / scale)
            resp[f * n + j] = (col[0] - col[1]) / (2 * h)
    blocks = np.fft.fft(resp, axis=2)                 # (col, field, k, y)
    interior = np.zeros((3, n), bool)
    interior[:, n // 4: n - n // 4] = True
    out = {}
    for k in range(n // 2 + 1):
        B = blocks[:, :, k, :].reshape(m, m).T        # rows (field, y), columns j
        lam, vec = np.linalg.eig(B)
        energy = np.abs(vec) ** 2
        frac = energy[interior.ravel()].sum(axis=0) / energy.sum(axis=0)
        out[k] = (lam, frac)
    return out


def spectral_summary(spec: dict, n: int) -> dict:
    """Largest growth rates: over all modes with k >= 1, over interior modes (energy
    fraction >= 1/2 away from the walls) with k >= 1, and over k = 0."""
    def best(sel):
        cands = [(float(lam[i].real), k) for k, (lam, frac) in spec.items()
                 for i in range(len(lam)) if sel(k, frac[i])]
        return max(cands) if cands else (math.nan, -1)
    s_all, k_all = best(lambda k, f: k >= 1)
    s_int, k_int = best(lambda k, f: k >= 1 and f >= 0.5)
    s_0, _ = best(lambda k, f: k == 0)
    lam_min = min(float(lam.real.min()) for lam, _ in spec.values())
    return {"lambda_min_real": lam_min, "n": n, "dx": BOX / n, "sigma_max": s_all, "k_max": k_all,
            "sigma_max_interior": s_int, "k_max_interior": k_int, "sigma_max_k0": s_0}


def _ratios(sig: list) -> list:
    return [sig[i + 1] / sig[i] if sig[i] > SIGMA_ZERO else math.nan for i in range(len(sig) - 1)]


def material_spectra(spec_ns, powder_rows: list) -> dict:
    """Isochoric spectra per material of :data:`MATERIALS` (the powder's rows reused)."""
    out = {}
    for name, override in MATERIALS.items():
        rows = powder_rows if override == POWDER else []
        for n in ([] if rows else spec_ns):
            ts = time.perf_counter()
            summ = spectral_summary(spectrum(n, 0.0, material=override), n)
            summ["wall_s"] = time.perf_counter() - ts
            rows.append(summ)
        out[name] = {"override": override, "spectral": rows, "ratio_per_doubling_interior":
                     _ratios([r["sigma_max_interior"] for r in rows]),
                     "ratio_per_doubling_all": _ratios([r["sigma_max"] for r in rows])}
    return out


def amplification_rk4(z):
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def numerical_growth(spec: dict, dt: float) -> float:
    """max ln|R(lambda dt)| / dt over all eigenvalues for RK4 (1/s): the growth a run
    with step dt shows; equals max Re(lambda) for small dt."""
    lam = np.concatenate([v[0] for v in spec.values()])
    return float(np.max(np.log(np.abs(amplification_rk4(lam * dt)))) / dt)


def run(tiny: bool = False, out_dir="benchmarks/results") -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    spec_ns = SPECTRUM_N_TINY if tiny else SPECTRUM_N
    n_dt = DT_CHECK_N_TINY if tiny else DT_CHECK_N
    t_end = T_END_TINY if tiny else T_END
    # warm-up (numba compile / cache load), timed apart
    tw = time.perf_counter()
    _run(n_dt, t_end / 10, 0.5 * viscous_limit(n_dt, 0.0), 0.0, 0.0)
    compile_s = time.perf_counter() - tw
    results = {"benchmark": "wellposedness", "tiny": bool(tiny), "machine": machine_info(),
               "settings": {"box_m": BOX, "wall_speed": U, "shear_rate": 2 * U / BOX,
                            "eps0": EPS0, "div_rate": DIV_RATE, "noise": NOISE,
                            "run_dt_fractions": RUN_DT_FRACTIONS, "t_end": t_end,
                            "stepper": "runge-kutta", "material": "powder, uncapped",
                            "spectrum_n": spec_ns, "dt_check_n": n_dt},
               "compile_s": compile_s, "bases": {}}
    for base, div in BASES.items():
        res = {"spectral": [], "runs": []}
        spec_dt = None
        for n in spec_ns:
            ts = time.perf_counter()
            spec = spectrum(n, div)
            summ = spectral_summary(spec, n)
            summ["wall_s"] = time.perf_counter() - ts
            res["spectral"].append(summ)
            if n == n_dt:
                spec_dt = spec
        res["ratio_per_doubling_interior"] = _ratios([r["sigma_max_interior"] for r in
                                                      res["spectral"]])
        res["ratio_per_doubling_all"] = _ratios([r["sigma_max"] for r in res["spectral"]])
        if spec_dt is None:
            spec_dt = spectrum(n_dt, div)
        lim = viscous_limit(n_dt, div)
        for f in RUN_DT_FRACTIONS:
            r = measure(n_dt, div, f, t_end)
            r["sigma_predicted_rk4"] = numerical_growth(spec_dt, f * lim)
            res["runs"].append(r)
        res["sigma_max_semi_discrete_at_dt_check_n"] = max(
            float(v[0].real.max()) for v in spec_dt.values())
        lam_min = min(float(v[0].real.min()) for v in spec_dt.values())
        # RK4 reaches |z| = 2.785 on the negative real axis (the stiff modes are real)
        res["rk4_limit_from_spectrum_over_viscous"] = 2.785 / abs(lam_min) / lim
        results["bases"][base] = res
    results["materials"] = material_spectra(spec_ns, results["bases"]["isochoric"]["spectral"])
    results["total_s"] = time.perf_counter() - t0
    print_table(results)
    (out_dir / "wellposedness.json").write_text(json.dumps(_json_safe(results), indent=2),
                                               encoding="utf-8")
    plot(results, out_dir / "wellposedness.png")
    print(f"wrote {out_dir / 'wellposedness.json'} and {out_dir / 'wellposedness.png'} "
          f"({results['total_s']:.1f} s, compile/warm-up {compile_s:.1f} s)")
    return results


def print_table(results: dict) -> None:
    print("semi-discrete spectrum (frozen base at t = 0): largest Re(lambda), 1/s")
    print(f"{'base':<11} {'n':>3} {'all k>=1':>10} {'k':>3} {'interior':>10} {'k':>3} "
          f"{'k=0':>10}")
    for base, res in results["bases"].items():
        for r in res["spectral"]:
            print(f"{base:<11} {r['n']:>3} {r['sigma_max']:10.4g} {r['k_max']:>3} "
                  f"{r['sigma_max_interior']:10.4g} {r['k_max_interior']:>3} "
                  f"{r['sigma_max_k0']:10.4g}")
        print(f"{base:<11} ratio per doubling, interior: "
              + ", ".join(f"{x:.3g}" for x in res["ratio_per_doubling_interior"])
              + "; all: " + ", ".join(f"{x:.3g}" for x in res["ratio_per_doubling_all"]))
    print("isochoric spectrum by material: largest Re(lambda) of interior modes (all k>=1), 1/s")
    for name, res in results.get("materials", {}).items():
        print(f"{name:<17} " + ", ".join(f"n={r['n']}: {r['sigma_max_interior']:.4g} "
                                          f"({r['sigma_max']:.4g})" for r in res["spectral"]))
    print("time-stepping runs (RK4), sigma of the high-k_x perturbation, 1/s")
    print(f"{'base':<11} {'n':>3} {'dt/visc':>8} {'dt (s)':>10} {'sigma_run':>11} "
          f"{'sigma_pred':>11} {'A_end/A_0':>10} {'wall_s':>7}")
    for base, res in results["bases"].items():
        for r in res["runs"]:
            print(f"{base:<11} {r['n']:>3} {r['dt_over_viscous']:8.3g} {r['dt']:10.3e} "
                  f"{r['sigma']:11.4g} {r['sigma_predicted_rk4']:11.4g} "
                  f"{r['amplification']:10.4g} {r['wall_s']:7.2f}")
    print("sigma_pred: max ln|R_RK4(lambda dt)|/dt over the spectrum (all modes, incl. k = 0)")
    for base, res in results["bases"].items():
        print(f"{base}: RK4 limit from the spectrum = "
              f"{res['rk4_limit_from_spectrum_over_viscous']:.3g} x predicted viscous limit")


def plot(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for i, (base, res) in enumerate(results["bases"].items()):
        ns = [r["n"] for r in res["spectral"]]
        axes[0].plot(ns, [max(r["sigma_max_interior"], 1e-3) for r in res["spectral"]],
                     "o-", color=f"C{i}", label=f"{base}: interior modes")
        axes[0].plot(ns, [max(r["sigma_max"], 1e-3) for r in res["spectral"]],
                     "x--", color=f"C{i}", label=f"{base}: all k>=1")
        for r in res["runs"]:
            if not r["amplitude"]:
                continue
            ls = {0.5: "-", 0.25: ":", 6.0: "--"}.get(r["dt_over_viscous"], "-.")
            amp = np.array(r["amplitude"])
            axes[1].semilogy(np.array(r["times"]) * 1e3, amp / amp[0], ls, color=f"C{i}",
                             label=f"{base} dt/visc={r['dt_over_viscous']:g}")
    ns = np.array(results["settings"]["spectrum_n"], float)
    axes[0].plot(ns, 10 * (ns / ns[-2]) ** math.log2(1.7), "k:", lw=0.8,
                 label="x1.7 per doubling (spec, isochoric)")
    axes[0].set_xscale("log", base=2)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("cells per side n")
    axes[0].set_ylabel("largest growth rate Re(lambda) (1/s)")
    axes[0].set_title("semi-discrete spectrum, frozen base (dt-free)")
    axes[0].legend(fontsize=6)
    for i, (name, res) in enumerate(results.get("materials", {}).items()):
        ns, rows = [r["n"] for r in res["spectral"]], res["spectral"]
        axes[2].plot(ns, [r["sigma_max_interior"] for r in rows], "o-", color=f"C{i + 3}",
                     label=f"{name}: interior modes")
        axes[2].plot(ns, [r["sigma_max"] for r in rows], "x--", color=f"C{i + 3}",
                     label=f"{name}: all k>=1")
    axes[2].set(xscale="log", title="isochoric base by material", xlabel="cells per side n",
                ylabel="largest Re(lambda) (1/s)")
    axes[2].set_xscale("log", base=2)
    axes[2].set_yscale("symlog", linthresh=1.0)
    axes[2].legend(fontsize=6)
    axes[1].set_xlabel("t (ms)")
    axes[1].set_ylabel("A(t) / A(0)")
    axes[1].set_title(f"RK4 runs, n = {results['settings']['dt_check_n']}")
    axes[1].legend(fontsize=5)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("well-posedness: periodic shear box, uncapped powder and mu(I)"
                 + (" [tiny]" if results["tiny"] else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
