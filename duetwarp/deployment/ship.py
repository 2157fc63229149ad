"""Shipping a trained policy: a weights-only checkpoint and the metadata JSON that says what it is.

    python -m duetwarp.deployment.ship --checkpoint checkpoints/training/lean.pt \\
        --eval benchmarks/results/training_go1_arx5_2026-12-16/chunk05/eval/eval.json \\
        --chunks benchmarks/results/training_go1_arx5_2026-12-16 --out checkpoints/go1_arx5_roboduet.pt

writes ``go1_arx5_roboduet.pt`` (the policies' weights and normalizers, the run's settings and layout, the
schedule position; no optimizer or RNG state, so it cannot be trained on: continue from the run's lean.pt) and
``go1_arx5_roboduet.json`` beside it: robot, variant, the settings preset the run started from (``preset``,
``preset_version``, when its config has one: ``train.py --preset NAME`` retrains those settings), the training
recipe (``recipe``, ``recipe_without``: ``--recipe``, ``--recipe-without``, when its config has one), schedule,
iterations, env-steps, training minutes per device, git commit, the evaluation summary and the SHA-256 of the .pt
it describes. Both files are written
atomically; evaluate.py uses the shipped policy when no --checkpoint is given and names it from the JSON.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

from duetwarp.evaluation.report import write_json
from duetwarp.checkpoint import (CheckpointError, env_config_from_checkpoint, env_config_to_dict, file_sha256,
                                 load_checkpoint, save_checkpoint)

SHIP_FORMAT = 1
"""Version of the metadata JSON layout."""
SUMMARY_METRICS: tuple[str, ...] = ("D", "zeta", "survival", "workspace", "vx", "vy", "wz", "success", "solvability",
                                     "self_collision")
"""Evaluation metrics copied into the metadata per mode (m, rad, %, m^3, m/s, m/s, rad/s, then three %)."""
KEPT_KEYS: tuple[str, ...] = ("robot", "variant", "num_envs", "world_size", "iteration", "stage", "config",
                              "env_config", "meta", "env_steps", "train_seconds")
"""Checkpoint entries a shipped policy keeps besides the model weights."""


class ShipError(ValueError):
    """Bad input to shipping or a metadata JSON that does not describe its checkpoint (one-line message)."""


def metadata_path(policy_path: str | os.PathLike) -> Path:
    """The metadata JSON beside a shipped policy: same name, .json."""
    return Path(policy_path).with_suffix(".json")


def policy_only(ck: dict[str, Any], source: str | os.PathLike = "checkpoint") -> dict[str, Any]:
    """Weights-only payload of a train.py checkpoint (full or lean): each policy's model state dict (normalizers
    included), the run's settings, env config, layout and schedule position; optimizers, lr, RNG and env state
    dropped. A checkpoint without an env config (format 1) gets the one env_config_from_checkpoint rebuilds (with
    its warning). Write it with checkpoint.save_checkpoint(path, payload, "weights")."""
    missing = [k for k in ("robot", "variant", "iteration", "policies") if k not in ck]
    if missing:
        raise ShipError(f"checkpoint lacks {', '.join(missing)}")
    pol = ck["policies"]
    if "model" in pol:  # unified: one learner
        policies: dict[str, Any] = {"model": pol["model"]}
    else:
        policies = {name: {"model": p["model"]} if isinstance(p, dict) else p for name, p in pol.items()}
    out = {k: ck[k] for k in KEPT_KEYS if k in ck}
    if "env_config" not in out:
        out["env_config"] = env_config_to_dict(env_config_from_checkpoint(ck, source=source))
    out["policies"] = policies
    return out


def earlier_chunk_dirs(chunks_root: str | os.PathLike) -> list[tuple[str, Path]]:
    """("label/name", folder) of each chunk of the earlier runs a run continues, in training order, as its
    landing.json names them ("earlier": [{"label": ..., "folder": relative to the run's folder, "chunks": [names]},
    ...]; lab/device/land_chunk.sh, lab/device/training_progress.py); [] without a landing.json. ShipError for a
    malformed entry."""
    root = Path(chunks_root)
    landing = root / "landing.json"
    if not landing.is_file():
        return []
    try:
        earlier = json.loads(landing.read_text()).get("earlier", [])
    except (ValueError, AttributeError):
        raise ShipError(f"{landing} is not a landing.json object") from None
    out = []
    for part in earlier:
        if not (isinstance(part, dict) and {"label", "folder", "chunks"} <= set(part)):
            raise ShipError(f"{landing}: each \"earlier\" entry needs label, folder and chunks, got {part!r}")
        folder = (root / part["folder"]).resolve()
        out += [(f"{part['label']}/{name}", folder / name) for name in part["chunks"]]
    return out


def chunk_progress_files(chunks_root: str | os.PathLike) -> list[Path]:
    """A run's chunkNN/progress.json files in training order: first the chunks of the earlier runs it continues
    (earlier_chunk_dirs), then its own chunk*/ folders."""
    root = Path(chunks_root)
    files = [d / "progress.json" for _, d in earlier_chunk_dirs(root)]
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise ShipError(f"{root / 'landing.json'} names a chunk without progress.json: {missing[0]}")
    return files + sorted(root.glob("chunk*/progress.json"))


def chunk_increments(chunks_root: str | os.PathLike, *,
                     up_to_iteration: int | None = None) -> list[tuple[dict[str, Any], float]]:
    """(progress.json dict, its training seconds) per chunk of a run (chunk_progress_files: the earlier runs it
    continues first), a chunk's seconds being its cumulative train_seconds' increase over the previous chunk's.
    up_to_iteration: leave out the chunks past that iteration (those that name one), for a checkpoint of an earlier
    chunk than the run's last. ShipError without chunks or where train_seconds falls (not one run).

    The layout is the one lab/device/train_chunk.sh writes and lab/device/land_chunk.sh lands (lab/device/README.md);
    the reader stays here because the installed library never imports the lab."""
    root = Path(chunks_root)
    files = chunk_progress_files(root)
    if not files:
        raise ShipError(f"{root}: no chunk*/progress.json files")
    out: list[tuple[dict[str, Any], float]] = []
    prev = 0.0
    for f in files:
        p = json.loads(f.read_text())
        if up_to_iteration is not None and int(p.get("iteration", up_to_iteration)) > up_to_iteration:
            break
        sec = float(p["train_seconds"])
        if sec < prev:
            raise ShipError(f"{f}: train_seconds {sec} is below the previous chunk's {prev} (not one run)")
        out.append((p, sec - prev))
        prev = sec
    return out


def training_minutes_by_device(chunks_root: str | os.PathLike, *,
                               up_to_iteration: int | None = None) -> dict[str, float]:
    """Training wall minutes per GPU name over a run's chunks (chunk_increments), summed by each chunk's device."""
    out: dict[str, float] = {}
    for p, sec in chunk_increments(chunks_root, up_to_iteration=up_to_iteration):
        out[p["device"]] = out.get(p["device"], 0.0) + sec / 60.0
    return {k: round(v, 2) for k, v in out.items()}


def gpu_minutes(chunks_root: str | os.PathLike, *, up_to_iteration: int | None = None) -> float | None:
    """GPU-minutes of a run's chunks: each chunk's training minutes times the share of the GPU it had (progress.json
    gpu_share: 1 / the arms an A/B call ran side by side), summed; None when a chunk does not record its share."""
    parts = chunk_increments(chunks_root, up_to_iteration=up_to_iteration)
    if any("gpu_share" not in p for p, _ in parts):
        return None
    return round(sum(float(p["gpu_share"]) * sec / 60.0 for p, sec in parts), 2)


def eval_summary(eval_json: str | os.PathLike) -> dict[str, Any]:
    """Per-mode mean of SUMMARY_METRICS, the sample count, device and checkpoint hash of an evaluate.py eval.json
    (its first robot)."""
    p = Path(eval_json)
    try:
        d = json.loads(p.read_text())
        res = next(iter(d["results"].values()))
        modes = {m: {k: float(v[k][0]) for k in SUMMARY_METRICS if v.get(k) is not None}
                 for m, v in res["modes"].items()}
        return {"file": str(p), "robot": res["robot"], "iteration": res.get("iteration"), "samples": res["samples"],
                "seeds": res.get("seeds"), "device": res.get("device"), "checkpoint_sha256": d.get("checkpoint_sha256"),
                "modes": modes}
    except (OSError, ValueError, KeyError, StopIteration, TypeError, IndexError) as exc:
        raise ShipError(f"{p} is not an evaluate.py eval.json ({type(exc).__name__})") from None


def git_commit(repo: str | os.PathLike) -> str | None:
    """HEAD commit of the repository holding repo (with '-dirty' if tracked files differ), None outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def ship(checkpoint: str | os.PathLike, out: str | os.PathLike, *, eval_json: str | os.PathLike | None = None,
         chunks: str | os.PathLike | None = None, note: str = "",
         loco_prior: str | os.PathLike | None = None) -> dict[str, Any]:
    """Write the weights-only policy to out and its metadata JSON beside it; returns the metadata.

    The evaluation must be of this very checkpoint (its checkpoint_sha256, or the same iteration when it
    evaluated the run's lean.pt under another path). loco_prior: the checkpoint the run's loco policy started from
    (train.py --init-loco-from), whose training the run's own counters leave out; the metadata's "loco_prior" gives
    its iteration, env-steps and training minutes."""
    src = Path(checkpoint)
    ck = load_checkpoint(src)
    prior = None
    if loco_prior is not None:
        pk = load_checkpoint(loco_prior)
        prior = {"file": str(loco_prior), "sha256": file_sha256(loco_prior), "iteration": int(pk["iteration"]),
                 "env_steps": int(pk.get("env_steps", 0)),
                 "training_minutes": round(float(pk.get("train_seconds", 0.0)) / 60.0, 2)}
    summary = eval_summary(eval_json) if eval_json else None
    if summary is not None and summary["checkpoint_sha256"] != file_sha256(src) \
            and summary["iteration"] != ck["iteration"]:
        raise ShipError(f"{eval_json} evaluated iteration {summary['iteration']}, the checkpoint is at "
                        f"{ck['iteration']}")
    minutes = training_minutes_by_device(chunks, up_to_iteration=int(ck["iteration"])) if chunks else None
    gpu_min = gpu_minutes(chunks, up_to_iteration=int(ck["iteration"])) if chunks else None
    if minutes is not None and abs(sum(minutes.values()) - ck.get("train_seconds", 0.0) / 60.0) > 0.05:
        raise ShipError(f"{chunks}: chunk minutes sum to {sum(minutes.values()):.2f}, the checkpoint has "
                        f"{ck.get('train_seconds', 0.0) / 60.0:.2f}")
    out = Path(out)
    save_checkpoint(out, policy_only(ck, src), "weights")
    cfg = ck.get("config") or {}
    sched = {k: cfg.get(k) for k in ("stage1_iterations", "stage2_iterations", "blend_iterations", "steps_per_env",
                                     "cuda_graphs", "tf32")}
    total = int(sched["stage1_iterations"] or 0) + int(sched["stage2_iterations"] or 0)
    meta = {
        "format": SHIP_FORMAT,
        "policy_file": out.name,
        "policy_sha256": file_sha256(out),
        "robot": ck["robot"],
        "variant": ck["variant"],
        **({"preset": cfg["preset"], "preset_version": cfg.get("preset_version")} if cfg.get("preset") else {}),
        # the training recipe (--recipe, and the switches --recipe-without left out); checkpoints from before
        # recipes existed (the iteration-20200 policy: the paper's text) have none, and the key is left out
        **({"recipe": cfg["recipe"], "recipe_without": list(cfg.get("recipe_without") or [])}
           if cfg.get("recipe") else {}),
        "num_envs": ck.get("num_envs"),
        "schedule": {**sched, "total_iterations": total},
        "iteration": int(ck["iteration"]),
        "stage": ck.get("stage"),
        "fraction_of_schedule": round(int(ck["iteration"]) / total, 4) if total else None,
        "env_steps": int(ck.get("env_steps", 0)),
        "training_minutes": round(float(ck.get("train_seconds", 0.0)) / 60.0, 2),
        "training_minutes_by_device": minutes,
        "gpu_minutes": gpu_min,  # training minutes x GPU share (A/B arms shared one GPU); None if not recorded
        **({"loco_prior": prior} if prior is not None else {}),
        "git_commit": git_commit(Path(__file__).resolve().parent),
        "source_checkpoint_sha256": file_sha256(src),
        "evaluation": summary,
        "created": datetime.date.today().isoformat(),
        "note": note,
    }
    write_json(metadata_path(out), meta)
    return meta


def read_metadata(policy_path: str | os.PathLike) -> dict[str, Any] | None:
    """The metadata JSON of a shipped policy (None if there is none); ShipError if it describes another file."""
    mp = metadata_path(policy_path)
    if not mp.is_file():
        return None
    try:
        meta = json.loads(mp.read_text())
    except ValueError:
        raise ShipError(f"{mp} is not valid JSON") from None
    if meta.get("policy_sha256") != file_sha256(policy_path):
        raise ShipError(f"{mp} describes another file than {policy_path} (SHA-256 differs): re-run "
                        "python -m duetwarp.deployment.ship")
    return meta


def reference_evaluation(checkpoint_sha256: str | None, metadata_files: Sequence[str | os.PathLike] = (),
                         samples: int = 200_000) -> dict[str, Any] | None:
    """The `samples`-sample evaluation a shipped policy's metadata JSON quotes for the checkpoint with this SHA-256
    (the shipped file's own hash, the hash its evaluation names, or that of the training checkpoint it was cut
    from: the same weights), taken from the first of metadata_files that has one; None if none does. The result is
    the metadata's "evaluation" dict (robot, samples, modes {mode: {"workspace": m^3, ...}}) plus "source": the
    metadata file. Unreadable or foreign files are skipped (this only adds a remark to a table)."""
    if not checkpoint_sha256:
        return None
    for mp in metadata_files:
        mp = Path(mp)
        try:
            meta = json.loads(mp.read_text()) if mp.is_file() else None
        except (OSError, ValueError):
            continue
        ev = meta.get("evaluation") if isinstance(meta, dict) else None
        if not isinstance(ev, dict) or ev.get("samples") != samples or not isinstance(ev.get("modes"), dict):
            continue
        hashes = {meta.get("policy_sha256"), meta.get("source_checkpoint_sha256"), ev.get("checkpoint_sha256")}
        if checkpoint_sha256 in hashes:
            return {**ev, "source": str(mp)}
    return None


def describe(meta: dict[str, Any]) -> str:
    """One line naming a shipped policy: robot/variant, iteration of the schedule, env-steps, minutes, eval D/zeta."""
    s = meta["schedule"]
    line = (f"shipped policy: {meta['robot']} {meta['variant']}, iteration {meta['iteration']} of "
            f"{s['total_iterations']}, {meta['env_steps'] / 1e6:.0f} M env-steps, {meta['training_minutes']:.1f} "
            f"training min")
    lp = meta.get("loco_prior")
    if lp:
        line += (f" (its loco started from a policy of {lp['env_steps'] / 1e6:.0f} M env-steps, "
                 f"{lp['training_minutes']:.1f} min)")
    ev = meta.get("evaluation")
    if ev:
        parts = [f"{m} D {v['D']:.3f} m zeta {v['zeta']:.2f} rad" for m, v in ev["modes"].items()
                 if "D" in v and "zeta" in v]
        line += f"; {ev['samples']}-sample eval: " + ", ".join(parts)
    return line


def main(argv: list[str] | None = None) -> int:
    """Command line of ship(); bad input exits with one line and code 2."""
    ap = argparse.ArgumentParser(prog="python -m duetwarp.deployment.ship", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="train.py checkpoint (lean or full) to ship")
    ap.add_argument("--out", required=True, help="shipped policy path (.pt); the .json goes beside it")
    ap.add_argument("--eval", dest="eval_json", help="evaluate.py eval.json of this checkpoint")
    ap.add_argument("--chunks", help="folder of chunkNN/progress.json, as lab/device/land_chunk.sh lands them "
                    "(training minutes per device)")
    ap.add_argument("--note", default="", help="free text stored in the metadata")
    ap.add_argument("--loco-prior", help="the checkpoint the run's loco policy started from (train.py "
                    "--init-loco-from), whose training the run's counters leave out")
    a = ap.parse_args(argv)
    if Path(a.out).suffix != ".pt":
        print(f"error: --out must end in .pt, got {a.out}", file=sys.stderr)
        return 2
    try:
        meta = ship(a.checkpoint, a.out, eval_json=a.eval_json, chunks=a.chunks, note=a.note, loco_prior=a.loco_prior)
    except (ShipError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(describe(meta))
    print(f"wrote {a.out} and {metadata_path(a.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
