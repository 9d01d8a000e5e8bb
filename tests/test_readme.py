"""The README's library snippet runs, its links stay inside the repository, and .ci/run uses
README's test command."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _python_blocks(text: str) -> list[str]:
    blocks, inside, current = [], False, []
    for line in text.splitlines():
        if line.strip() == "```python":
            inside, current = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append("\n".join(current))
        elif inside:
            current.append(line)
    return blocks


def test_readme_library_snippet_runs() -> None:
    snippet = _python_blocks((ROOT / "README.md").read_text())[0]  # the library snippet
    result = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert "v_max" in result.stdout


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    assert "test-command" in ci
    readme = (ROOT / "README.md").read_text()
    assert readme.count("<!-- test-command -->") == 1
    assert readme.count("<!-- main-command -->") == 1


def test_readme_links_point_to_files_in_the_repository() -> None:
    links = re.findall(r"\]\(([^)\s]+)\)", (ROOT / "README.md").read_text())
    local = [link for link in links if "://" not in link and not link.startswith("#")]
    assert "docs/architecture.md" in local
    for link in local:
        target = (ROOT / link.partition("#")[0]).resolve()
        assert target.is_relative_to(ROOT), f"{link} points outside the repository"
        assert target.exists(), f"{link} does not exist"
