"""The solver in a child process, so that it never holds the node process's GIL.

A plain `python -m armangle_ik_ros.node.solver_process` child speaking pickles over its stdin/stdout:
unlike multiprocessing's spawn, it does not re-import the parent's __main__ (a demo script without an
`if __name__ == "__main__"` guard would otherwise start a second node). One request at a time.

The child runs SOLVER_NICENESS steps below the node in CPU priority: solving (and, on a fresh install, compiling
the numba kernels: minutes of CPU) must never take the CPU from the bridge's 200 Hz stream and feedback loop,
whose watchdogs fault the arm within 100 ms.
"""
from __future__ import annotations

import logging
import os
import pickle
import subprocess
import sys
import threading
import traceback
from pathlib import Path

from .solver_jobs import JOBS

#: How much lower the solver child's CPU priority is than the node's (os.nice increment; Linux CFS gives a
#: nice-10 process about a tenth of the CPU share of a nice-0 one when both want it).
SOLVER_NICENESS = 10


class SolverProcessError(RuntimeError):
    """The child died or failed; the message carries its traceback."""


class SolverProcess:
    """The parent's handle: call(job, *args) runs solver_jobs.JOBS[job](*args) in the child."""

    def __init__(self) -> None:
        root = str(Path(__file__).resolve().parents[2])   # the folder holding armangle_ik_ros
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self._proc = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.node.solver_process"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        self._lock = threading.Lock()

    def call(self, job: str, *args: object) -> object:
        with self._lock:
            if self._proc.poll() is not None:
                raise SolverProcessError(f"solver process exited with status {self._proc.returncode}")
            try:
                pickle.dump((job, args), self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                self._proc.stdin.flush()
                ok, value = pickle.load(self._proc.stdout)
            except (EOFError, OSError, pickle.UnpicklingError) as exc:
                raise SolverProcessError(f"solver process lost: {type(exc).__name__}: {exc}") from exc
        if not ok:
            raise SolverProcessError(value)
        return value

    @property
    def pid(self) -> int:
        return self._proc.pid

    def alive(self) -> bool:
        return self._proc.poll() is None

    def close(self, timeout_s: float = 2.0) -> None:
        try:
            self._proc.stdin.close()          # EOF: the child's loop ends
        except OSError:
            pass
        try:
            self._proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout_s)
        self._proc.stdout.close()


def main() -> int:
    try:
        os.nice(SOLVER_NICENESS)          # below the node's stream loop (module docstring)
    except OSError:                       # a platform without nice(): keep running, at the node's priority
        pass
    # Path timing's retime warning is in its job's reply, which the node reports: not printed a second time,
    # bare, on the stderr this process shares with the node (any other record still is).
    timing_log = logging.getLogger("armangle_ik_ros.motion.path_timing")
    timing_log.addHandler(logging.NullHandler())
    timing_log.propagate = False
    # Our stdout is the reply channel: keep a private handle to it and send prints to stderr.
    replies = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = sys.stdin.buffer
    while True:
        try:
            job, args = pickle.load(requests)
        except EOFError:
            return 0

        try:
            reply = (True, JOBS[job](*args))
        except Exception:  # noqa: BLE001 - report to the parent, keep serving
            reply = (False, traceback.format_exc())
        pickle.dump(reply, replies, protocol=pickle.HIGHEST_PROTOCOL)
        replies.flush()


if __name__ == "__main__":
    sys.exit(main())
