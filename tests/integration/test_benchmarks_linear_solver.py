"""The linear-solver benchmark in tiny mode: files, every variant, the same steps and the same
solution to the linear tolerance, and SGS needing fewer GMRES iterations than Jacobi (no
timing assertions)."""

from __future__ import annotations

import json


def test_linear_solver_tiny(tmp_path):
    from benchmarks import linear_solver

    linear_solver.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "linear_solver.json").read_text())
    assert (tmp_path / "linear_solver.png").read_bytes()[:4] == b"\x89PNG"
    rows = {(r["krylov"], r["preconditioner"]): r for r in data["variants"]}
    assert set(rows) == set(linear_solver.VARIANTS)
    for r in rows.values():
        assert r["steps"] > 0 and abs(r["mass_drift"]) < 1e-12
        assert r["dv_rel"] < 1e-3  # the Picard tolerance; the solves agree far better
    # scipy's and our GMRES are the same algorithm: the same iterations (+-1 per solve)
    ours, theirs = rows[("numba", "jacobi")], rows[("scipy", "jacobi")]
    assert abs(ours["gmres_total"] - theirs["gmres_total"]) <= ours["picard_total"]
    assert rows[("numba", "sgs")]["gmres_total"] < ours["gmres_total"]
