"""The README keeps exactly two set-up commands at its top, and CI runs the test one verbatim."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    head = text.split("## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", head, flags=re.S)
    return [line for b in blocks for line in b.splitlines() if line and not line.startswith("#")]


def test_two_commands_at_the_top():
    cmds = _commands()
    assert len(cmds) == 2, cmds
    assert "pip install" in cmds[0] and "recipes/" in cmds[0]
    assert "pip install" in cmds[1] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert _commands()[1] in ci


def _python_snippets() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_every_python_snippet_runs_as_written(tmp_path, monkeypatch):
    """Each snippet is self-contained: it runs on its own, in a fresh namespace, from an empty folder."""
    snippets = _python_snippets()
    assert len(snippets) >= 6
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(snippets):
        try:
            exec(compile(code, f"README.md python snippet {i + 1}", "exec"), {"__name__": f"readme_{i}"})
        except Exception as err:  # name the snippet that failed
            raise AssertionError(f"README python snippet {i + 1} failed:\n{code}") from err
