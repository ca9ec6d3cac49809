"""An output file survives SIGKILL at any moment: it opens (h5py, plain py-pde, our
readers), holds every state stored before the kill, bitwise, and a run continues from it.

A driver subprocess writes states through ``open_output`` as Simulation does and forks a
writer per case that is killed with SIGKILL: (1) at every step of one change of the file
(every file-system call and HDF5 call it makes, counted in a dry run), for a stored state,
for the end of the writing and for the attributes written after the run; (2) at seeded
random moments while it stores 2 mm glycerin-box states back to back, so the kills land
inside HDF5's and the kernel's writes. The expected states are known independently: state
k is ``default_rng(k).random(shape)`` at t = 0.1 k. A real run (the CLI) is killed too and
resumed. The control: the same random kills leave py-pde's own FileStorage unreadable.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pde
import pytest

from pde_powder.io import atomic, open_output, read_resume_point
from pde_powder.scene import load_scene, scene_to_toml
from pde_powder.simulation import Simulation
from pde_powder.viz import load_run

REPO = Path(__file__).resolve().parents[2]
SMALL = [4, 16, 6]
LARGE = [14, 112, 26]  # glycerin-box at 2 mm
N_STATES = 3

DRIVER = r'''
import json, os, random, signal, sys, time
import numpy as np, pde, h5py, shutil
from pde_powder.io import open_output, mark_output, atomic
from pde_powder.scene import load_scene, scene_to_toml

args = json.loads(sys.argv[1])
cells = args["cells"]
toml = scene_to_toml(load_scene("glycerin-box", [f"grid.cells={cells}"]))
grid = pde.CartesianGrid([(0, 1)] * 3, cells)
shape = (4, *cells)

def state(k):
    d = np.random.default_rng(k).random(shape)
    return pde.FieldCollection([pde.ScalarField(grid, d[0]), pde.VectorField(grid, d[1:])])

EVENTS = [(os, "replace"), (os, "link"), (os, "unlink"), (shutil, "copyfile"),
          (atomic, "_fsync"), (atomic, "_catch_up"), (h5py.File, "close"),
          (h5py.Dataset, "resize"), (h5py.Dataset, "__setitem__"),
          (h5py.AttributeManager, "__setitem__")]
count = [0]
armed = [False]

def hook(kill_at):
    for owner, name in EVENTS:
        real = getattr(owner, name)
        def wrapped(*a, _real=real, **k):
            if armed[0]:
                count[0] += 1
                if count[0] == kill_at:
                    os.kill(os.getpid(), signal.SIGKILL)
            return _real(*a, **k)
        setattr(owner, name, wrapped)

def log(line):
    fd = os.open("log", os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.write(fd, f"{line}\n".encode())
    os.close(fd)

def steps(n_states):
    """The changes of a run's file as Simulation makes them, in the working folder."""
    ctx = {}
    def first():
        ctx["st"] = open_output("o.h5", toml)
        ctx["st"].start_writing(state(0))
        ctx["st"].append(state(0), 0.0)
        log(0)
    def append(k):
        ctx["st"].append(state(k), 0.1 * k)
        log(k)
    def end():
        ctx["st"].end_writing()
        ctx["st"].close()
    def mark():
        mark_output("o.h5", {"stop_reason": "finished"})
        log("marked")
    def resume():
        st = open_output("o.h5", toml, append=True)
        st.start_writing(state(0))
        st.append(state(n_states), 0.1 * n_states)
        log(n_states)
    return ([("append 0", first)] + [(f"append {k}", lambda k=k: append(k))
                                      for k in range(1, n_states)]
            + [("end_writing", end), ("mark_output", mark), ("resume", resume)])

def child(folder, fn, kill_at):
    """Fork: a copy of the working folder, where ``fn`` runs with the kill armed."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            shutil.copytree(".", folder)
            os.chdir(folder)
            hook(kill_at)
            armed[0] = True
            fn()
            os.write(w, str(count[0]).encode())
        finally:
            os._exit(3)
    os.close(w)
    _, status = os.waitpid(pid, 0)
    got = os.read(r, 100)
    os.close(r)
    return os.WIFSIGNALED(status) and os.WTERMSIG(status) == 9, got

out = args["dir"]
cases = []
if args["mode"] == "steps":
    work = os.path.join(out, "work")
    os.makedirs(work)
    os.chdir(work)
    for target, fn in steps(args["n"]):
        if target in args["targets"]:
            _, got = child(os.path.join(out, "dry"), fn, 0)  # counts the events of ``fn``
            shutil.rmtree(os.path.join(out, "dry"))
            for kill_at in range(1, int(got) + 1):
                d = os.path.join(out, f"{target.replace(' ', '_')}-{kill_at}")
                killed, _ = child(d, fn, kill_at)
                cases.append({"dir": d, "target": target, "kill_at": kill_at,
                              "killed": killed})
        fn()  # the change itself, to go on to the next
else:
    rnd = random.Random(args["seed"])
    for i in range(args["kills"]):
        d = os.path.join(out, f"random-{i}")
        os.makedirs(d)
        os.chdir(d)
        pid = os.fork()
        if pid == 0:
            try:
                if args.get("storage") == "py-pde":  # the control: py-pde's own FileStorage
                    st = pde.FileStorage("o.h5", write_mode="truncate", info={"scene_toml": toml})
                    st.start_writing(state(0))
                    for k in range(1000):
                        st.append(state(k), 0.1 * k)
                        log(k)
                for _, fn in steps(1000):
                    fn()
            finally:
                os._exit(3)
        # at a random moment after 1 to 3 stored states: the writer stores back to back
        while not (os.path.exists("log") and len(open("log").read().split()) >= 1 + i % 3):
            time.sleep(0.002)
        delay = rnd.uniform(0.0, args["window_s"])
        time.sleep(delay)
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        cases.append({"dir": d, "target": "random", "delay_s": delay,
                      "killed": os.WIFSIGNALED(status) and os.WTERMSIG(status) == 9})
print(json.dumps(cases))
'''


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _drive(tmp_path, **args):
    args["dir"] = str(tmp_path)
    res = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(args)], capture_output=True,
                         text=True, env=_env(), timeout=300)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def _expected(k, cells):
    return np.random.default_rng(k).random((4, *cells))


def _check(case, cells):
    """The file of a killed writer holds the states it stored, readable every way; returns
    the number of states."""
    path = Path(case["dir"]) / "o.h5"
    log = Path(case["dir"]) / "log"
    lines = log.read_text().split() if log.exists() else []
    logged = [int(s) for s in lines if s != "marked"]
    n_logged = len(logged)  # states whose append had returned when the writer died
    assert case["killed"], case
    if not path.exists():  # killed while the first change created it
        assert n_logged == 0
        return 0
    with h5py.File(path, "r") as f:
        n = len(f["times"])
        assert f["data"].shape[0] == n
        if "data_length" in f.attrs:
            assert json.loads(f.attrs["data_length"]) == n
    # the state being appended at the kill may be in the file or not; no other may be missing
    assert n_logged <= n <= n_logged + 1, (case, n, n_logged)
    st = pde.FileStorage(str(path), write_mode="readonly")
    try:
        assert len(st) == n
        np.testing.assert_array_equal(np.asarray(st.times), 0.1 * np.arange(n))
        for k in range(n):
            np.testing.assert_array_equal(st.data[k], _expected(k, cells))
        if n:
            assert st[n - 1].grid.shape == tuple(cells)
        assert "scene_toml" in st.info
        if "marked" in lines:
            assert st.info["stop_reason"] == "finished"
    finally:
        st.close()
    if n:
        point = read_resume_point(path)
        np.testing.assert_array_equal(point.data, _expected(n - 1, cells))
        run = load_run(path)
        np.testing.assert_array_equal(run.v[-1], _expected(n - 1, cells)[1:])
    return n


def _resume(path, n, cells):
    """Continue a killed file as a resumed run does: the next state is appended."""
    grid = pde.CartesianGrid([(0, 1)] * 3, cells)
    d = _expected(n, cells)
    fc = pde.FieldCollection([pde.ScalarField(grid, d[0]), pde.VectorField(grid, d[1:])])
    st = open_output(path, "", append=True)
    st.start_writing(fc)
    st.append(fc, 0.1 * n)
    st.end_writing()
    st.close()
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["times"][:], 0.1 * np.arange(n + 1))
        np.testing.assert_array_equal(f["data"][n], d)
    assert not any(p.exists() for p in atomic.side_files(path).values())  # tidied


def test_kill_at_every_step_of_a_change(tmp_path):
    targets = ["append 0", "append 2", "end_writing", "mark_output", "resume"]
    cases = _drive(tmp_path, mode="steps", cells=SMALL, n=N_STATES, targets=targets)
    assert {c["target"] for c in cases} == set(targets)
    assert len(cases) > 5 * len(targets)  # every change makes many calls
    for case in cases:
        n = _check(case, SMALL)
        if case["target"] in ("end_writing", "mark_output"):
            assert n == N_STATES
        if case["target"] == "resume":
            assert n in (N_STATES, N_STATES + 1)
    # a file killed inside its first append has no state: nothing to resume from, still valid
    for case in cases[::3]:
        path = Path(case["dir"]) / "o.h5"
        if not path.exists():
            continue
        with h5py.File(path, "r") as f:
            n = len(f["times"])
        if n:
            _resume(path, n, SMALL)


def test_kill_at_random_moments_of_large_writes(tmp_path):
    cases = _drive(tmp_path, mode="random", cells=LARGE, seed=18, kills=6, window_s=0.6)
    counts = [_check(case, LARGE) for case in cases]
    assert max(counts) >= 2  # the kills fell after some stored states
    _resume(Path(cases[0]["dir"]) / "o.h5", counts[0], LARGE)


def test_the_kills_break_py_pdes_own_file_storage(tmp_path):
    # the control: py-pde's FileStorage keeps the file open while it writes; the same kills
    # leave files that do not open
    cases = _drive(tmp_path, mode="random", cells=LARGE, seed=18, kills=3, window_s=0.6,
                   storage="py-pde")
    unreadable = 0
    for case in cases:
        assert case["killed"]
        try:
            with h5py.File(Path(case["dir"]) / "o.h5", "r") as f:
                len(f["times"])
        except OSError:
            unreadable += 1
    assert unreadable >= 1, unreadable


def test_killed_run_resumes(tmp_path):
    # a real run of the CLI, killed with SIGKILL after some stored states, continues with
    # --resume to the states of the unbroken run
    opts = [f"grid.cells={SMALL}", "run.t_end=0.12", "run.save_every=0.01",
            "run.adaptive=false", "run.dt=0.0025"]
    scene = load_scene("glycerin-box", opts)
    whole = tmp_path / "whole.h5"
    Simulation(scene, whole, progress=False).run()  # also compiles for the subprocess
    out = tmp_path / "killed.h5"
    cmd = [sys.executable, "-m", "pde_powder.cli", "run", "glycerin-box", "--quiet",
           "--out", str(out)] + sum((["--set", o] for o in opts), [])
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    stored = 0
    while stored < 4 and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
        # a reader holds the version it opened: the writer must not change it under it
        try:
            reader = pde.FileStorage(str(out), write_mode="readonly")
            stored = len(reader)
            reader.close()
        except (OSError, KeyError):
            stored = 0
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it was killed"
    st = pde.FileStorage(str(out), write_mode="read_only")  # as the README reads a file
    n = len(st)
    assert n >= 4
    ref = pde.FileStorage(str(whole), write_mode="readonly")
    np.testing.assert_array_equal(np.asarray(st.times), np.asarray(ref.times)[:n])
    np.testing.assert_array_equal(np.asarray(st.data), np.asarray(ref.data)[:n])
    st.close()
    Simulation(scene, out, progress=False, resume=True).run()
    st = pde.FileStorage(str(out), write_mode="readonly")
    np.testing.assert_allclose(np.asarray(st.times), np.asarray(ref.times), atol=1e-12)
    np.testing.assert_allclose(np.asarray(st.data), np.asarray(ref.data), rtol=0, atol=1e-12)
    assert st.info["successful"]
    st.close(), ref.close()


def _small_states():
    """k -> the k-th expected state (_expected) as a FieldCollection on the SMALL grid."""
    grid = pde.CartesianGrid([(0, 1)] * 3, SMALL)

    def state(k):
        d = _expected(k, SMALL)
        return pde.FieldCollection([pde.ScalarField(grid, d[0]), pde.VectorField(grid, d[1:])])

    return state


def test_a_reader_keeps_the_version_it_opened(tmp_path):
    # h5py readers lock the file they open; a change finds the spare locked and starts
    # from a fresh copy instead, so the reader's version stays as it was
    path = tmp_path / "o.h5"
    state = _small_states()
    st = open_output(path, "")
    st.start_writing(state(0))
    st.append(state(0), 0.0)
    readers = []
    for k in range(1, 4):
        readers.append(pde.FileStorage(str(path), write_mode="readonly"))
        st.append(state(k), 0.1 * k)
        assert len(st) == k + 1
    st.end_writing()
    st.close()
    for k, reader in enumerate(readers):
        assert len(reader) == k + 1
        np.testing.assert_array_equal(reader.data[k], _expected(k, SMALL))
        reader.close()
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["data"][:], [_expected(k, SMALL) for k in range(4)])


@pytest.mark.parametrize("spare", ["damaged", "of another run", "ahead of the file"])
def test_a_spare_that_is_not_an_earlier_version_is_replaced(tmp_path, spare):
    # the spare is only trusted as an earlier version of the output; anything else (bytes
    # overwritten, another run's file, a state the output lacks) is dropped for a copy
    path = tmp_path / "o.h5"
    state = _small_states()
    st = open_output(path, "")
    st.start_writing(state(0))
    for k in range(3):
        st.append(state(k), 0.1 * k)
    side = atomic.side_files(path)["spare"]
    if spare == "damaged":
        with open(side, "r+b") as f:
            f.seek(0)
            f.write(b"\0" * 4096)
    elif spare == "of another run":
        with h5py.File(side, "a") as f:
            f["times"][1] = 7.0
    else:
        with h5py.File(side, "a") as f:
            for name in ("times", "data"):
                f[name].resize(5, axis=0)
    st.append(state(3), 0.1 * 3)
    st.end_writing()
    st.close()
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["times"][:], 0.1 * np.arange(4))
        np.testing.assert_array_equal(f["data"][:], [_expected(k, SMALL) for k in range(4)])


def test_a_plane_file_reads_between_stored_states(tmp_path):
    # between two stored states the file is closed and complete (what a kill there leaves):
    # a plane file reads with read_planes and plain py-pde before its writing ends
    from pde_powder.io import plane_output, read_planes

    grid = pde.CartesianGrid([(0, 1)] * 3, SMALL)
    planes = plane_output(grid, [(2, 1, 0.25), (2, 4, 0.75)])
    path = tmp_path / "p.h5"
    st = open_output(path, "", planes=planes)
    for k in range(3):
        d = _expected(k, SMALL)
        fc = pde.FieldCollection([pde.ScalarField(grid, d[0]), pde.VectorField(grid, d[1:])])
        stored = planes.transformation(fc, 0.1 * k)
        if k == 0:
            st.start_writing(stored)
        st.append(stored, 0.1 * k)
    pd = read_planes(path)  # the writing has not ended
    np.testing.assert_array_equal(pd.times, 0.1 * np.arange(3))
    for k in range(3):
        d = _expected(k, SMALL)
        for plane, index in zip(pd.planes, (1, 4)):
            np.testing.assert_array_equal(plane.eps[k], d[0][:, :, index])
            np.testing.assert_array_equal(plane.v[k], d[1:][:, :, :, index])
    plain = pde.FileStorage(str(path), write_mode="readonly")
    assert len(plain) == 3 and plain[2][0].label == "eps@z1"
    plain.close()
    st.end_writing()
    st.close()
