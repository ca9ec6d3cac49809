"""The preconditioner benchmark in tiny mode (files, every variant solving every captured
system to the stepper's tolerance, the same solutions; no timing assertions), and a
semi-implicit run with ``gmg`` against the same run with ``sgs``."""

from __future__ import annotations

import json

import numpy as np


def test_preconditioners_tiny(tmp_path):
    from benchmarks import preconditioners

    preconditioners.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "preconditioners.json").read_text())
    assert (tmp_path / "preconditioners.png").read_bytes()[:4] == b"\x89PNG"
    names = {name for name, _ in preconditioners.variants(True)}
    systems = {r["system"] for r in data["rows"]}
    assert len(systems) == 2
    assert {(r["system"], r["preconditioner"]) for r in data["rows"]} == {
        (s, n) for s in systems for n in names}
    for r in data["rows"]:
        assert r["info"] == 0 and r["iterations"] > 0
        assert r["residual"] < 1.01e-4  # the stepper's rtol: max(1e-8, picard_tol / 10)
        assert r["dx_rel_sgs"] < 1e-3
        assert len(r["load_1min"]) == 1  # one timed repeat in tiny mode


def test_semi_implicit_run_with_gmg_equals_the_run_with_sgs():
    """paper-box on 4 x 12 x 6 cells to T/256 in 10 fixed steps, solved tightly
    (picard_tol 1e-9): the preconditioner changes only the iterations, so the states
    agree to the tolerance (adaptive steps would add the controller's tolerance)."""
    from pde_powder.scene import load_scene
    from pde_powder.scene.builtins import T
    from pde_powder.simulation import Simulation

    states = {}
    for pc in ("sgs", "gmg"):
        scene = load_scene("paper-box", ["grid.cells=[4,12,6]", f"run.t_end={T / 256!r}",
                                         f"run.save_every={T / 256!r}", "run.adaptive=false",
                                         f"run.dt={T / 2560!r}", "run.picard_tol=1e-9",
                                         f'run.preconditioner="{pc}"',
                                         "diagnostics.progress=false"])
        res = Simulation(scene, progress=False).run()
        states[pc] = res.state.data
        stats = res.info["solver"]["semi_implicit"]
        assert stats["steps"] == 10 and stats["accepted_unconverged"] == 0
    v_ref = np.abs(states["sgs"][1:]).max()
    assert np.abs(states["gmg"][1:] - states["sgs"][1:]).max() < 1e-6 * v_ref
    assert np.abs(states["gmg"][0] - states["sgs"][0]).max() < 1e-9


def test_nonlinear_steps_tiny(tmp_path):
    """Every combination solves the captured step, and at the default picard_tol the
    error against the tight reference solve is below 10 % of the step's change."""
    from benchmarks import nonlinear_steps as NS

    NS.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "nonlinear_steps.json").read_text())
    rows = data["rows"]
    assert len(rows) == (len(NS.PRECONDITIONERS) * len(NS.METHODS) * len(NS.GUESSES)
                         * len(NS.TOLERANCES))
    assert all(r["ok"] and r["iterations"] > 0 for r in rows)
    for r in rows:
        if r["picard_tol"] == NS.TOLERANCES[0]:
            assert r["err_over_change"] < 0.1, r
