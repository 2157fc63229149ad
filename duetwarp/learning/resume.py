"""Bookkeeping of a run dir across resumes: the settings a resume takes from its checkpoint, the run dir a
checkpoint belongs to, config.json's resume records, metrics.jsonl truncation and stale checkpoint temp files.

A run dir holds ``config.json`` (the run's full configuration, written once, plus one record per resume under
``"resumes"``), ``metrics.jsonl`` (one row per iteration 1..N of the run's current history), ``tb/``
(TensorBoard, same steps), ``checkpoints/`` (``model_<iteration>.pt``, ``latest.pt``, ``lean.pt``), with
``--video-every`` ``videos/`` (``iter_<iteration>.mp4``, duetwarp.learning.videos) and, while a trainer writes into
it, ``run.lock`` (:class:`RunLock`).

A new run refuses a run dir that holds anything (:func:`check_new_run_dir`) unless it is started with ``--overwrite``,
which deletes the old run's entries first (:func:`clear_run`); ``--resume`` continues a run in its own run dir.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import time
from pathlib import Path
from typing import Any, Iterable

INVOCATION_FIELDS: frozenset[str] = frozenset({
    "resume", "run_dir", "device", "cuda_graphs", "tf32", "log_interval", "tensorboard", "max_minutes",
    "init_from", "init_loco_from", "overwrite", "max_iterations", "video_every", "video_seconds", "video_size"})
"""TrainConfig fields that belong to one invocation (machine, output, console, videos, wall-clock and iteration caps)
and are never taken from the checkpoint; every other setting is, unless given on the command line (the schedule
included: a resume with a larger --stage2-iterations extends the run's schedule)."""

TMP_PATTERN = re.compile(r"^\..+\.tmp(\d+)$")
"""Name of a checkpoint temp file of checkpoint.write_atomic: ``.<name>.tmp<pid>``."""

LOCK_NAME = "run.lock"
"""Lock file of a run dir while a trainer writes into it (:class:`RunLock`)."""

RUN_ENTRIES: tuple[str, ...] = ("config.json", "metrics.jsonl", "checkpoints", "tb", "videos")
"""Entries of a run dir that a run writes (and --overwrite deletes); other files in the folder are left alone."""


class RunDirError(ValueError):
    """A run dir that a run may not use as asked (one-line message naming the folder and what to do)."""


class RunDirBusyError(RunDirError):
    """Another live trainer holds the run dir's lock."""


def check_new_run_dir(run_dir: str | os.PathLike, *, overwrite: bool = False) -> None:
    """RunDirError if a new run would write into run_dir while it holds anything (a left-over run.lock aside),
    unless overwrite; a missing or empty folder is fine. Reads only."""
    folder = Path(run_dir)
    if overwrite or not folder.is_dir():
        return
    entries = sorted(p.name for p in folder.iterdir() if p.name != LOCK_NAME)
    if not entries:
        return
    shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
    latest = folder / "checkpoints" / "latest.pt"
    resume = f"--resume {latest}" if latest.is_file() else "--resume <its checkpoint>"
    raise RunDirError(f"--run-dir {folder} is not empty (it holds {shown}): continue that run with {resume}, or "
                      f"pass --overwrite to delete its {', '.join(RUN_ENTRIES)} and start a new run there "
                      "(or give another --run-dir)")


def clear_run(run_dir: str | os.PathLike) -> list[Path]:
    """--overwrite: delete the run entries (RUN_ENTRIES) and stale temp files of run_dir; returns what was deleted.
    Files that are not a run's (the user's own) stay."""
    folder = Path(run_dir)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for p in sorted(folder.iterdir()):
        if p.name in RUN_ENTRIES or TMP_PATTERN.match(p.name):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def inherit_settings(cfg: Any, ck: dict[str, Any], given: Iterable[str]) -> dict[str, Any]:
    """Set each training setting of cfg that was not given (robot, variant, env count, schedule, PPO, seed, ...)
    to the checkpoint's value; returns {field: value} of the settings that changed.

    Settings are matched by their leaf names (cfg.ppo.lr is ``lr``), so flat configs of older checkpoints and
    nested ones read alike. Fields in INVOCATION_FIELDS and fields the checkpoint does not know (older or newer code)
    are left alone. The checkpoint's top-level robot / variant / num_envs are authoritative over its stored config.
    Given stage-2 reward weights change the run's per term: the checkpoint's entries for the terms not given stay
    (before the given ones), so ``--init-from X --stage2-reward-weights a=0`` keeps X's recipe weights.
    """
    from duetwarp.config import flat_settings, leaf_fields

    stored = flat_settings(dict(ck.get("config") or {}))  # nested sections (ppo, model) or an older flat config
    if stored.pop("orientation_heuristic", False):  # before 2026-12-24 a flag; now the weight entry it stood for
        from duetwarp.tables.rewards import ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT

        weights = list(stored.get("stage2_reward_weights") or [])
        if not any(str(w).startswith("orientation_heuristic=") for w in weights):
            stored["stage2_reward_weights"] = ([f"orientation_heuristic={ORIGINAL_ORIENTATION_HEURISTIC_WEIGHT}"]
                                               + weights)
    for key in ("robot", "variant", "num_envs"):
        if ck.get(key) is not None:
            stored[key] = ck[key]
    given = set(given)
    taken: dict[str, Any] = {}
    if "stage2_reward_weights" in given and stored.get("stage2_reward_weights"):
        # given weights change the run's per term: the run's other entries (its recipe's, say) are kept
        named = {str(e).partition("=")[0] for e in cfg.stage2_reward_weights}
        kept = [e for e in stored["stage2_reward_weights"] if str(e).partition("=")[0] not in named]
        if kept:
            cfg.stage2_reward_weights = kept + list(cfg.stage2_reward_weights)
            taken["stage2_reward_weights"] = cfg.stage2_reward_weights
    for owner, f in leaf_fields(cfg):
        if f.name in INVOCATION_FIELDS or f.name in given or f.name not in stored:
            continue
        if stored[f.name] != getattr(owner, f.name):
            setattr(owner, f.name, stored[f.name])
            taken[f.name] = stored[f.name]
    return taken


def checkpoint_run_dir(path: str | os.PathLike, ck: dict[str, Any]) -> Path | None:
    """The run dir a checkpoint belongs to, or None.

    ``<run>/checkpoints/<file>.pt`` next to ``<run>/config.json`` belongs to ``<run>`` (wherever the run dir was
    moved); otherwise the run dir stored in the checkpoint's config, if that folder exists.
    """
    folder = Path(path).absolute().parent
    if folder.name == "checkpoints" and (folder.parent / "config.json").is_file():
        return folder.parent
    stored = (ck.get("config") or {}).get("run_dir")
    if stored and Path(stored).is_dir():
        return Path(stored)
    return None


def _pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def clean_stale_tmp(folder: str | os.PathLike) -> list[Path]:
    """Delete checkpoint temp files ``.<name>.tmp<pid>`` in folder whose writer process is gone; returns them.

    A kill -9 during checkpoint.write_atomic leaves such a file behind (the checkpoint itself is never partial).
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for p in folder.iterdir():
        m = TMP_PATTERN.match(p.name)
        if m and p.is_file() and (int(m.group(1)) == os.getpid() or not _pid_alive(int(m.group(1)))):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


try:
    import fcntl
except ImportError:  # not POSIX: O_EXCL lock file with a stale-pid check instead
    fcntl = None  # type: ignore[assignment]


def _lock_holder(text: str) -> str:
    """'pid N on HOST' of a lock file's "pid host" line, or 'another process' if it is unreadable."""
    parts = text.split()
    if parts and parts[0].isdigit():
        host = f" on {parts[1]}" if len(parts) > 1 and parts[1] != socket.gethostname() else ""
        return f"pid {parts[0]}{host}"
    return "another process"


class RunLock:
    """Exclusive lock of a run dir while one trainer writes into it: ``run.lock`` holding "pid hostname".

    On POSIX the lock is an flock on that file, which the kernel drops when its process ends (kill -9 included),
    so a left-over file of a killed trainer never blocks a later run; elsewhere the file is created with O_EXCL
    and a file whose pid no longer runs on this host is taken over. :meth:`release` deletes the file.
    """

    def __init__(self, path: Path, fd: int) -> None:
        """Hold the lock of path through the open file descriptor fd (use :meth:`acquire`)."""
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, run_dir: str | os.PathLike) -> "RunLock":
        """Take the lock of an existing run dir; RunDirBusyError (naming the holder's pid) if a live trainer has
        it."""
        path = Path(run_dir) / LOCK_NAME
        while True:
            if fcntl is None:
                return cls._acquire_excl(path)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # held by a live process
                holder = _lock_holder(os.read(fd, 256).decode(errors="replace"))
                os.close(fd)
                raise RunDirBusyError(_busy_message(run_dir, holder)) from None
            try:  # the holder may have released (and deleted) the file between our open and flock: retry
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
            return cls(path, fd)

    @classmethod
    def _acquire_excl(cls, path: Path) -> "RunLock":
        """The lock without fcntl: create path exclusively, taking over the file of a process that is gone."""
        for _ in range(2):
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                text = path.read_text(errors="replace") if path.is_file() else ""
                parts = text.split()
                stale = (len(parts) >= 2 and parts[0].isdigit() and parts[1] == socket.gethostname()
                         and not _pid_alive(int(parts[0])))
                if not stale:
                    raise RunDirBusyError(_busy_message(path.parent, _lock_holder(text))) from None
                path.unlink(missing_ok=True)
                continue
            os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
            return cls(path, fd)
        raise RunDirBusyError(_busy_message(path.parent, "another process"))

    def release(self) -> None:
        """Delete the lock file and drop the lock (again: nothing)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            try:
                if os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    self.path.unlink()
            except FileNotFoundError:
                pass
        finally:
            os.close(fd)  # drops the flock

    @staticmethod
    def check(run_dir: str | os.PathLike) -> None:
        """RunDirBusyError if a live trainer holds run_dir's lock now (reads only; a stale file passes)."""
        path = Path(run_dir) / LOCK_NAME
        if not path.is_file():
            return
        if fcntl is None:
            text = path.read_text(errors="replace")
            parts = text.split()
            if not (len(parts) >= 2 and parts[0].isdigit() and parts[1] == socket.gethostname()
                    and not _pid_alive(int(parts[0]))):
                raise RunDirBusyError(_busy_message(run_dir, _lock_holder(text)))
            return
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            return
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                raise RunDirBusyError(_busy_message(run_dir, _lock_holder(os.read(fd, 256).decode(
                    errors="replace")))) from None
        finally:
            os.close(fd)


def _busy_message(run_dir: str | os.PathLike, holder: str) -> str:
    """One line: the run dir is in use by holder."""
    return (f"--run-dir {run_dir} is in use by another trainer ({holder}, lock file {Path(run_dir) / LOCK_NAME}): "
            "wait for it to end or stop it, or give another --run-dir")


MODEL_PATTERN = re.compile(r"^model_(\d+)\.pt$")
"""Name of a periodic checkpoint: ``model_<iteration>.pt``."""


def prune_checkpoints(folder: str | os.PathLike, keep: int, iteration: int) -> list[Path]:
    """Delete all but the newest `keep` model_<i>.pt in folder with i <= iteration (0 = keep all); returns them.

    latest.pt, lean.pt and any other file stay; so do model files past `iteration`, left by a run resumed from
    an earlier checkpoint (overwritten when training reaches them again)."""
    folder = Path(folder)
    if keep <= 0 or not folder.is_dir():
        return []
    models = sorted((int(m.group(1)), p) for p in folder.iterdir()
                    if (m := MODEL_PATTERN.match(p.name)) and p.is_file() and int(m.group(1)) <= iteration)
    removed = [p for _, p in models[:-keep]]
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


def _write_text_atomic(path: Path, text: str) -> None:
    """Write text to path through a temp file in the same folder and os.replace."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def truncate_metrics(path: str | os.PathLike, iteration: int) -> int:
    """Keep only the rows of metrics.jsonl with iteration <= iteration (and drop unreadable partial lines);
    returns the number of rows removed (0 if the file does not exist)."""
    path = Path(path)
    if not path.is_file():
        return 0
    keep, removed = [], 0
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            it = json.loads(line).get("iteration")
        except (json.JSONDecodeError, AttributeError):  # partial line of a killed writer
            removed += 1
            continue
        if isinstance(it, (int, float)) and it <= iteration:
            keep.append(line)
        else:
            removed += 1
    if removed:
        _write_text_atomic(path, "".join(ln + "\n" for ln in keep))
    return removed


def resume_record(resumed: dict[str, Any], train: dict[str, Any], device: str, world_size: int) -> dict[str, Any]:
    """One entry of config.json's "resumes": the checkpoint (absolute path), its iteration and stage, the time,
    device and world size, and the full train config this resume runs with.

    resumed: {"path", "iteration", "stage"} of the loaded checkpoint.
    """
    return {"checkpoint": str(Path(resumed["path"]).absolute()), "iteration": int(resumed["iteration"]),
            "stage": int(resumed["stage"]), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "device": device,
            "world_size": world_size, "train": train}


def write_run_config(run_dir: str | os.PathLike, payload: dict[str, Any], resume: dict[str, Any] | None = None
                     ) -> Path:
    """Write run_dir/config.json: payload for a new run; on a resume keep an existing config.json as it is and
    append the resume record to its "resumes" list (a run dir without one gets payload + that record)."""
    path = Path(run_dir) / "config.json"
    data: Any = None
    if resume is not None and path.is_file():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError:
            data = None
    if not isinstance(data, dict):
        data = dict(payload)
    if resume is not None:
        data.setdefault("resumes", []).append(resume)
    _write_text_atomic(path, json.dumps(data, indent=1))
    return path


__all__ = ["INVOCATION_FIELDS", "jsonable", "LOCK_NAME", "RUN_ENTRIES", "RunDirError", "RunDirBusyError", "RunLock",
           "check_new_run_dir", "clear_run", "inherit_settings", "checkpoint_run_dir", "clean_stale_tmp",
           "prune_checkpoints", "truncate_metrics", "resume_record", "write_run_config"]


def jsonable(x: Any) -> Any:
    """Tuples to lists recursively, for config.json."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    return x
