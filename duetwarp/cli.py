"""One command-line style for every duetwarp command.

``train.py``, ``evaluate.py``, ``play.py`` and ``python -m duetwarp.deployment.export | sim2sim | plots`` all parse with
argparse through :class:`Parser`:

* flags are ``--kebab-case``; booleans come in pairs ``--flag`` / ``--no-flag``; lists take one or more values
  (``--seed 0 1 2``); train.py's and evaluate.py's flags are built from their dataclasses
  (:func:`parse_dataclass`), the field docstrings becoming the help;
* an output folder or file is always ``--out`` (evaluate.py also accepts ``--output``; play.py keeps
  ``--record`` / ``--png`` for its two files);
* ``--verbose`` shows Warp's start-up banner and its per-module ``load on device`` timing lines, hidden by
  default (:func:`configure_output`);
* bad input is answered with one ``error: ...`` line on stderr and exit code 2 before any long work, output
  paths included (:func:`check_output_dir`, :func:`check_output_file`);
* a command writing into an output folder (evaluate.py in every mode, ``duetwarp.deployment.export``; train.py's
  run dir) refuses a non-empty one unless ``--overwrite`` is given, so no earlier result is replaced silently.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import sys
import tempfile
import textwrap
import types
import typing
from pathlib import Path
from typing import Any, Callable, Literal, Sequence, Union

EXIT_BAD_INPUT = 2
"""Exit code of every command for bad input (argparse's own code)."""


class CliError(ValueError):
    """Bad command-line input, reported as one ``error: <message>`` line with exit code 2."""


class Parser(argparse.ArgumentParser):
    """argparse parser whose errors are one ``error: ...`` line (no usage dump) with exit code 2."""

    def error(self, message: str) -> typing.NoReturn:
        """Print ``error: <message> (see <prog> --help)`` to stderr and exit with code 2."""
        self.exit(EXIT_BAD_INPUT, f"error: {message} (see {self.prog} --help)\n")


def add_verbose(parser: argparse.ArgumentParser) -> None:
    """Add ``--verbose`` (Warp's banner and kernel-module load lines; quiet without it)."""
    parser.add_argument("--verbose", action="store_true",
                        help="show Warp's start-up banner and its 'Module ... load on device' lines "
                             "(hidden by default)")


def configure_output(verbose: bool) -> None:
    """Set Warp's log level: INFO (banner + module load timings) with verbose, else WARNING (quiet).

    Call it before the first Warp kernel launch / ``wp.init()`` so the start-up banner is covered too.
    """
    import warp as wp

    wp.config.log_level = wp.LOG_INFO if verbose else wp.LOG_WARNING


def print_error(message: Any) -> int:
    """Print one ``error: ...`` line (newlines folded) to stderr and return the bad-input exit code 2."""
    text = " ".join(str(message).split())
    print(f"error: {text}", file=sys.stderr)
    return EXIT_BAD_INPUT


# ---------------------------------------------------------------------------------------------- output paths
def _nearest_existing(path: Path) -> Path:
    """The path itself or its closest ancestor that exists."""
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_writable(folder: Path, flag: str, target: Path) -> None:
    """Raise CliError unless a file can be created in folder (tried with a temp file, removed at once)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise CliError(f"{flag} {target}: cannot write in {folder} ({exc.strerror or type(exc).__name__})") from None


def check_output_dir(path: str | os.PathLike, flag: str, overwrite: bool | None = None) -> Path:
    """Check that path is (or can become) a writable folder, without creating anything; CliError if not.

    An existing file at path, a file among its ancestors, or a folder without write permission is refused.
    overwrite False (a command with an ``--overwrite`` flag that was not given) also refuses a folder that exists
    and is not empty, so an earlier run's outputs are never replaced silently; None skips that check.
    """
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise CliError(f"{flag} {target} is an existing file; it must be a folder (give a new or existing folder)")
    if overwrite is False and target.is_dir() and not folder_is_empty(target):
        raise CliError(f"{flag} {target} is not empty (an earlier run's output?); give a new or empty folder, or "
                       "--overwrite to replace its files")
    base = _nearest_existing(target.absolute())
    if not base.is_dir():
        raise CliError(f"{flag} {target}: {base} is a file, so the folder cannot be created")
    _probe_writable(base, flag, target)
    return target


def folder_is_empty(folder: str | os.PathLike) -> bool:
    """Whether an existing folder holds no entry at all (hidden ones included); an unreadable folder counts as not
    empty."""
    try:
        with os.scandir(folder) as it:
            return next(it, None) is None
    except OSError:
        return False


def check_output_file(path: str | os.PathLike, flag: str, suffixes: Sequence[str] = ()) -> Path:
    """Check that a file can be written at path (parent folder creatable and writable); CliError if not.

    An existing folder at path is refused; an existing file is fine (it is replaced). suffixes, if given, are
    the accepted file name endings (case-insensitive).
    """
    target = Path(path)
    if target.is_dir():
        raise CliError(f"{flag} {target} is a folder; give a file name")
    if suffixes and not target.name.lower().endswith(tuple(s.lower() for s in suffixes)):
        raise CliError(f"{flag} {target}: the file name must end in {' or '.join(suffixes)}")
    base = _nearest_existing(target.absolute().parent)
    if not base.is_dir():
        raise CliError(f"{flag} {target}: {base} is a file, so the folder cannot be created")
    _probe_writable(base, flag, target)
    return target


# ---------------------------------------------------------------------------------------------- dataclasses
def field_docs(cls: type) -> dict[str, str]:
    """{field name: docstring below the field} of a dataclass and its dataclass bases (whitespace folded)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(inspect.cleandoc(nxt.value.value).split())
    return docs


def _field_default(f: dataclasses.Field) -> Any:
    """Default of a dataclass field (calling its default_factory), or dataclasses.MISSING."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def _unwrap_optional(tp: Any) -> Any:
    """X for Optional[X] / X | None, else tp."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        rest = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return tp


def flag_name(field: str) -> str:
    """Command-line flag of a dataclass field: ``num_envs`` -> ``--num-envs``."""
    return "--" + field.replace("_", "-")


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type, *, aliases: dict[str, Sequence[str]] | None = None,
                       defaults: dict[str, Any] | None = None, required: Sequence[str] = (),
                       help_notes: dict[str, str] | None = None) -> dict[str, Any]:
    """Add one flag per field of dataclass cls (defaults left out of the namespace); returns {field: default}.

    A field whose type is a dataclass (a nested section, e.g. TrainConfig.ppo) adds the flags of its own fields
    under their own names (``--lr``, not ``--ppo-lr``); the returned dict is flat, keyed by those names.
    Supported field types: bool (``--x`` / ``--no-x``), int, float, str, Literal[...] (choices), list[int|float|str]
    (one or more values), each possibly Optional. defaults overrides field defaults, required names fields that
    must be given, help_notes appends text to a field's help. A field with ``metadata={"cli": False}`` gets no flag
    (and keeps its default).
    """
    aliases, defaults, help_notes = aliases or {}, defaults or {}, help_notes or {}
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.metadata.get("cli") is False:  # set by the command itself (e.g. TrainConfig.preset_version), no flag
            continue
        tp = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):  # a nested section: its fields become flags of their own names
            out.update(add_dataclass_args(parser, tp, aliases=aliases, defaults=defaults, required=required,
                                          help_notes=help_notes))
            continue
        default = defaults.get(f.name, _field_default(f))
        out[f.name] = default
        names = [flag_name(f.name), *aliases.get(f.name, ())]
        text = docs.get(f.name, "")
        if f.name in help_notes:
            text = f"{text} {help_notes[f.name]}".strip()
        is_required = f.name in required or default is dataclasses.MISSING
        if is_required:
            text += " (required)"
        elif tp is not bool and default is not None:
            shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else default
            text += f" (default: {shown})"
        kw: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS, "help": text.replace("%", "%%")}
        if tp is bool:
            parser.add_argument(*names, action=argparse.BooleanOptionalAction,
                                **{**kw, "help": kw["help"] + f" (default: {'on' if default else 'off'})"})
            continue
        origin = typing.get_origin(tp)
        if origin is Literal:
            choices = typing.get_args(tp)
            kw.update(choices=choices, type=type(choices[0]), metavar="{" + ",".join(map(str, choices)) + "}")
        elif origin in (list, tuple, Sequence):
            elem = typing.get_args(tp)[0]
            kw.update(nargs="+", type=elem, metavar=elem.__name__.upper())
        elif tp in (int, float, str):
            kw.update(type=tp, metavar={int: "N", float: "X", str: f.name.upper()}[tp])
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: unsupported CLI type {tp!r}")
        if is_required:
            kw["required"] = True
        parser.add_argument(*names, **kw)
    return out


def parse_dataclass(cls: type, argv: Sequence[str] | None, *, prog: str, description: str | None = None,
                    aliases: dict[str, Sequence[str]] | None = None, defaults: dict[str, Any] | None = None,
                    required: Sequence[str] = (), help_notes: dict[str, str] | None = None,
                    extra: Callable[[argparse.ArgumentParser], None] | None = None
                    ) -> tuple[Any, set[str], argparse.Namespace]:
    """Parse argv into cls (see add_dataclass_args); returns (instance, fields given on the command line, namespace).

    extra(parser) may add flags that are not fields (e.g. :func:`add_verbose`); they stay in the namespace.
    Every command gets ``--verbose``. Parse errors exit with one ``error:`` line and code 2.
    """
    parser = Parser(prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    base = add_dataclass_args(parser, cls, aliases=aliases, defaults=defaults, required=required,
                              help_notes=help_notes)
    add_verbose(parser)
    if extra is not None:
        extra(parser)
    ns = parser.parse_args(list(argv) if argv is not None else None)
    given = {k for k in vars(ns) if k in base}
    values = {**base, **{k: v for k, v in vars(ns).items() if k in base}}
    return build_dataclass(cls, values), given, ns


def build_dataclass(cls: type, values: dict[str, Any]) -> Any:
    """Instance of dataclass cls from flat {field name: value}, nested sections built from their fields' names."""
    hints = typing.get_type_hints(cls)
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        tp = _unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            kw[f.name] = build_dataclass(tp, values)
        elif f.name in values:
            kw[f.name] = values[f.name]
    return cls(**kw)


__all__ = ["CliError", "Parser", "EXIT_BAD_INPUT", "add_verbose", "configure_output", "print_error",
           "check_output_dir", "check_output_file", "folder_is_empty", "field_docs", "flag_name", "add_dataclass_args",
           "build_dataclass", "parse_dataclass"]
