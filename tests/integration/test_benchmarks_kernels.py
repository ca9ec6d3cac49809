"""The kernels benchmark in tiny mode: files, every kernel timed, the numba Krylov sweeps
agreeing with their numpy twins; and its baseline loader, which imports the kernels of a
git revision beside the working tree's (no timing assertions)."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest


def test_kernels_tiny(tmp_path):
    from benchmarks import kernels

    kernels.run(tiny=True, out_dir=tmp_path, baseline="")
    data = json.loads((tmp_path / "kernels.json").read_text())
    assert (tmp_path / "kernels.png").read_bytes()[:4] == b"\x89PNG"
    assert set(data["kernels"]) == {"face_viscosities", "face_tangents", "implicit_operator",
                                    "tangent_operator", "grad_div", "sgs",
                                    "basis_dots", "subtract_projection", "add_combination",
                                    "anderson_update"}
    for r in data["kernels"].values():
        assert r["s"] > 0
    assert max(data["twin_agreement"].values()) < 1e-12
    parts = data["per_gmres_iteration_s"]
    assert parts["newton"] > data["kernels"]["tangent_operator"]["s"]
    assert "baseline" not in data


def _git_ok() -> bool:
    if shutil.which("git") is None:
        return False
    return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _git_ok(), reason="needs a git checkout")
def test_baseline_kernels_load_and_agree_with_the_working_tree():
    """The modules at HEAD import under other names and compute what the working tree's do."""
    from benchmarks import kernels
    from pde_powder.stepping import krylov

    mods = kernels.load_baseline("HEAD")
    assert set(mods) == set(kernels.BASELINE_MODULES)
    assert mods["krylov"] is not krylov
    rng = np.random.default_rng(3)
    basis, w = rng.standard_normal((4, 1000)), rng.standard_normal(1000)
    got, ref = np.empty(3), np.empty(3)
    mods["krylov"].basis_dots(basis, 3, w, got)
    krylov.basis_dots_numpy(basis, 3, w, ref)
    np.testing.assert_allclose(got, ref, rtol=1e-12)
