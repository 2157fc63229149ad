"""The one home of duetwarp's on-disk checkpoint format: write, read and tell apart its three kinds.

Kinds (the ``kind`` entry; ``checkpoint_kind`` reads older files' ad-hoc keys too):

- ``full``: everything to continue a run exactly (``train.py --resume``): policies with optimizers and normalizers,
  schedule position, host RNG states and the env state (``runs/.../checkpoints/latest.pt``, ``model_*.pt``);
- ``lean``: the same without the env state, a few MB (``lean.pt``; ``--init-from`` continues it in a fresh env);
- ``weights``: each policy's model state dict and the run's settings, nothing to train on (``ship.py``; the shipped
  ``checkpoints/*.pt``).

Every kind carries ``format`` (CHECKPOINT_FORMAT), ``robot``, ``variant``, ``config`` (the TrainConfig as a dict, its
``model`` included) and, from format 2 on, ``env_config``: the EnvConfig the run trained with
(``env_config_from_checkpoint`` rebuilds it; evaluation, export, play and sim2sim start from it). Files without one
(format 1, before 2026-12-24) get today's defaults plus their recipe, with a one-line warning.

Reading never runs code: files are read with ``torch.load(weights_only=True)``, which only rebuilds tensors and plain
data (dict, list, tuple, str, int, float, bool, None). Format 2 stores numpy arrays (env state, numpy's RNG key) as
tagged tensors, so it needs nothing else; format 1 files hold numpy arrays, and are read through one documented
legacy path, still ``weights_only=True``, that allows numpy's array and dtype reconstructors and nothing more. A file
that asks for anything else (a pickle carrying a payload) is refused with one line, without running it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

CHECKPOINT_FORMAT = 2
"""On-disk format written now: 2 = tagged numpy arrays, ``kind`` and ``env_config`` entries (2026-12-24);
1 = numpy arrays pickled as such, kind told by ``lean`` / ``policy_only`` (read through the legacy path)."""
READ_FORMATS = (1, 2)
"""Formats load_checkpoint reads."""
KINDS = ("full", "lean", "weights")
"""The three checkpoint kinds (module docstring)."""
CONTENT_HASH_KEY = "content_sha256"
"""Key of a checkpoint's content hash (content_hash), checked by load_checkpoint."""
ENV_CONFIG_KEY = "env_config"
"""Key of the EnvConfig a checkpoint's run trained with, as a dict (env_config_to_dict)."""
NDARRAY_TAG = "__ndarray__"
"""A dict {NDARRAY_TAG: tensor} on disk stands for a numpy array of the tensor's dtype and shape (format 2)."""


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupt, unsafe, or belongs to another robot/variant/size (one-line message)."""


# ----------------------------------------------------------------------------------------------
# encoding: numpy arrays <-> tagged tensors
# ----------------------------------------------------------------------------------------------
def encode_arrays(tree: Any) -> Any:
    """A copy of a nested dict / list / tuple with every numpy array (and numpy scalar, as a 0-d array) replaced by
    {NDARRAY_TAG: tensor} of the same dtype, shape and bytes, so torch.load(weights_only=True) reads it back."""
    if isinstance(tree, dict):
        return {k: encode_arrays(v) for k, v in tree.items()}
    if isinstance(tree, tuple):
        return tuple(encode_arrays(v) for v in tree)
    if isinstance(tree, list):
        return [encode_arrays(v) for v in tree]
    if isinstance(tree, (np.ndarray, np.generic)):
        # no copy where the array is already C-contiguous (the env state is a fresh host copy): the tensor shares its
        # memory; a scalar becomes a 0-d array (ascontiguousarray would make it 1-d)
        arr = np.ascontiguousarray(tree) if isinstance(tree, np.ndarray) and tree.ndim else np.array(tree)
        if arr.dtype == object:
            raise CheckpointError("a checkpoint cannot store numpy object arrays (only numeric and bool arrays)")
        return {NDARRAY_TAG: torch.from_numpy(arr)}
    return tree


def decode_arrays(tree: Any) -> Any:
    """Inverse of encode_arrays: every {NDARRAY_TAG: tensor} back to a numpy array (same dtype, shape, bytes)."""
    if isinstance(tree, dict):
        if len(tree) == 1 and NDARRAY_TAG in tree and isinstance(tree[NDARRAY_TAG], torch.Tensor):
            return tree[NDARRAY_TAG].numpy()  # shares the loaded tensor's memory (nothing else holds it)
        return {k: decode_arrays(v) for k, v in tree.items()}
    if isinstance(tree, tuple):
        return tuple(decode_arrays(v) for v in tree)
    if isinstance(tree, list):
        return [decode_arrays(v) for v in tree]
    return tree


# ----------------------------------------------------------------------------------------------
# hashes
# ----------------------------------------------------------------------------------------------
def content_hash(payload: Any) -> str:
    """SHA-256 over a checkpoint payload's tensors and arrays in a fixed order: each one's key path, dtype, shape and
    bytes (dict keys sorted). A block of a tensor's bytes damaged on disk, which torch.load does not notice, changes
    it; plain metadata (settings, counters) is left out, so a file whose metadata a driver edits still loads."""
    h = hashlib.sha256()

    def walk(x: Any, where: str) -> None:
        if isinstance(x, dict):
            for k in sorted(x, key=str):
                if k != CONTENT_HASH_KEY:
                    walk(x[k], f"{where}/{k}")
        elif isinstance(x, (list, tuple)):
            for i, v in enumerate(x):
                walk(v, f"{where}[{i}]")
        elif isinstance(x, torch.Tensor):
            t = x.detach().cpu().contiguous()
            h.update(f"{where}:{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        elif isinstance(x, np.ndarray) and x.dtype != object:
            a = np.ascontiguousarray(x)
            h.update(f"{where}:{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())

    walk(payload, "")
    return h.hexdigest()


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file (checkpoint identity in evaluation reports)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ----------------------------------------------------------------------------------------------
# kinds
# ----------------------------------------------------------------------------------------------
def checkpoint_kind(ck: dict[str, Any]) -> str:
    """"full", "lean" or "weights" of a loaded checkpoint (format 1 files: from their ``policy_only`` / ``lean``
    keys)."""
    kind = ck.get("kind")
    if kind is not None:
        return str(kind)
    if ck.get("policy_only"):
        return "weights"
    return "lean" if ck.get("lean") else "full"


def encode_checkpoint(payload: dict[str, Any], kind: str, *, with_hash: bool = True) -> dict[str, Any]:
    """The on-disk form of a payload: format and kind set (with format 1's ``lean`` / ``policy_only`` flags, which
    older readers test), numpy arrays tagged, and (with_hash) its content hash. Write it with write_atomic."""
    if kind not in KINDS:
        raise ValueError(f"unknown checkpoint kind {kind!r} (one of {', '.join(KINDS)})")
    if kind == "full" and "env_state" not in payload:
        raise ValueError("a full checkpoint needs its env_state")
    if ENV_CONFIG_KEY not in payload:
        raise ValueError(f"a checkpoint payload needs its {ENV_CONFIG_KEY} (env_config_to_dict of the run's EnvConfig)")
    out = {k: v for k, v in payload.items() if k not in ("lean", "policy_only", CONTENT_HASH_KEY)}
    out.update(format=CHECKPOINT_FORMAT, kind=kind)
    if kind != "full":
        out["lean"] = True
    if kind == "weights":
        out["policy_only"] = True
    out = encode_arrays(out)
    if with_hash:
        out[CONTENT_HASH_KEY] = content_hash(out)
    return out


def write_atomic(path: str | os.PathLike, encoded: dict[str, Any]) -> Path:
    """torch.save an encoded checkpoint to a temp file in the same folder, fsync, then os.replace (never a partial
    file, never a half-overwritten one)."""
    if encoded.get("format") != CHECKPOINT_FORMAT or encoded.get("kind") not in KINDS:
        raise ValueError("write_atomic takes encode_checkpoint's output")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        torch.save(encoded, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any], kind: str, *, with_hash: bool = True) -> Path:
    """encode_checkpoint then write_atomic: one checkpoint file of the given kind."""
    return write_atomic(path, encode_checkpoint(payload, kind, with_hash=with_hash))


# ----------------------------------------------------------------------------------------------
# reading
# ----------------------------------------------------------------------------------------------
def _legacy_numpy_globals() -> list[Any]:
    """What a format-1 file may ask the unpickler for: numpy's array reconstructor, ndarray, dtype and the numeric
    dtype classes (numpy >= 1.25 pickles ``np.dtypes.Float32DType`` and the like), and numpy's scalar constructor.
    All of them rebuild arrays of numbers; none runs arbitrary code."""
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray  # type: ignore[no-redef]
    allowed: list[Any] = [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype]
    dtypes = getattr(np, "dtypes", None)
    if dtypes is not None:
        for name in ("BoolDType", "Int8DType", "Int16DType", "Int32DType", "Int64DType", "UInt8DType", "UInt16DType",
                     "UInt32DType", "UInt64DType", "Float16DType", "Float32DType", "Float64DType"):
            if hasattr(dtypes, name):
                allowed.append(getattr(dtypes, name))
    return allowed


_REFUSED = "GLOBAL "
"""In torch.load's message when weights_only=True met a global other than tensors and plain data (its name
follows); a file that is no pickle at all fails without it."""


def _torch_load(path: Path) -> Any:
    """torch.load with weights_only=True; a format-1 file's numpy arrays through the legacy allowlist."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - a non-plain global (legacy numpy, or unsafe), or corrupt
        if _REFUSED not in str(exc):
            raise
    with torch.serialization.safe_globals(_legacy_numpy_globals()):
        return torch.load(path, map_location="cpu", weights_only=True)


def _refusal(path: Path, exc: Exception) -> CheckpointError:
    """One line for a file torch.load(weights_only=True) would not read."""
    text = str(exc)
    if _REFUSED in text:
        found = re.search(r"GLOBAL ([\w.]+)", text)
        what = found.group(1) if found else "a Python object"
        return CheckpointError(f"checkpoint {path} was refused: it asks to rebuild {what}, which is not a tensor or "
                               "plain data, and unpickling it could run code (duetwarp never does); it was not "
                               "written by duetwarp")
    return CheckpointError(f"checkpoint {path} is corrupt or not a duetwarp checkpoint ({type(exc).__name__})")


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint on the CPU without running code (module docstring), check its format and content hash,
    and return it with numpy arrays restored and ``kind`` set. Missing, corrupt, unsafe, damaged or newer files
    raise CheckpointError with one line."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        raw = _torch_load(path)
    except Exception as exc:  # noqa: BLE001 - truncated, not a torch file, or refused
        raise _refusal(path, exc) from None
    if not isinstance(raw, dict) or "policies" not in raw or not isinstance(raw.get("format"), int):
        raise CheckpointError(f"checkpoint {path} is not a duetwarp checkpoint (format {CHECKPOINT_FORMAT})")
    if raw["format"] not in READ_FORMATS:
        newer = raw["format"] > CHECKPOINT_FORMAT
        raise CheckpointError(f"checkpoint {path} has format {raw['format']}" + (
            f", newer than this duetwarp reads (up to {CHECKPOINT_FORMAT}): update duetwarp" if newer else
            " (not a duetwarp checkpoint format)"))
    stored = raw.get(CONTENT_HASH_KEY)
    if stored is not None and content_hash(raw) != stored:
        raise CheckpointError(f"checkpoint {path} is damaged: its contents do not match the hash stored when it was "
                              "written (a disk or copy error); use another checkpoint of the run")
    ck = decode_arrays(raw)
    kind = checkpoint_kind(ck)
    if kind not in KINDS:
        raise CheckpointError(f"checkpoint {path} has unknown kind {kind!r} (one of {', '.join(KINDS)})")
    if kind == "full" and "env_state" not in ck:
        raise CheckpointError(f"checkpoint {path} is marked full but has no env state")
    ck["kind"] = kind
    return ck


def require_kind(ck: dict[str, Any], path: str | os.PathLike, kinds: tuple[str, ...], use: str) -> None:
    """CheckpointError (one line) unless a loaded checkpoint is of one of kinds; use says what it was wanted for."""
    kind = checkpoint_kind(ck)
    if kind in kinds:
        return
    hint = {"weights": "it is a shipped policy (weights only, no optimizer state): continue training from its run's "
                       "lean.pt (checkpoints/training/lean.pt)",
            "lean": "it is lean (no env state): continue it with --init-from, or --resume the full latest.pt beside it"}
    raise CheckpointError(f"checkpoint {path} cannot be used for {use}: " + hint.get(kind, f"it is {kind}"))


# ----------------------------------------------------------------------------------------------
# the env config a checkpoint carries
# ----------------------------------------------------------------------------------------------
def env_config_to_dict(env_cfg: Any) -> dict[str, Any]:
    """An EnvConfig as plain data (nested dicts, tuples, numbers, strings) for a checkpoint or a JSON sidecar."""
    return dataclasses.asdict(env_cfg)


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    """A frozen config dataclass from plain data: nested dataclass fields recursively, lists back to tuples where
    the field's default is a tuple, missing fields at their defaults; an unknown field raises CheckpointError."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise CheckpointError(f"{where}: unknown {cls.__name__} setting(s) {', '.join(unknown)} (written by a newer "
                              "duetwarp?); update duetwarp, or pass --env-defaults to use this version's defaults")
    defaults = cls()
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(defaults, name)
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            kwargs[name] = _from_dict(type(default), value, where)
        elif isinstance(default, tuple) and isinstance(value, (list, tuple)):
            kwargs[name] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def env_config_source(ck: dict[str, Any] | None, env_defaults: bool) -> str:
    """Where an evaluation's or export's env config came from, for its report: "checkpoint" (the config it trained
    with), "defaults" (--env-defaults, or no checkpoint: a model-based baseline) or "defaults (checkpoint has
    none)" (a format-1 file)."""
    if ck is None or env_defaults:
        return "defaults"
    return "checkpoint" if ck.get(ENV_CONFIG_KEY) is not None else "defaults (checkpoint has none)"


_warned: set[str] = set()


def env_config_from_checkpoint(ck: dict[str, Any], *, source: str | os.PathLike = "checkpoint",
                               env_defaults: bool = False, quiet: bool = False) -> Any:
    """The EnvConfig a loaded checkpoint's run trained with (its ``env_config`` entry). A file without one (format 1)
    or env_defaults=True (``--env-defaults``): this version's EnvConfig defaults with the run's recipe applied, the
    former with a one-line warning per file (defaults may have changed since it was trained)."""
    from duetwarp.simulation.env_config import EnvConfig

    data = ck.get(ENV_CONFIG_KEY)
    if data is not None and not env_defaults:
        return _from_dict(EnvConfig, data, f"checkpoint {source}")
    if data is None and not env_defaults and not quiet and str(source) not in _warned:
        _warned.add(str(source))
        print(f"warning: checkpoint {source} carries no env config (written before 2026-12-24): using today's "
              "EnvConfig defaults and its recipe, which may differ from what it trained with", file=sys.stderr)
    from duetwarp.recipes import apply_env_overrides, env_overrides

    config = ck.get("config") or {}
    try:
        overrides = env_overrides(str(config.get("recipe", "paper")), tuple(config.get("recipe_without", ()) or ()))
    except Exception as exc:  # noqa: BLE001 - an unknown recipe name in an old file
        raise CheckpointError(f"checkpoint {source}: its recipe cannot be rebuilt ({exc})") from None
    return apply_env_overrides(EnvConfig(), overrides)


__all__ = ["CHECKPOINT_FORMAT", "CONTENT_HASH_KEY", "ENV_CONFIG_KEY", "KINDS", "NDARRAY_TAG", "READ_FORMATS",
           "CheckpointError", "checkpoint_kind", "content_hash", "decode_arrays", "encode_arrays", "encode_checkpoint",
           "env_config_from_checkpoint", "env_config_source", "env_config_to_dict", "file_sha256", "load_checkpoint",
           "require_kind", "save_checkpoint", "write_atomic"]
