"""Where the compiled kernels are cached: a folder per source hash, under $PDE_POWDER_CACHE,
or $NUMBA_CACHE_DIR as the user sets it; one folder per pytest-xdist worker in the tests."""

import os
import re
import subprocess
import sys

import numba
import pytest

import pde_powder.physics  # noqa: F401  (sets numba's cache folder)

PRINT_DIR = "import pde_powder.physics, numba; print(numba.config.CACHE_DIR)"


def _cache_dir(**env) -> str:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("NUMBA_CACHE_DIR", "PDE_POWDER_CACHE")}
    out = subprocess.run([sys.executable, "-c", PRINT_DIR], env={**clean, **env},
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_cache_folder_is_under_pde_powder_cache_and_named_by_a_source_hash(tmp_path):
    got = _cache_dir(PDE_POWDER_CACHE=str(tmp_path))
    assert os.path.dirname(got) == str(tmp_path)
    assert re.fullmatch(r"numba-[0-9a-f]{12}", os.path.basename(got)), got


def test_a_user_set_numba_cache_dir_is_left_alone(tmp_path):
    assert _cache_dir(NUMBA_CACHE_DIR=str(tmp_path), PDE_POWDER_CACHE="/elsewhere") == str(tmp_path)


@pytest.mark.skipif(not os.environ.get("PYTEST_XDIST_WORKER"), reason="only under pytest-xdist")
@pytest.mark.skipif(bool(os.environ.get("NUMBA_CACHE_DIR")), reason="NUMBA_CACHE_DIR set by the user")
def test_each_xdist_worker_compiles_into_its_own_folder():
    worker = os.environ["PYTEST_XDIST_WORKER"]
    parts = numba.config.CACHE_DIR.split(os.sep)
    assert f"xdist-{worker}" in parts, numba.config.CACHE_DIR
