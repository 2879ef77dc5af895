"""The README keeps exactly two set-up commands at its top, and CI runs the test one verbatim; every
python snippet of the README and docs/ runs as written; committed outputs name no local folders."""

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


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def _python_snippets() -> list[tuple[str, str]]:
    """``(where, code)`` of every python snippet of the README and docs/."""
    found = []
    for page in DOCS:
        snippets = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
        found += [(f"{page.relative_to(ROOT)} python snippet {i + 1}", code) for i, code in enumerate(snippets)]
    return found


def test_every_python_snippet_runs_as_written(tmp_path, monkeypatch):
    """Each snippet is self-contained: it runs on its own, in a fresh namespace, from an empty folder."""
    snippets = _python_snippets()
    assert sum(where.startswith("README.md") for where, _ in snippets) >= 5 and len(snippets) >= 8
    monkeypatch.chdir(tmp_path)
    for i, (where, code) in enumerate(snippets):
        try:
            exec(compile(code, where, "exec"), {"__name__": f"snippet_{i}"})
        except Exception as err:  # name the snippet that failed
            raise AssertionError(f"{where} failed:\n{code}") from err


LOCAL_PATH = re.compile(r"(?<![\w.~-])/(?:work|home|root|tmp|Users|mnt|scratch)/[\w.-]+")


def test_committed_outputs_name_no_local_folders():
    """results/, docs/ and the README are read on other machines: a run folder or dataset they name
    is relative to the repository (``runs/...``, ``data/...``), never this machine's absolute path."""
    found = []
    for root in (ROOT / "results", ROOT / "docs", ROOT / "README.md", ROOT / "experiments"):
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for path in files:
            if path.suffix in {".png", ".gif", ".pt", ".safetensors"}:
                continue
            for match in LOCAL_PATH.finditer(path.read_text(errors="replace")):
                found.append(f"{path.relative_to(ROOT)}: {match.group()}")
    assert not found, "absolute local paths (write them relative to the repository):\n" + "\n".join(found[:20])
