"""Named, versioned presets of train.py settings: ``duetwarp/presets/<name>.json``.

    python train.py --preset shipped_roboduet            # the shipped policy's settings
    python train.py --preset ablation_unified --seed 1    # a flag given here wins over the preset
    python train.py --config my_settings.json             # a JSON file of the same form
    python -m duetwarp.presets [NAME]                      # list the presets, or show one's settings

A preset file is one JSON object: ``"preset_version"`` (an integer, raised whenever its settings change),
``"doc"`` (one line) and train.py settings by their TrainConfig leaf names (``num_envs``, ``lr``,
``arm_fk_orientation``: the flag names in snake_case, nested sections flat, as ``duetwarp.config.leaf_fields`` and
``flat_settings`` name them), each with a JSON value of the field's type. A preset names only what it means to set;
everything else keeps the code's default. The files ship with the package (pyproject.toml package-data).

Precedence (docs/CONVENTIONS.md, "Presets"): the code's defaults < the preset < the command line, and then the
recipe (``recipe``, ``recipe_without``, from the preset or the command line) fills in its switches' settings
wherever neither the preset nor the command line named the setting: the preset's settings count as given, like
flags (:func:`duetwarp.recipes.apply_recipe`), so a preset can turn a recipe switch's model flag or reward weight
off. A run stores the preset's name and version in its config (TrainConfig.preset, preset_version).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import typing
from pathlib import Path
from typing import Any, Union

PRESET_DIR = Path(__file__).resolve().parent
"""Folder of the shipped preset files."""

META_KEYS: tuple[str, ...] = ("preset_version", "doc")
"""Keys of a preset file that are not settings."""

NOT_IN_PRESETS: frozenset[str] = frozenset({"preset", "preset_version", "resume", "init_from"})
"""TrainConfig fields a preset file may not set: its own name and version (from the file), and the continuation
flags (a preset starts a new run; --resume / --init-from keep their checkpoint's settings)."""


class PresetError(ValueError):
    """An unknown preset, unreadable file, unknown setting or bad value (one-line message naming it)."""


@dataclasses.dataclass(frozen=True)
class Preset:
    """A loaded preset or --config file."""

    name: str | None
    """Preset name (the file's stem); None for a --config file."""
    version: int | None
    """Its preset_version (None for a --config file without one)."""
    doc: str
    """Its one-line description ('' if none)."""
    settings: dict[str, Any]
    """{TrainConfig leaf name: value}, values checked against the field types (ints widened to float)."""
    source: str
    """Where it came from, for messages: 'preset NAME' or '--config PATH'."""


def preset_names() -> list[str]:
    """Names of the shipped presets, sorted."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def preset_path(name: str) -> Path:
    """File of a shipped preset; PresetError listing the choices for an unknown name."""
    path = PRESET_DIR / f"{name}.json"
    if not name or "/" in name or os.sep in name or not path.is_file():
        names = preset_names()
        near = difflib.get_close_matches(name, names, n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise PresetError(f"unknown preset {name!r}{hint}; choose one of: {', '.join(names)} (or give a JSON file "
                          "with --config FILE)")
    return path


def load_preset(name: str) -> Preset:
    """A shipped preset by name (PresetError for an unknown name or a bad file; shipped files need a
    preset_version and a doc)."""
    preset = _load(preset_path(name), f"preset {name}", name)
    if preset.version is None or not preset.doc:
        raise PresetError(f"{preset.source}: a shipped preset needs a \"preset_version\" and a \"doc\"")
    return preset


def load_config_file(path: str | os.PathLike) -> Preset:
    """Settings of a --config JSON file of the presets' form (preset_version and doc optional)."""
    p = Path(path)
    if not p.is_file():
        raise PresetError(f"--config {p}: no such file" if not p.exists() else f"--config {p}: not a file")
    return _load(p, f"--config {p}", None)


def _load(path: Path, source: str, name: str | None) -> Preset:
    """Read and check a preset-form JSON file."""
    try:
        raw = json.loads(path.read_text())
    except OSError as exc:
        raise PresetError(f"{source}: cannot read it ({exc.strerror or type(exc).__name__})") from None
    except ValueError as exc:
        raise PresetError(f"{source}: not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise PresetError(f"{source}: expected a JSON object of settings, got {type(raw).__name__}")
    version = raw.get("preset_version")
    if version is not None and (type(version) is not int or version < 1):
        raise PresetError(f"{source}: preset_version must be an integer >= 1 (got {json.dumps(version)})")
    doc = raw.get("doc", "")
    if not isinstance(doc, str):
        raise PresetError(f"{source}: doc must be a string (got {json.dumps(doc)})")
    settings = check_settings({k: v for k, v in raw.items() if k not in META_KEYS}, source)
    return Preset(name, version, doc, settings, source)


def _leaf_types() -> dict[str, Any]:
    """{TrainConfig leaf name: its type hint}."""
    from duetwarp.config import TrainConfig, leaf_fields

    out: dict[str, Any] = {}
    for owner, f in leaf_fields(TrainConfig()):
        out[f.name] = typing.get_type_hints(type(owner))[f.name]
    return out


def _split_optional(tp: Any) -> tuple[Any, bool]:
    """(X, True) for Optional[X] / X | None, else (tp, False)."""
    import types

    if typing.get_origin(tp) in (Union, types.UnionType) and type(None) in typing.get_args(tp):
        rest = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(rest) == 1:
            return rest[0], True
    return tp, False


def _scalar(tp: Any, value: Any) -> tuple[bool, Any]:
    """(ok, value converted) of a JSON value for a bool / int / float / str field."""
    if tp is bool:
        return type(value) is bool, value
    if tp is int:
        return type(value) is int, value
    if tp is float:
        return type(value) in (int, float), float(value) if type(value) in (int, float) else value
    if tp is str:
        return isinstance(value, str), value
    return False, value


_TYPE_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
_LIST_WORDS = {int: "a list of integers", float: "a list of numbers", str: "a list of strings",
               bool: "a list of true / false"}


def check_settings(settings: dict[str, Any], source: str) -> dict[str, Any]:
    """The settings with values checked against the TrainConfig field types (ints widened for float fields);
    PresetError naming the first unknown or forbidden key or badly typed value."""
    types_ = _leaf_types()
    out: dict[str, Any] = {}
    for key, value in settings.items():
        if key in NOT_IN_PRESETS:
            why = ("a preset starts a new run; --resume / --init-from continue one with its checkpoint's settings"
                   if key in ("resume", "init_from") else "its name is the file's and its version is preset_version")
            raise PresetError(f"{source}: {key!r} is not a setting a preset can hold ({why})")
        if key not in types_:
            near = difflib.get_close_matches(key, [k for k in types_ if k not in NOT_IN_PRESETS], n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise PresetError(f"{source}: unknown setting {key!r}{hint}; settings are train.py's flags in "
                              "snake_case (num_envs, lr, arm_fk_orientation, ...)")
        tp, optional = _split_optional(types_[key])
        if value is None and optional:
            out[key] = None
            continue
        origin = typing.get_origin(tp)
        if origin in (list, tuple):
            elem = typing.get_args(tp)[0]
            ok = isinstance(value, list)
            conv = []
            for v in value if ok else ():
                good, v = _scalar(elem, v)
                ok = ok and good
                conv.append(v)
            want = _LIST_WORDS.get(elem, f"a list of {elem}")
            value = conv
        else:
            ok, value = _scalar(tp, value)
            want = _TYPE_WORDS.get(tp, str(tp))
        if not ok:
            shown = json.dumps(settings[key])
            raise PresetError(f"{source}: {key} must be {want}{' or null' if optional else ''} (got {shown})")
        out[key] = value
    return out


def apply_preset(cfg: Any, preset: Preset, given: set[str] | frozenset[str] = frozenset()) -> set[str]:
    """Set each of the preset's settings on a TrainConfig (in place) unless the command line gave it (``given``);
    record its name and version (TrainConfig.preset, preset_version). Returns the names it set, which the caller
    adds to the given set so that the recipe (apply_recipe) keeps them, as it keeps command-line flags."""
    from duetwarp.config import leaf_fields

    owners = {f.name: owner for owner, f in leaf_fields(cfg)}
    applied: set[str] = set()
    for key, value in preset.settings.items():
        if key in given:
            continue
        setattr(owners[key], key, list(value) if isinstance(value, list) else value)
        applied.add(key)
    cfg.preset, cfg.preset_version = preset.name, preset.version
    return applied


def resolve_preset(name: str, **overrides: Any) -> Any:
    """The TrainConfig a new run with ``--preset NAME`` (and flags ``overrides``, by leaf name) trains with: the
    defaults, the preset, the overrides, then its recipe's switches where neither named the setting."""
    from duetwarp.config import TrainConfig
    from duetwarp.recipes import apply_recipe

    cfg = TrainConfig.from_settings(**overrides)
    applied = apply_preset(cfg, load_preset(name), set(overrides))
    apply_recipe(cfg, applied | set(overrides))
    return cfg


__all__ = ["META_KEYS", "NOT_IN_PRESETS", "PRESET_DIR", "Preset", "PresetError", "apply_preset", "check_settings",
           "load_config_file", "load_preset", "preset_names", "preset_path", "resolve_preset"]
