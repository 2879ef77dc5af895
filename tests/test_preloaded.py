"""tests/preloaded.py, the forked stand-in for ``subprocess.run`` of Python commands: what a command
sees (argv, environment, working directory, threads, ``__main__``) and what comes back (status,
stdout, stderr, timeouts) are those of a fresh interpreter."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests import preloaded

_PROBE = """
import json, os, sys, torch
print(json.dumps({"argv": sys.argv, "cwd": os.getcwd(), "env": os.environ.get("PROBE"),
                  "threads": torch.get_num_threads(), "path0": sys.path[0], "main": __name__}))
print("to stderr", file=sys.stderr)
sys.exit(int(sys.argv[1]) if len(sys.argv) > 1 else 0)
"""


def _both(cmd, **kwargs):
    kwargs = {"capture_output": True, "text": True, "timeout": 120, **kwargs}
    return preloaded.run(cmd, **kwargs), subprocess.run(cmd, **kwargs)


def test_a_script_sees_what_a_fresh_interpreter_sees(tmp_path):
    script = tmp_path / "probe.py"
    script.write_text(_PROBE)
    env = {"PATH": "/usr/bin:/bin", "PROBE": "yes", "OMP_NUM_THREADS": "1"}
    forked, fresh = _both([sys.executable, str(script), "3", "x"], env=env, cwd=tmp_path)
    assert (forked.returncode, forked.stdout, forked.stderr) == (fresh.returncode, fresh.stdout, fresh.stderr)
    assert forked.returncode == 3 and '"threads": 1' in forked.stdout and '"main": "__main__"' in forked.stdout
    assert forked.stderr == "to stderr\n" and str(tmp_path) in forked.stdout


def test_code_and_modules_and_errors(tmp_path):
    forked, fresh = _both([sys.executable, "-c", _PROBE, "0"], env={"PROBE": "c"}, cwd=tmp_path)
    assert forked.stdout == fresh.stdout and forked.returncode == fresh.returncode == 0
    forked, fresh = _both([sys.executable, "-m", "json.tool", "--help"])
    assert forked.stdout == fresh.stdout and forked.returncode == 0
    # an uncaught exception: status 1 and its traceback on stderr; sys.exit("message") prints it
    forked, fresh = _both([sys.executable, "-c", "raise ValueError('bad value 7')"])
    assert forked.returncode == fresh.returncode == 1 and "ValueError: bad value 7" in forked.stderr
    forked, fresh = _both([sys.executable, "-c", "import sys; sys.exit('refused: name the fix')"])
    assert forked.returncode == fresh.returncode == 1 and forked.stderr == fresh.stderr == "refused: name the fix\n"


_SHUTDOWN = """
import atexit, logging, sys, threading, time
logging.basicConfig(stream=sys.stderr, format="%(message)s")
atexit.register(lambda: print("atexit ran", flush=True))
threading.Thread(target=lambda: (time.sleep(0.3), print("thread joined"))).start()
print("buffered, no flush", end="")
logging.getLogger().warning("logged")
sys.exit(sys.argv[1] if sys.argv[1] != "int" else 4)
"""


@pytest.mark.parametrize("how", ["message", "int"])
def test_the_exit_joins_threads_runs_atexit_and_flushes_as_an_interpreter_does(how):
    forked, fresh = _both([sys.executable, "-c", _SHUTDOWN, how])
    assert (forked.returncode, forked.stdout, forked.stderr) == (fresh.returncode, fresh.stdout, fresh.stderr)
    assert forked.stdout == "buffered, no flushthread joined\natexit ran\n"
    assert forked.returncode == (1 if how == "message" else 4) and forked.stderr.startswith("logged\n")


def test_a_timeout_kills_the_command_and_what_it_started():
    with pytest.raises(subprocess.TimeoutExpired):
        preloaded.run([sys.executable, "-c", "import time; time.sleep(60)"], capture_output=True, timeout=1)
    # the zygote still serves after a timeout
    again = preloaded.run([sys.executable, "-c", "print(2 + 2)"], capture_output=True, text=True, timeout=60)
    assert again.stdout == "4\n"
