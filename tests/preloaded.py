"""``subprocess.run`` for Python commands, forked from a process that has already imported torch,
tensordict, torchrl, Hydra, matplotlib and this package.

A recipe test runs ``python recipes/train.py ...`` as a user does: a process of its own, its exit
status, its stdout and stderr. A fresh interpreter spends about 7 s of CPU importing torch,
tensordict (which imports torch._dynamo) and torchrl before the recipe's first line, and the suite
starts about a hundred of them. :func:`run` keeps one "zygote" per pytest process that has done
those imports once and forks it for each command: the child takes the command's arguments,
environment, working directory and thread count, runs the script, module or ``-c`` code as
``__main__`` and exits through the interpreter's normal shutdown, its status and output returned
as a :class:`subprocess.CompletedProcess`. Commands that are not ``[sys.executable, ...]`` (a
wheel's own venv, ``--version`` checks) go to :func:`subprocess.run` unchanged.

What a fork cannot give: environment variables that a preloaded module reads when it is imported
(``MUJOCO_GL`` is set to ``egl`` in the zygote, as every test sets it; ``OMP_NUM_THREADS`` is
applied through ``torch.set_num_threads``). ``TORCHRL_COMPAS_NO_ZYGOTE=1`` runs every command
in a fresh interpreter instead.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

_PRELOAD = [
    "torch",
    "tensordict",
    "torchrl",
    "hydra",
    "omegaconf",
    "torchrl_compas",
    "torchrl_compas.cli.train",
]
"""What the zygote imports; then it imports the figures module and, through it, matplotlib's pyplot
with the Agg backend."""

# The zygote: imports, then serves one JSON request a line on stdin, answering one JSON line on
# stdout. Forked children leave through leave(): non-daemon threads, atexit handlers (logging's
# flush among them), sys.exit's status and message as in any interpreter, without the teardown.
_ZYGOTE = r"""
import atexit, importlib, json, os, runpy, signal, sys, threading, time, traceback

for name in sys.argv[1:]:
    importlib.import_module(name)
import torch
from torchrl_compas.report import figures

figures._plt()  # matplotlib with the Agg backend and pyplot: what every run that writes figures imports

DEFAULT_THREADS = torch.get_num_threads()  # before OMP_NUM_THREADS is applied: a fresh interpreter's
requests, replies = sys.stdin, sys.stdout


def child(req):
    os.setsid()  # its own process group: a timeout kills it and whatever it started
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    for fd, path in ((0, os.devnull), (1, req["stdout"]), (2, req["stderr"])):
        os.dup2(os.open(path, os.O_RDONLY if fd == 0 else os.O_WRONLY), fd)
    sys.stdin = open(0, closefd=False)
    sys.stdout = open(1, "w", closefd=False)
    sys.stderr = open(2, "w", closefd=False)
    threads = req["env"].get("OMP_NUM_THREADS", "")
    torch.set_num_threads(int(threads) if threads.isdigit() and int(threads) > 0 else DEFAULT_THREADS)
    argv = req["argv"]
    leave(run_command(argv, req["cwd"]))


# Exit as an interpreter's shutdown does what a command can observe (sys.exit's status and
# message, non-daemon threads joined, atexit handlers run, streams flushed), then os._exit:
# tearing down the preloaded modules took 2 s a command, a third of the recipe tests' time.
def leave(code):
    try:
        if code is None:
            code = 0
        elif not isinstance(code, int):  # sys.exit("message"): printed first, as the interpreter does
            print(code, file=sys.stderr)
            code = 1
        for thread in threading.enumerate():
            if thread is not threading.main_thread() and not thread.daemon:
                thread.join()
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
    except BaseException:
        traceback.print_exc()
        code = 1
    os._exit(code)


def run_command(argv, cwd):
    try:
        if argv[0] == "-c":
            sys.argv = ["-c", *argv[2:]]
            sys.path[0] = ""
            exec(compile(argv[1], "<string>", "exec"), {"__name__": "__main__"})
        elif argv[0] == "-m":
            sys.argv = [argv[1], *argv[2:]]
            sys.path[0] = cwd
            runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
        else:
            sys.argv = list(argv)
            sys.path[0] = os.path.dirname(os.path.abspath(argv[0]))
            runpy.run_path(argv[0], run_name="__main__")
    except SystemExit as e:
        return e.code
    except BaseException:
        traceback.print_exc()
        return 1
    return 0


def serve():
    for line in requests:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:
            return child(req)
        deadline = time.monotonic() + req["timeout"] if req["timeout"] else None
        status = None
        while status is None:
            done, code = os.waitpid(pid, os.WNOHANG)
            if done:
                status = os.waitstatus_to_exitcode(code)
            elif deadline is not None and time.monotonic() > deadline:
                os.killpg(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                status = "timeout"
            else:
                time.sleep(0.01)
        replies.write(json.dumps({"returncode": status}) + "\n")
        replies.flush()
    os._exit(0)


sys.exit(serve())
"""

_zygote: subprocess.Popen | None = None


def _server() -> subprocess.Popen:
    global _zygote
    if _zygote is None or _zygote.poll() is not None:
        # without OMP_NUM_THREADS, so that torch's default thread count is a fresh interpreter's
        env = {**{k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}, "MUJOCO_GL": "egl"}
        cmd = [sys.executable, "-c", _ZYGOTE, *_PRELOAD]
        _zygote = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    return _zygote


def run(
    cmd: list[str],
    *,
    capture_output: bool = False,
    text: bool = False,
    env: dict[str, str] | None = None,
    cwd: str | Path | None = None,
    timeout: float | None = None,
    preexec_fn: Callable[[], None] | None = None,
) -> subprocess.CompletedProcess:
    """:func:`subprocess.run` of ``cmd`` (``[sys.executable, script | -m module | -c code, *args]``)
    in a fork of the preloaded zygote; other commands, those with a ``preexec_fn`` and every
    command under ``TORCHRL_COMPAS_NO_ZYGOTE=1``, through :func:`subprocess.run` itself. Raises
    :class:`subprocess.TimeoutExpired` past ``timeout`` seconds (the child's whole process group
    is killed first)."""
    cmd = [str(c) for c in cmd]
    fresh = os.environ.get("TORCHRL_COMPAS_NO_ZYGOTE") == "1" or preexec_fn is not None
    if fresh or cmd[:1] != [sys.executable] or len(cmd) < 2:
        kwargs = {"capture_output": capture_output, "text": text, "env": env, "cwd": cwd, "timeout": timeout}
        return subprocess.run(cmd, preexec_fn=preexec_fn, **kwargs)
    with tempfile.TemporaryDirectory(prefix="zygote-") as tmp:
        out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
        out.touch()
        err.touch()
        request = {
            "argv": cmd[1:],
            "env": dict(os.environ if env is None else env),
            "cwd": str(Path(cwd) if cwd is not None else Path.cwd()),
            "stdout": str(out) if capture_output else os.devnull,
            "stderr": str(err) if capture_output else os.devnull,
            "timeout": timeout,
        }
        server = _server()
        t0 = time.monotonic()
        server.stdin.write(json.dumps(request) + "\n")
        server.stdin.flush()
        reply = server.stdout.readline()
        if not reply:
            raise RuntimeError(f"the preloaded zygote died while running {cmd!r} (exit status {server.poll()})")
        returncode = json.loads(reply)["returncode"]
        stdout, stderr = (out.read_bytes(), err.read_bytes()) if capture_output else (None, None)
        if text and capture_output:
            stdout, stderr = stdout.decode(errors="replace"), stderr.decode(errors="replace")
        if returncode == "timeout":
            raise subprocess.TimeoutExpired(cmd, time.monotonic() - t0, output=stdout, stderr=stderr)
        return subprocess.CompletedProcess(cmd, returncode, stdout, stderr)
