"""Running the repository's commands in process: the root scripts (train.py, evaluate.py) as modules and
``main(argv)`` with its exit code and ``error:`` lines (argparse's SystemExit included)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Callable, Sequence

REPO = Path(__file__).resolve().parents[1]


def script(name: str, folder: Path = REPO):
    """Import <folder>/<name>.py (train.py, evaluate.py, benchmarks/..., lab/...) as a module."""
    spec = importlib.util.spec_from_file_location(f"_{name}_script", folder / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses and inspect.getsource look the module up
    spec.loader.exec_module(mod)
    return mod


def error_lines(text: str) -> list[str]:
    """Lines of text that start with 'error:'."""
    return [ln for ln in text.splitlines() if ln.startswith("error:")]


def run_main(main: Callable[..., int], argv: Sequence[str], capsys) -> tuple[int, list[str], str]:
    """(exit code, error lines of stderr, stderr) of main(argv) run in this process."""
    capsys.readouterr()
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse errors
        rc = exc.code if isinstance(exc.code, int) else 1
    err = capsys.readouterr().err
    return rc, error_lines(err), err
