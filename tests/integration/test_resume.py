"""A run continued from its output file (``resume``) equals the unbroken run."""

import json

import h5py
import numpy as np
import pytest

from pde_powder.cli import main
from pde_powder.io import read_output
from pde_powder.scene import SceneError, load_scene
from pde_powder.scene.builtins import V0
from pde_powder.simulation import STOP_INTERRUPTED, RunInterrupted, Simulation
from pde.trackers import CallbackTracker

BOX = ["grid.cells=[3,16,5]", "run.save_every=0.01"]


def _scene(t_end, *extra):
    return load_scene("paper-box", BOX + [f"run.t_end={t_end}", *extra])


def test_fixed_step_resume_is_the_unbroken_run(tmp_path):
    fixed = ["run.adaptive=false", "run.dt=0.0025"]
    Simulation(_scene(0.03, *fixed), tmp_path / "a.h5", progress=False).run()
    resumed = Simulation(_scene(0.06, *fixed), tmp_path / "a.h5", progress=False,
                         resume=True)
    assert resumed.t_start == pytest.approx(0.03)
    res = resumed.run()
    whole = Simulation(_scene(0.06, *fixed), tmp_path / "b.h5", progress=False).run()
    np.testing.assert_allclose(res.state.data, whole.state.data, rtol=0, atol=1e-13)
    a, b = read_output(tmp_path / "a.h5"), read_output(tmp_path / "b.h5")
    # every stored time once, the same states as the unbroken file
    np.testing.assert_allclose(a.times, np.arange(7) * 0.01, atol=1e-12)
    np.testing.assert_allclose(np.asarray(a.times), np.asarray(b.times), atol=1e-12)
    np.testing.assert_allclose(np.asarray(a.data), np.asarray(b.data), rtol=0, atol=1e-13)
    segments = a.info["segments"]
    assert [s["t_start"] for s in segments] == pytest.approx([0.0, 0.03])
    assert [s["t_end"] for s in segments] == pytest.approx([0.03, 0.06])
    assert a.info["successful"] and a.info["t_final"] == pytest.approx(0.06)
    a.close(), b.close()


def test_adaptive_resume_stays_within_the_step_tolerance(tmp_path):
    # the resumed step sequence differs from the unbroken one (no error history across
    # the resume point); both runs must stay as close to a tight-tolerance run as the controller promises
    # the resumed piece may also switch the nonlinear solver (it solves the same step to
    # the same tolerance): the file records which piece used which
    Simulation(_scene(0.03, 'run.nonlinear="newton"'), tmp_path / "a.h5", progress=False).run()
    res = Simulation(_scene(0.06), tmp_path / "a.h5", progress=False, resume=True).run()
    stored = read_output(tmp_path / "a.h5")
    assert [seg["nonlinear"] for seg in stored.info["segments"]] == ["newton", "picard"]
    assert stored.info["segments"][0]["newton_steps"] > 0
    assert stored.info["segments"][1]["newton_steps"] == 0
    stored.close()
    whole = Simulation(_scene(0.06), None, progress=False).run()
    tight = Simulation(_scene(0.06, "run.tolerance=1e-5"), None, progress=False).run()
    for r in (res, whole):
        assert np.abs(r.state.data[1:] - tight.state.data[1:]).max() < 2e-3 * V0
        # run.tolerance (1e-3) relative to eps ~ 0.55
        assert np.abs(r.state.data[0] - tight.state.data[0]).max() < 5e-4
    # mass conserved across the break: the resumed run starts from the stored eps
    assert res.state.data[0].sum() == pytest.approx(whole.state.data[0].sum(), rel=1e-13)


def _first_step(res):
    return res.info["solver"]["semi_implicit"]["dt_min_used"]


def test_adaptive_resume_goes_on_with_the_proposed_step(tmp_path):
    # between wall switches a resumed run continues with the step the controller proposed
    # when the last piece ended; on a switch the walls restart impulsively, so it restarts
    # from the small first step as at t = 0
    out = tmp_path / "a.h5"
    fresh = Simulation(_scene(0.03), out, progress=False).run()
    proposed = read_output(out).info["segments"][-1]["dt_next"]
    assert proposed > 100 * _first_step(fresh)  # grown from the impulsive start
    res = Simulation(_scene(0.06), out, progress=False, resume=True).run()
    assert _first_step(res) > 0.5 * proposed
    # the same resume point made a wall switch (period 0.06 s: switches every 0.03 s)
    switch = [f"walls.{w}.period=0.06" for w in ("y_lo", "y_hi")]
    out2 = tmp_path / "b.h5"
    Simulation(_scene(0.03, *switch), out2, progress=False).run()
    res2 = Simulation(_scene(0.06, *switch), out2, progress=False, resume=True).run()
    # (the first-step rule, min(1e-3 save interval, 1e-2 acoustic limit), at the stored state)
    assert _first_step(res2) <= _first_step(fresh) < 0.01 * proposed


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    out = tmp_path / "a.h5"
    with pytest.raises(SceneError, match="no such output file"):
        Simulation(_scene(0.02), out, progress=False, resume=True)
    Simulation(_scene(0.02), out, progress=False).run()
    with pytest.raises(SceneError, match=r"already reaches t = 0\.02 s; run\.t_end"):
        Simulation(_scene(0.02), out, progress=False, resume=True)
    with pytest.raises(SceneError, match=r"different scene \(grid\.cells, run\.cfl differ\)"):
        Simulation(load_scene("paper-box", ["grid.cells=[3,16,6]", "run.save_every=0.01",
                                            "run.t_end=0.04", "run.cfl=0.3"]),
                   out, progress=False, resume=True)
    # the description is documentation: a changed one does not stop a resume
    Simulation(_scene(0.04).replace(description="edited"), out, progress=False, resume=True)
    with pytest.raises(SceneError, match="needs an output file"):
        Simulation(_scene(0.04), None, progress=False, resume=True)
    planes = tmp_path / "p.h5"
    plane = 'diagnostics.planes=[{axis="z", index=2}]'
    Simulation(_scene(0.02, plane), planes, progress=False).run()
    with pytest.raises(SceneError, match="layout 'state'.*holds layout 'planes'"):
        Simulation(_scene(0.04, plane), planes, progress=False, resume=True)
    # nothing refused was written
    with h5py.File(out, "r") as f:
        assert len(f["times"]) == 3 and len(json.loads(f.attrs["segments"])) == 1


def test_cli_resume(tmp_path, capsys):
    out = str(tmp_path / "a.h5")
    args = ["run", "paper-box", "--quiet", "--out", out] + sum((["--set", o] for o in BOX), [])
    assert main(args + ["--set", "run.t_end=0.02"]) == 0
    capsys.readouterr()
    assert main(args + ["--set", "run.t_end=0.04", "--resume"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["t_start_s"] == pytest.approx(0.02)
    assert summary["t_final_s"] == pytest.approx(0.04)
    assert main(args + ["--no-out", "--resume", "--set", "run.t_end=0.06"]) == 2
    assert "--resume: needs the output file" in capsys.readouterr().err


def test_checkpoint_keeps_the_last_state_and_resumes_as_the_full_file(tmp_path, capsys):
    # a checkpoint (the last stored state and the attributes) continues the run exactly as
    # the full output file does: same state, same segments, one stored state less history
    fixed = ["run.adaptive=false", "run.dt=0.0025"]
    full, ckpt = tmp_path / "a.h5", tmp_path / "ckpt.h5"
    Simulation(_scene(0.03, *fixed), full, progress=False).run()
    assert main(["checkpoint", str(full), str(ckpt)]) == 0
    assert "t = 0.03 s" in capsys.readouterr().out
    with h5py.File(full, "r") as a, h5py.File(ckpt, "r") as c:
        np.testing.assert_array_equal(c["data"][0], a["data"][-1])
        assert list(c["times"]) == [a["times"][-1]]
        assert json.loads(c.attrs["segments"]) == json.loads(a.attrs["segments"])
        assert json.loads(c.attrs["scene_toml"]) == json.loads(a.attrs["scene_toml"])
        assert json.loads(c.attrs["checkpoint"])["dropped_times_s"] == pytest.approx(
            [0.0, 0.01, 0.02])
    res_c = Simulation(_scene(0.06, *fixed), ckpt, progress=False, resume=True).run()
    res_a = Simulation(_scene(0.06, *fixed), full, progress=False, resume=True).run()
    np.testing.assert_array_equal(res_c.state.data, res_a.state.data)
    c, a = read_output(ckpt), read_output(full)
    np.testing.assert_allclose(c.times, [0.03, 0.04, 0.05, 0.06], atol=1e-12)
    np.testing.assert_array_equal(np.asarray(c.data), np.asarray(a.data)[3:])
    assert [s["t_start"] for s in c.info["segments"]] == pytest.approx([0.0, 0.03])
    c.close(), a.close()
    # nothing to continue from, or the checkpoint over its source: a clear error
    assert main(["checkpoint", str(tmp_path / "none.h5"), str(ckpt)]) == 2
    assert "no such output file" in capsys.readouterr().err
    assert main(["checkpoint", str(ckpt), str(ckpt)]) == 2
    assert "must not overwrite its source" in capsys.readouterr().err


def _interrupt_at(t_stop):
    def callback(state, t):
        if t >= t_stop - 1e-12:
            raise KeyboardInterrupt
    return CallbackTracker(callback, interrupts=0.01)


@pytest.mark.parametrize("where", ["between steps", "inside a numba call"])
def test_interrupted_run_keeps_its_output_and_resumes(tmp_path, monkeypatch, ctrl_c_in_gmres,
                                                     where):
    out = tmp_path / "a.h5"
    sim = Simulation(_scene(0.05), out, progress=False)
    if where == "between steps":
        trackers = [_interrupt_at(0.02)]  # after the state at 0.02 s is stored
    else:
        # Ctrl-C inside a compiled kernel reaches Python as a SystemError caused by it
        # (the first linear solve after the state at 0.02 s is stored)
        armed = []
        ctrl_c_in_gmres(armed)
        trackers = [CallbackTracker(lambda state, t: armed.append(t) if t >= 0.02 - 1e-12
                                    else None, interrupts=0.01)]
    with pytest.raises(RunInterrupted, match="continue it with resume"):
        sim.run(trackers)
    monkeypatch.undo()
    st = read_output(out)
    n = len(st)
    assert n >= 2 and st.info["stop_reason"] == STOP_INTERRUPTED and not st.info["successful"]
    (seg,) = st.info["segments"]
    assert seg["t_stored"] == pytest.approx(float(st.times[n - 1]))
    st.close()
    res = Simulation(_scene(0.05), out, progress=False, resume=True).run()
    st = read_output(out)
    np.testing.assert_allclose(st.times, np.arange(6) * 0.01, atol=1e-12)
    assert st.info["successful"] and len(st.info["segments"]) == 2
    st.close()
    assert np.all(np.isfinite(res.state.data))


def _interrupting(real, armed, after, how):
    """``real`` that raises Ctrl-C as ``how`` says on its ``after``-th call once armed."""
    calls = []

    def wrapped(*args, **kwargs):
        if armed:
            calls.append(1)
        if len(calls) == after:
            if how != "SystemError from a numba call":
                raise KeyboardInterrupt
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise SystemError("returned a result with an exception set") from exc
        return real(*args, **kwargs)

    return wrapped


@pytest.mark.parametrize("how", ["KeyboardInterrupt", "SystemError from a numba call",
                                 "in the step control"])
def test_interrupt_between_stored_times_keeps_the_last_accepted_state(tmp_path, monkeypatch,
                                                                      how):
    # Ctrl-C in the middle of a step, between stored times: the file gets the last accepted
    # state at its time, so a resume loses none of the piece, and it stores on the grid.
    # In the step control the step's new state is already in the state array: it must not
    # be kept (the step is not accepted yet)
    from pde_powder.stepping import krylov
    from pde_powder.stepping.semi_implicit import SemiImplicitSolver
    armed = []  # some steps after the state at 0.02 s is stored
    if how == "in the step control":
        monkeypatch.setattr(SemiImplicitSolver, "step_size_control", _interrupting(
            SemiImplicitSolver.step_size_control, armed, 3, how))
    else:
        monkeypatch.setattr(krylov, "gmres", _interrupting(krylov.gmres, armed, 20, how))
    out = tmp_path / "a.h5"
    with pytest.raises(RunInterrupted):
        Simulation(_scene(0.05), out, progress=False).run([CallbackTracker(
            lambda state, t: armed.append(t) if t >= 0.02 - 1e-12 else None, interrupts=0.01)])
    monkeypatch.undo()
    st = read_output(out)
    times = np.asarray(st.times)
    t_i, kept = float(times[-1]), np.array(st.data[-1])
    (seg,) = st.info["segments"]
    st.close()
    assert 0 < t_i < 0.05 and abs(t_i / 0.01 - round(t_i / 0.01)) > 1e-6  # off the grid
    assert seg["t_stored"] == seg["t_end"] == pytest.approx(t_i, abs=0)
    # the kept state is the accepted state at t_i, not a half-done step: a run told to end
    # at t_i takes the same steps (the last one clipped to t_i by rounding at most)
    to_t_i = Simulation(_scene(t_i), None, progress=False).run()
    np.testing.assert_allclose(kept, to_t_i.state.data, rtol=0, atol=1e-10)
    res = Simulation(_scene(0.05), out, progress=False, resume=True).run()
    st = read_output(out)
    grid = [t for t in np.arange(6) * 0.01 if abs(t - t_i) > 1e-12]
    np.testing.assert_allclose(np.sort(np.r_[grid, t_i]), st.times, atol=1e-12)
    assert st.info["successful"] and len(st.info["segments"]) == 2
    st.close()
    # mass conserved across the interrupt
    assert res.state.data[0].sum() == pytest.approx(to_t_i.state.data[0].sum(), rel=1e-13)


def test_sigterm_stops_a_run_like_ctrl_c(tmp_path):
    # `kill PID` stops a run keeping its output, as Ctrl-C does (a background job started by
    # a script ignores SIGINT); the default SIGTERM disposition is back afterwards
    import os
    import signal

    sent = []

    def terminate(state, t):
        if t >= 0.02 - 1e-12 and not sent:
            sent.append(t)
            os.kill(os.getpid(), signal.SIGTERM)

    out = tmp_path / "a.h5"
    with pytest.raises(RunInterrupted, match="continue it with resume"):
        Simulation(_scene(0.05), out, progress=False).run(
            [CallbackTracker(terminate, interrupts=0.01)])
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    st = read_output(out)
    assert st.info["stop_reason"] == STOP_INTERRUPTED and not st.info["successful"]
    assert 0.02 - 1e-12 <= float(st.times[-1]) < 0.05
    st.close()
    Simulation(_scene(0.05), out, progress=False, resume=True).run()
    st = read_output(out)
    assert st.info["successful"] and float(st.times[-1]) == pytest.approx(0.05)
    st.close()


def test_sigterm_handler_of_the_caller_is_left_alone(tmp_path):
    import os
    import signal

    caught = []
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: caught.append(signum))
    try:
        def terminate(state, t):
            if t >= 0.02 - 1e-12 and not caught:
                os.kill(os.getpid(), signal.SIGTERM)

        res = Simulation(_scene(0.03), None, progress=False).run(
            [CallbackTracker(terminate, interrupts=0.01)])
        assert caught == [signal.SIGTERM] and np.all(np.isfinite(res.state.data))
    finally:
        signal.signal(signal.SIGTERM, previous)
