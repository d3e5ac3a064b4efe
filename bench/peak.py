"""Run a command's Python entry point in a fresh process and report its own peak memory.

VmHWM belongs to the new process image; ru_maxrss from os.wait4 is inherited from
the (large) parent across exec and overstates it.
"""

from __future__ import annotations

import compileall
import functools
import importlib.util
import re
import subprocess
import sys
import time
from pathlib import Path

WRAPPER = """
import os, re, runpy, sys

real_exit = os._exit


def _exit(code):  # fabricate's CLI skips the interpreter's teardown: come back here
    raise SystemExit(code)


os._exit = _exit
code = 0
try:
    if sys.argv[1] == "-m":
        sys.argv = sys.argv[2:]
        runpy.run_module(sys.argv[0], run_name="__main__")
    else:
        sys.argv = sys.argv[1:]
        runpy.run_path(sys.argv[0], run_name="__main__")
except SystemExit as exc:
    code = exc.code or 0
print("PEAK_KB", re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read()).group(1))
sys.stdout.flush()
sys.stderr.flush()
real_exit(code if isinstance(code, int) else 1)  # every method without the teardown
"""


def run(args: list[str], timeout: float | None = None, env: dict[str, str] | None = None,
        cwd: Path | None = None):
    """Run ``python -m MODULE ...`` (args start with "-m") or ``python SCRIPT ...``, in
    ``env`` (default: this process's) and ``cwd``.

    Returns (CompletedProcess or None on timeout, wall seconds, peak MB or None).
    """
    _bytecode()
    t0 = time.perf_counter()
    r = run_group([sys.executable, "-c", WRAPPER, *args], timeout, env, cwd)
    if r is None:
        return None, time.perf_counter() - t0, None
    wall = time.perf_counter() - t0
    m = re.search(r"PEAK_KB (\d+)", r.stdout)
    return r, wall, (int(m.group(1)) / 1024.0 if m else None)


@functools.lru_cache(maxsize=1)
def _bytecode() -> None:
    """fabricate's modules compiled once, before anything is timed: a ``pip install .``
    holds their bytecode, but an editable tree where PYTHONDONTWRITEBYTECODE is set
    (this project's machine) compiled every module at every start (0.07 s)."""
    found = importlib.util.find_spec("fabricate")
    if found is not None and found.origin:
        compileall.compile_dir(str(Path(found.origin).parent), quiet=1)


def run_group(cmd: list[str], timeout: float | None, env: dict[str, str] | None = None,
              cwd: Path | None = None):
    """subprocess.run in a new process group, the whole group killed on timeout.

    subprocess.run's timeout kills only the direct child: a program it started
    (openscad under GNU time, worker children) would go on using the CPU and slow
    every later measurement. Returns the CompletedProcess, or None on timeout.
    """
    import os
    import signal

    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, env=env, cwd=cwd)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        return None
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)
