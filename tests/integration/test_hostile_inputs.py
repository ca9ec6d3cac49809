"""Hostile inputs: extreme wall speeds, eps at the packing limit, tiny and huge steps,
one-cell grids, NaN/inf in overrides.

Each case must either run stably or stop with a clear error (SceneError naming the key,
or SimulationUnstable naming the cause), within a time limit (SIGALRM: py-pde's loop
returns to Python between steps, so the alarm interrupts a run that would hang), and no
output file may hold a non-finite state unless its attributes say successful = false.
The assertions are physical (mass conservation, the wall speed bounding the flow,
symmetry), not numbers taken from earlier runs.
"""

from __future__ import annotations

import contextlib
import math
import re
import signal
import subprocess
import sys
import warnings

import numpy as np
import pytest

from pde_powder.diagnostics import SimulationUnstable
from pde_powder.io import read_output
from pde_powder.scene import SceneError, load_scene
from pde_powder.simulation import Simulation

SMALL = ["grid.cells=[3,8,4]", "diagnostics.progress=false"]
# A hang is caught either way; the limit is loose because a worker's first run compiles
# the numba kernels on a cold cache, which takes over 120 s with two pytest-xdist
# workers compiling side by side on two cores.
TIME_LIMIT_S = 600
V0 = 0.13  # wall speed of the built-in scenes (m/s)


@contextlib.contextmanager
def time_limit(seconds: int = TIME_LIMIT_S):
    """Fail (TimeoutError) if the block runs longer than ``seconds``."""
    def handler(signum, frame):
        raise TimeoutError(f"run did not finish within {seconds} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def assert_output_honest(path) -> dict:
    """No stored state is non-finite unless the file says successful = false;
    returns the file's info."""
    st = read_output(path)
    info = dict(st.info)
    assert len(st) >= 1, "no state stored"
    for i in range(len(st)):
        if not np.all(np.isfinite(st[i].data)):
            assert info.get("successful") is False, (
                f"state {i} at t = {st.times[i]} is not finite but the file says "
                f"successful = {info.get('successful')!r}")
    return info


def run_or_stop(scene, path):
    """Run ``scene`` storing into ``path``; return ("ran", result) or ("unstable", message).
    Any other exception fails the test."""
    with time_limit():
        try:
            return "ran", Simulation(scene, path, progress=False).run()
        except SimulationUnstable as exc:
            return "unstable", str(exc)


def mass(sim_or_scene_state, scene):
    """Total mass (kg) of a state: rho_s * sum(eps) * cell volume."""
    cell = np.prod(scene.spacing)
    return scene.material.rho_s * float(np.sum(sim_or_scene_state.data[0])) * cell


def assert_valid_finish(kind, result, scene, path, state0):
    """Shared checks for a run that either ran or stopped as unstable."""
    info = assert_output_honest(path)
    if kind == "ran":
        data = result.state.data
        assert np.all(np.isfinite(data))
        eps_max = getattr(scene.material, "eps_max", math.inf)
        assert 0 < data[0].min() and data[0].max() < eps_max
        # closed box: mass changes by round-off only
        m0, m1 = mass(state0, scene), mass(result.state, scene)
        assert abs(m1 - m0) <= 1e-10 * m0
        assert info["successful"] is True
    else:
        assert "unstable" in result and ("eps" in result or "velocity" in result), result
        assert info["successful"] is False and "unstable" in info["stop_reason"]


# --------------------------------------------------------------------------- wall speeds


@pytest.mark.parametrize("speed", [100.0, 1e-9])
def test_extreme_wall_speed(speed, tmp_path):
    t_end = 2e-3 if speed > 1 else 1e-2
    scene = load_scene("glycerin-box", SMALL + [
        f"walls.y_lo.speed={speed!r}", f"walls.y_hi.speed={-speed!r}",
        f"run.t_end={t_end!r}", f"run.save_every={t_end / 2!r}"])
    sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    assert math.isfinite(sim.dt) and sim.dt > 0
    kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)
    if speed < 1:
        # a creeping flow started from rest, no gravity: the walls drive it and bound it
        assert kind == "ran"
        vmax = float(np.max(np.abs(result.state.data[1:])))
        assert 0 < vmax <= 2 * speed


# --------------------------------------------------------------------------- packing limit


def test_eps_just_below_eps_max(tmp_path):
    scene = load_scene("paper-box", SMALL + [
        'initial.kind="uniform"', "initial.eps=0.639", "run.t_end=1e-3",
        "run.save_every=5e-4"])
    assert scene.material.eps_max == 0.64
    sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)


@pytest.mark.parametrize("eps", [0.64, 0.65, 0.0, -0.1])
def test_eps_outside_the_allowed_range_is_refused(eps):
    with pytest.raises(SceneError, match="initial.eps"):
        load_scene("paper-box", ['initial.kind="uniform"', f"initial.eps={eps!r}"])


# --------------------------------------------------------------------------- step sizes


@pytest.mark.parametrize("stepper", ["euler", "runge-kutta"])
def test_tiny_steps(stepper, tmp_path):
    scene = load_scene("glycerin-box", SMALL + [
        "run.dt=1e-12", "run.t_end=1e-10", "run.save_every=1e-10", f'run.stepper="{stepper}"'])
    sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert kind == "ran"
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)
    assert float(np.max(np.abs(result.state.data[1:]))) <= V0


def test_tiny_step_over_a_long_run_is_refused_not_hung():
    # 1.76e12 steps would never finish: refused before anything is compiled
    scene = load_scene("glycerin-box", SMALL + ["run.dt=1e-12", "run.t_end=1.76",
                                                "run.save_every=0.11"])
    with time_limit(30), pytest.raises(SceneError, match="run.dt") as info:
        Simulation(scene, progress=False)
    assert "run.t_end" in str(info.value)


@pytest.mark.parametrize("stepper", ["euler", "runge-kutta", "semi-implicit"])
def test_huge_step(stepper, tmp_path):
    scene = load_scene("glycerin-box", SMALL + [
        "run.dt=0.5", "run.t_end=0.5", "run.save_every=0.5", f'run.stepper="{stepper}"'])
    if stepper == "semi-implicit":  # made to step beyond the explicit limits: no warning
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    else:
        # 0.5 s is 100-550 times the explicit limit (about 1e-3 s here): say so up front,
        # because one such step can end in a finite, valid-looking state
        with pytest.warns(RuntimeWarning, match="run.dt = 0.5 s is .* times the stability limit"):
            sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)


def test_step_within_the_limit_does_not_warn():
    scene = load_scene("glycerin-box", SMALL + ["run.dt=1e-4", "run.t_end=0.01",
                                                "run.save_every=0.01"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        Simulation(scene, progress=False)


# --------------------------------------------------------------------------- tiny grids


def test_one_cell_grid_without_dt_names_the_key():
    # no axis has two cells: the stability limits are all infinite
    scene = load_scene("glycerin-box", SMALL[1:] + ["grid.cells=[1,1,1]"])
    with pytest.raises(SceneError, match="run.dt") as info:
        Simulation(scene, progress=False)
    assert "grid.cells" in str(info.value)


def test_one_cell_grid_with_dt_runs_and_stays_at_rest(tmp_path):
    scene = load_scene("glycerin-box", SMALL[1:] + [
        "grid.cells=[1,1,1]", "run.dt=1e-3", "run.t_end=0.05", "run.save_every=0.025"])
    sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert kind == "ran"
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)
    # the two moving walls pull the single cell equally in opposite directions
    assert float(np.max(np.abs(result.state.data[1:]))) <= 1e-12 * V0


@pytest.mark.parametrize("scene_name", ["glycerin-box", "paper-box"])
def test_column_grid(scene_name, tmp_path):
    scene = load_scene(scene_name, SMALL[1:] + ["grid.cells=[1,1,12]", "run.t_end=0.02",
                                                "run.save_every=0.01"])
    sim = Simulation(scene, tmp_path / "run.h5", progress=False)
    kind, result = run_or_stop(scene, tmp_path / "run.h5")
    assert_valid_finish(kind, result, scene, tmp_path / "run.h5", sim.state0)


# --------------------------------------------------------------------------- NaN / inf


NON_FINITE = [
    ("glycerin-box", "run.t_end", "nan"),
    ("glycerin-box", "run.t_end", "inf"),
    ("glycerin-box", "run.dt", "nan"),
    ("glycerin-box", "run.dt", "inf"),
    ("glycerin-box", "run.save_every", "nan"),
    ("glycerin-box", "run.cfl", "nan"),
    ("glycerin-box", "run.tolerance", "inf"),
    ("glycerin-box", "walls.y_lo.speed", "nan"),
    ("glycerin-box", "walls.y_lo.speed", "-inf"),
    ("glycerin-box", "walls.y_lo.period", "inf"),
    ("glycerin-box", "walls.y_lo.phase", "nan"),
    ("glycerin-box", "walls.y_lo.direction", "[nan, 0.0, 0.0]"),
    ("glycerin-box", "gravity", "[0.0, 0.0, nan]"),
    ("glycerin-box", "box.size", "[inf, 0.2, 0.05]"),
    ("glycerin-box", "initial.eps", "nan"),
    ("glycerin-box", "initial.velocity", "[0.0, inf, 0.0]"),
    ("glycerin-box", "material.mu", "nan"),
    ("glycerin-box", "material.sound_speed", "inf"),
    ("glycerin-box", "diagnostics.every", "nan"),
    ("paper-box", "material.eps_max", "nan"),
    ("paper-box", "material.Fr", "inf"),
    ("paper-box", "material.mu_cap", "inf"),
    ("paper-box", "material.gdot_min", "nan"),
    ("paper-box", "material.phi_deg", "nan"),
    ("paper-box", "material.p", "inf"),
    ("paper-box", "initial.eps", "inf"),
]


@pytest.mark.parametrize("scene_name, key, value", NON_FINITE)
def test_non_finite_override_names_the_key(scene_name, key, value):
    with pytest.raises(SceneError) as info:
        load_scene(scene_name, [f"{key}={value}"])
    assert key in str(info.value)


def test_cli_non_finite_override_exits_2():
    proc = subprocess.run([sys.executable, "-m", "pde_powder.cli", "run", "glycerin-box",
                           "--set", "walls.y_hi.speed=nan"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "walls.y_hi.speed" in proc.stderr + proc.stdout


# --------------------------------------------------------------------------- memory, output


def test_grid_too_large_for_memory_is_refused_before_allocating(tmp_path):
    from pde_powder.preflight import available_memory, estimate_bytes

    out = tmp_path / "never.h5"
    with time_limit(60):
        proc = subprocess.run([sys.executable, "-m", "pde_powder.cli", "run", "paper-box",
                               "--set", "grid.cells=[2000,2000,2000]", "--out", str(out)],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "grid.cells" in proc.stderr and "GiB" in proc.stderr and "available" in proc.stderr
    assert not out.exists()
    # the estimate is at least the state itself (eps and v: 4 float64 per cell) and the
    # message gives it and the memory there is
    n = 2000**3
    need = estimate_bytes(n, "semi-implicit")
    assert need > 4 * 8 * n
    assert f"{need / 2**30:.3g} GiB" in proc.stderr
    assert available_memory() is not None
    assert re.search(r"more than the [0-9.e+]+ GiB available", proc.stderr), proc.stderr


def test_memory_check_compares_estimate_and_available():
    from pde_powder.preflight import check_memory, estimate_bytes

    need = estimate_bytes(1000, "runge-kutta")
    check_memory([10, 10, 10], "runge-kutta", available=need)  # fits exactly
    with pytest.raises(SceneError, match=r"grid.cells = \[10, 10, 10\]"):
        check_memory([10, 10, 10], "runge-kutta", available=need - 1)


@pytest.mark.parametrize("where", ["/proc/x.h5", "missing-folder/x.h5", "is-a-file/x.h5"])
def test_output_that_cannot_be_written_names_out(where, tmp_path, capsys):
    from pde_powder.cli import main

    (tmp_path / "is-a-file").write_text("")
    path = where if where.startswith("/") else str(tmp_path / where)
    with time_limit(60):
        code = main(["run", "plates", "--set", "grid.cells=[1,16,1]", "--out", path, "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--out" in err and path in err
    assert not (tmp_path / "missing-folder").exists()
