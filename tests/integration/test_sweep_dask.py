"""The same tiny sweep on the local pool and on a dask LocalCluster (2 worker processes,
1 thread each) gives the same table: every observable and step count equal."""

from __future__ import annotations

import pytest

pytest.importorskip("distributed")

from pde_powder.sweep import Sweep  # noqa: E402

BASE = ["grid.cells=[3,9,3]", "run.t_end=0.03", "run.save_every=0.01"]
OBSERVABLES = ["centre_eps", "max_speed", "mean_speed_over_v0", "wall_force", "mass_drift"]


def test_dask_local_cluster_gives_the_local_pool_table(tmp_path):
    sweep = Sweep("paper-box", vary={"material.gdot_min": [1e-3, 1e-2]}, set=BASE,
                  observables=OBSERVABLES)
    pool = sweep.run(tmp_path / "pool", jobs=2, progress=False)
    dask = sweep.run(tmp_path / "dask", jobs=2, dask="local", progress=False, warm=False)
    assert [r["status"] for r in pool.rows] == ["done", "done"]
    assert [r["status"] for r in dask.rows] == ["done", "done"]
    for a, b in zip(pool.rows, dask.rows):
        assert a["name"] == b["name"] and a["steps"] == b["steps"]
        assert a["observables"] == b["observables"]
    assert pool.rows[0]["observables"] != pool.rows[1]["observables"]
