"""The README is what a user needs (issue 49): short, its two set-up commands the ones CI runs, every file it links
present."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
MAX_README_BYTES = 20_000
"""A user's page, not a research log: analysis goes to docs/RESULTS.md, flags to docs/CLI.md."""


def test_readme_is_short_and_sends_the_analysis_to_docs() -> None:
    """Under MAX_README_BYTES, with a "Where to look next" section naming docs/RESULTS.md and docs/CLI.md."""
    assert len(README.encode()) <= MAX_README_BYTES, f"README.md is {len(README.encode())} bytes"
    nxt = README.split("## Where to look next", 1)
    assert len(nxt) == 2 and "docs/RESULTS.md" in nxt[1] and "docs/CLI.md" in nxt[1]


def test_the_set_up_commands_are_the_ones_ci_runs() -> None:
    """The main job and the tests command: same torch pin and extras as .ci/run, and the README's test command."""
    ci = (REPO / ".ci" / "run").read_text()
    pin = re.search(r'"torch==([\d.]+)"', ci).group(1)
    blocks = re.findall(r"```bash\n(python3 -m venv .venv[^\n]*)\n```", README)
    assert len(blocks) == 2, blocks
    main_job, tests = blocks
    for cmd in blocks:
        assert f'"torch=={pin}"' in cmd
    assert "train.py --preset shipped_roboduet" in main_job
    assert '-e ".[test,export]"' in tests and "-m pytest -q tests" in tests and '".[test,export]"' in ci
    assert "-m pytest -q tests" in ci


def test_every_linked_file_exists() -> None:
    """Markdown links and images to repository files resolve (anchors and web links aside)."""
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    missing = [p for p in links if not p.startswith(("http://", "https://")) and not (REPO / p).exists()]
    assert links and not missing, missing
