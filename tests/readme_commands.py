"""The README's shell commands: extract them, check them, and run them top to bottom.

    python tests/readme_commands.py               # list the commands and the problems found
    python tests/readme_commands.py --run         # run them at small size in a fresh clone
    python tests/readme_commands.py --time OUT.json   # time the affordable ones at full size

Every ```bash block of README.md is read; a line is one shell command (a trailing backslash
continues it, ``&&`` chains, ``>`` redirects). :func:`problems` checks each ``pde-powder``
command as a new user would meet it: every ``run`` has its own ``--out`` (a ``--resume``
reuses the output it continues), a bare ``pde-powder`` comes after the line that activates
the virtual environment, every ``--set`` key and value is a valid scene override
(:func:`pde_powder.scene.load_scene` accepts it), and every ``--set`` value with brackets,
braces or glob characters is quoted, so that zsh does not expand it.

``--run`` copies the README into a fresh clone of the checkout (``git clone --local``, or a
new folder outside git) and runs the commands in a fresh ``bash`` with a bare ``PATH``: the
shell finds ``pde-powder`` only through the README's own activation line. Three things are
replaced, and the test says so: the set-up line (``python3 -m venv ... pip install``) by a
``.venv/bin`` whose ``python`` and ``pde-powder`` run the package of this checkout (``-P``
keeps the clone's own copy off ``sys.path``: its new paths would make numba compile every
kernel again, minutes on two cores); the test-suite
line (``pytest``), which would run the suite inside its own test; and the size, by extra
``--set`` overrides after the README's (later ones win) that shrink each run to a few cells
and :data:`T_SMALL` seconds. ```python blocks are not run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

OPERATORS = ("&&", "||", ";", ">", ">>", "|")
#: simulated time of each run at small size (s); one stored-state interval
T_SMALL = 0.0275
#: grid of each run at small size
CELLS_SMALL = "[3,8,3]"
GLOB = re.compile(r"[\[\]{}*?]")


@dataclasses.dataclass
class Command:
    """One README command line: where it is, its text and its shell words."""

    line: int
    text: str
    words: list

    def parts(self):
        """The commands chained in this line, each as its words (operators dropped)."""
        out, cur = [], []
        for w in self.words:
            if w in ("&&", "||", ";"):
                out.append(cur)
                cur = []
            else:
                cur.append(w)
        out.append(cur)
        return [p for p in out if p]


def extract(text: str) -> list:
    """The shell commands of every ```bash block of ``text`` (README markdown), in order."""
    cmds, in_bash, pending, start = [], False, "", 0
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped.startswith("```"):
            in_bash = (not in_bash) and stripped[3:].strip() in ("bash", "sh", "shell")
            continue
        if not in_bash:
            continue
        if not pending:
            start = number
        if stripped.endswith("\\"):
            pending += stripped[:-1] + " "
            continue
        full = (pending + stripped).strip()
        pending = ""
        lex = shlex.shlex(full, posix=True, punctuation_chars=";&|>")
        lex.whitespace_split = True
        lex.commenters = "#"
        words = list(lex)
        if words:
            cmds.append(Command(start, full, words))
    return cmds


def _pde_powder(words):
    """The argument list after ``pde-powder`` (None when the command is something else)."""
    if words and os.path.basename(words[0]) == "pde-powder":
        return words[1:]
    return None


def _redirect_target(words):
    return words[words.index(">") + 1] if ">" in words else None


def _options(args, name):
    """Every value of option ``name`` in ``args`` (``--set A --set B`` -> [A, B])."""
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == name]


def problems(cmds) -> list:
    """What a new user would trip on, one message per problem (empty: the commands are sound)."""
    from pde_powder.scene import SceneError, load_scene

    found, written, outs, activated = [], {}, {}, False
    for cmd in cmds:
        for words in cmd.parts():
            if words[0] in (".", "source") and words[1:2] and words[1].endswith("activate"):
                activated = True
            if words[0] == "pde-powder" and not activated:
                found.append(f"README.md:{cmd.line}: bare 'pde-powder' before the virtual "
                             "environment is activated (command not found in a fresh shell)")
            args = _pde_powder(words)
            if args is None or not args:
                continue
            where = f"README.md:{cmd.line}"
            if args[0] == "scene" and len(args) > 1 and not args[1].startswith("-"):
                target = _redirect_target(args)
                if target:
                    written[target] = args[1]
            if args[0] != "run":
                continue
            for value in _options(args, "--set"):
                quoted = f"'{value}'" in cmd.text or f'"{value}"' in cmd.text
                if GLOB.search(value) and not quoted:
                    found.append(f"{where}: --set {value} holds glob characters and is not "
                                 "quoted (zsh expands it)")
            scene = args[1]
            source = written.get(scene, scene)
            try:
                load_scene(source, _options(args, "--set"))
            except SceneError as exc:
                found.append(f"{where}: {scene} with its --set overrides is refused: {exc}")
            if "--explain" in args or "--no-out" in args:
                continue
            out = _options(args, "--out")
            if not out:
                found.append(f"{where}: 'pde-powder run' without --out writes SCENE.h5, "
                             "which another line may overwrite")
                continue
            if "--resume" in args:
                if out[0] not in outs:
                    found.append(f"{where}: --resume continues {out[0]}, which no earlier "
                                 "line writes")
            elif out[0] in outs:
                found.append(f"{where}: --out {out[0]} is also written by README.md:"
                             f"{outs[out[0]]}")
            else:
                outs[out[0]] = cmd.line
    return found


def _small(words, t_end):
    """The same ``pde-powder run`` words with overrides that make it small and short."""
    args = list(words)
    if _pde_powder(args) is None or len(args) < 2 or args[1] != "run" or "--explain" in args:
        return args
    return args + ["--set", f"grid.cells={CELLS_SMALL}", "--set", f"run.t_end={t_end}",
                   "--set", f"run.save_every={T_SMALL}", "--quiet"]


def _shell_line(words):
    return " ".join(w if w in OPERATORS else shlex.quote(w) for w in words)


def script(cmds, small=True) -> tuple:
    """(bash script, lines left out with the reason) for running ``cmds`` in a fresh clone."""
    lines, skipped = ["set -e -x"], []
    for cmd in cmds:
        words = cmd.words
        if any(w.endswith("pip") or w == "venv" for w in words):
            skipped.append((cmd.line, "set-up: the clone gets a .venv of this checkout"))
            continue
        if "pytest" in words:
            skipped.append((cmd.line, "the test suite (it would run inside its own test)"))
            continue
        if small:
            t_end = 2 * T_SMALL if "--resume" in words else T_SMALL
            parts, cur = [], []
            for w in words:
                if w in ("&&", "||", ";"):
                    parts += _small(cur, t_end) + [w]
                    cur = []
                else:
                    cur.append(w)
            words = parts + _small(cur, t_end)
        lines.append(_shell_line(words))
    return "\n".join(lines) + "\n", skipped


def make_clone(dest: Path) -> Path:
    """A fresh copy of the checkout at ``dest`` (the README of the working tree in it), with a
    ``.venv/bin`` whose tools run this checkout's package."""
    inside = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--is-inside-work-tree"],
                            capture_output=True, text=True).returncode == 0
    if inside:
        subprocess.run(["git", "clone", "--quiet", "--local", str(ROOT), str(dest)], check=True)
    else:
        dest.mkdir(parents=True)
    shutil.copy(README, dest / "README.md")
    bin_dir = dest / ".venv" / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    env = f'export PYTHONPATH="{ROOT}${{PYTHONPATH:+:$PYTHONPATH}}"\n'
    tools = {
        "python": f'#!/bin/sh\n{env}exec "{sys.executable}" "$@"\n',
        "pde-powder": (f'#!/bin/sh\n{env}exec "{sys.executable}" -P -c '
                       '"import sys; from pde_powder.cli import main; sys.exit(main())" "$@"\n'),
    }
    for name, body in tools.items():
        (bin_dir / name).write_text(body)
        (bin_dir / name).chmod(0o755)
    (bin_dir / "activate").write_text(f'export PATH="{bin_dir}:$PATH"\n')
    return dest


def fresh_env(home: Path) -> dict:
    """A bare environment: no virtual environment on PATH, the caller's numba cache kept."""
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8",
           "NUMBA_NUM_THREADS": os.environ.get("NUMBA_NUM_THREADS", "1")}
    from pde_powder import physics

    env["PDE_POWDER_CACHE"] = os.environ.get("PDE_POWDER_CACHE") or str(physics.cache_base())
    return env


def run_readme(workdir: Path, small=True, timeout=1800) -> subprocess.CompletedProcess:
    """Run the README's commands in a fresh clone under ``workdir``; the finished process
    (its stdout and stderr hold bash's trace of every command)."""
    cmds = extract(README.read_text(encoding="utf-8"))
    clone = make_clone(workdir / "clone")
    text, skipped = script(cmds, small=small)
    (clone / "readme.sh").write_text(text)
    home = workdir / "home"
    home.mkdir(exist_ok=True)
    # its own process group, so that a timeout ends the command bash is running too
    proc = subprocess.Popen(["bash", "--noprofile", "--norc", "readme.sh"], cwd=clone,
                            env=fresh_env(home), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        err += f"\nreadme_commands: stopped after {timeout} s"
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _children_cpu() -> float:
    """User + system CPU seconds of the finished child processes so far."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def time_commands(out_json: Path, workdir: Path) -> dict:
    """Full-size wall time of each README command that takes minutes or less (the main job
    and the 1 mm lines have their own benchmark records); written to ``out_json``."""
    cmds = extract(README.read_text(encoding="utf-8"))
    clone = make_clone(workdir / "clone")
    home = workdir / "home"
    home.mkdir(exist_ok=True)
    env = fresh_env(home)
    env["PATH"] = f"{clone / '.venv' / 'bin'}:{env['PATH']}"
    rows = []
    for cmd in cmds:
        w = cmd.words
        heavy = ("28,224,51" in cmd.text or "fine.h5" in cmd.text or "pytest" in w
                 or any(x.endswith("pip") for x in w) or w[0] == "."
                 or (w[0].endswith("pde-powder") and w[1:2] == ["run"] and w[2:3] == ["paper-box"]
                     and "--set" not in w))
        if heavy:
            continue
        load, cpu0, t0 = os.getloadavg()[0], _children_cpu(), time.perf_counter()
        proc = subprocess.run(["bash", "-c", cmd.text.split(" #")[0]], cwd=clone, env=env,
                              capture_output=True, text=True)
        rows.append({"line": cmd.line, "command": cmd.text.split(" #")[0].strip(),
                     "wall_s": round(time.perf_counter() - t0, 2),
                     "cpu_s": round(_children_cpu() - cpu0, 2),
                     "load_avg_1min": [round(load, 2), round(os.getloadavg()[0], 2)],
                     "rc": proc.returncode})
        print(f"{rows[-1]['wall_s']:8.2f} s wall {rows[-1]['cpu_s']:8.2f} s CPU  "
              f"rc {proc.returncode}  {rows[-1]['command']}", flush=True)
    sys.path.insert(0, str(ROOT))
    from benchmarks.stepper_comparison import machine_info

    result = {"benchmark": "readme_commands", "machine": machine_info(),
              "numba_threads": env["NUMBA_NUM_THREADS"],
              "load_avg": list(os.getloadavg()),
              "what": "wall and CPU time of each README command run as written in a clone, "
                      "numba kernels already cached, one after the other; the 1-min load "
                      "average before and after each (a load above the 2 cores makes the wall "
                      "time an upper bound)",
              "commands": rows}
    out_json.write_text(json.dumps(result, indent=1) + "\n")
    return result


def main(argv=None) -> int:
    """Command line: list and check the README's commands, run them small, or time them."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true", help="run them at small size")
    parser.add_argument("--time", metavar="OUT.json", help="time them at full size")
    args = parser.parse_args(argv)
    cmds = extract(README.read_text(encoding="utf-8"))
    if args.time:
        with tempfile.TemporaryDirectory() as tmp:
            time_commands(Path(args.time), Path(tmp))
        return 0
    if args.run:
        with tempfile.TemporaryDirectory() as tmp:
            proc = run_readme(Path(tmp))
        print(proc.stdout, proc.stderr[-8000:], sep="\n")
        return proc.returncode
    for c in cmds:
        print(f"README.md:{c.line}: {c.text}")
    found = problems(cmds)
    print("\n".join(found) if found else "no problems found")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
