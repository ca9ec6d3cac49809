"""Tiny-mode run of the output_records benchmark: the stored file holds what each way
promises (the records and the XDMF views cost file bytes only where they are written)."""

from __future__ import annotations

import json

from benchmarks import output_records
from benchmarks.__main__ import BENCHMARKS


def test_output_records_tiny(tmp_path):
    assert "output_records" in BENCHMARKS
    output_records.run(tiny=True, out_dir=tmp_path)
    data = json.loads((tmp_path / "output_records.json").read_text())
    assert (tmp_path / "output_records.png").read_bytes()[:4] == b"\x89PNG"
    assert data["tiny"] is True
    for g in data["grids"].values():
        m = g["methods"]
        assert set(m) == set(output_records.METHODS)
        assert all(r["per_state_s"] > 0 for r in m.values())
        # the tracker records are extra datasets: the file grows
        assert m["+ xdmf + records"]["file_bytes"] > m["states only"]["file_bytes"]
