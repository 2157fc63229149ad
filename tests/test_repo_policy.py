"""The results policy (docs/RESULTS_POLICY.md) on the tracked files: size caps per file and per result folder, model
files only under checkpoints/, and the committed training checkpoint moving only with a shipped policy.

Sizes are the blobs' in the index (`git ls-files -s`, `git cat-file`), so a tree slimmed by lab/device/device_tree.sh
checks the same. Outside a git checkout (an unpacked sdist) there is nothing to check."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path, PurePosixPath

import pytest

REPO = Path(__file__).resolve().parents[1]
MIB = 2**20
MAX_FILE_BYTES = 1 * MIB
"""Cap on one tracked file (docs/RESULTS_POLICY.md); larger files only on ALLOWED_LARGE."""
MAX_RESULT_FOLDER_BYTES = 2 * MIB
"""Cap on one benchmarks/results/<folder> (all its tracked files); larger folders only on ALLOWED_LARGE_FOLDERS."""
POLICY_DATE = "2026-12-24"
"""The day the policy was written: ALLOWED_LARGE lists what was bigger than the caps then."""
ALLOWED_LARGE: dict[str, int] = {
    # the running training's metrics: append-only gzip members (lab/device/land_chunk.sh), each landing a small delta
    # in git; 13.7 MiB at iteration 20200, room to the 40,600-iteration schedule's end
    "benchmarks/results/training_go1_arx5_2026-12-16/metrics.jsonl.gz": 32 * MIB,
    "checkpoints/training/lean.pt": 12 * MIB,  # 8.9 MiB: the shipped policy's training checkpoint (resume point)
    # 9.0 MiB: the main line's resume point (2026-12-24; first the recipe A/B's control arm; since 2026-12-25 the
    # original recipe with the rotation-angle reward, rot's chunk18), replaced at most once per session; it goes
    # when that run ships (then it becomes checkpoints/training/lean.pt)
    "checkpoints/training/original_recipe_lean.pt": 12 * MIB,
    # 9.0 MiB (2026-12-25): the resume point of the A/B arm on trial to replace the main line (BENCHMARKS.md names the
    # arm and its chunk), replaced at most once per session, removed when that A/B decides (first rot's chunk15,
    # removed the next session when rot replaced main; since the sixteenth session ent003's c1)
    "checkpoints/training/candidate_lean.pt": 12 * MIB,
    # 9.0 MiB (2026-12-25): the main line's best evaluated policy when it is not the resume point (chunk23), kept for
    # the 200,000-sample evaluation and the shipping; replaced at most once per session, removed when shipped
    "checkpoints/training/best_lean.pt": 12 * MIB,
    "checkpoints/go1_arx5_roboduet.pt": 4 * MIB,  # 3.0 MiB: the shipped policy, weights only
    # the ablation table's other three rows (issue 48), shipped like the RoboDuet policy: weights only, one each;
    # the unified actor (1024-512-256) and its two critics come to 8.7 MiB
    "checkpoints/go1_arx5_unified.pt": 10 * MIB,
    "checkpoints/go1_arx5_two_stage.pt": 10 * MIB,
    "checkpoints/go1_arx5_cooperated.pt": 4 * MIB,
    # two side runs' policies from before the policy (2026-12-21): frozen at their size, not to be joined by others
    "benchmarks/results/training_go1_arx5_2026-12-16/chunk09/policy.pt": 3_092_477,
    "benchmarks/results/training_go1_arx5_2026-12-16/side_runs/ab09_orig/policy.pt": 3_092_477,
    # the shipped policy's rollouts as self-contained viser HTML (README "Watch and drive a policy"): replaced, not
    # joined, when a new policy ships
    "docs/media/extreme_poses.html": 3 * MIB,  # 1.95 MiB
    "docs/media/height_transfer.html": 3 * MIB,  # 2.37 MiB
}
"""Tracked files allowed above MAX_FILE_BYTES, each with its own ceiling [bytes]."""
ALLOWED_LARGE_FOLDERS: dict[str, int] = {
    "benchmarks/results/training_go1_arx5_2026-12-16": 40 * MIB,  # 26.0 MiB on the policy date, 19.9 of them above
    # the original-recipe run, the main run since 2026-12-24: ~160 KiB a landed chunk (metrics rows every 5th
    # iteration ~100 KiB, the 20k evaluation's eval.json ~55 KiB); 0.9 MiB at chunk06 (344 M env-steps), room to
    # ~2 B env-steps (~35 chunks at 4096 envs)
    "benchmarks/results/training_go1_arx5_original_2026-12-24": 8 * MIB,
    # the main line since 2026-12-25 (the original recipe with the rotation-angle reward; its chunk01-12 are the
    # original-recipe run's, chunk13-15 that run's side_runs/rot_chunk13-15): ~240 KiB a landed chunk with metrics
    # rows every 10th iteration; 0.7 MiB at chunk18 (943 M env-steps)
    "benchmarks/results/training_go1_arx5_rotation_2026-12-25": 8 * MIB,
}
"""Result folders allowed above MAX_RESULT_FOLDER_BYTES, each with its own ceiling [bytes]."""
MODEL_SUFFIXES = (".pt", ".pth", ".ckpt", ".onnx", ".safetensors")
"""Model files: committed only under checkpoints/ (and the two frozen ones of ALLOWED_LARGE)."""
CHECKPOINT_FILES = {"checkpoints/go1_arx5_roboduet.pt", "checkpoints/go1_arx5_roboduet.json",
                    "checkpoints/training/lean.pt", "checkpoints/training/original_recipe_lean.pt",
                    "checkpoints/training/candidate_lean.pt", "checkpoints/training/best_lean.pt",
                    *(f"checkpoints/go1_arx5_{v}.{ext}" for v in ("unified", "two_stage", "cooperated")
                      for ext in ("pt", "json"))}
"""Everything checkpoints/ may hold: the shipped policy, its metadata and its training checkpoint, the main run's and
the candidate arm's resume points and the main line's best evaluated policy (docs/RESULTS_POLICY.md), and the ablation
table's three other variants (issue 48), each a weights-only policy with its metadata (no training checkpoint)."""


def tracked_sizes(repo: Path = REPO) -> dict[str, int]:
    """{path: blob size [bytes]} of every file in the index of repo."""
    listing = subprocess.run(["git", "ls-files", "-s", "-z"], cwd=repo, capture_output=True, text=True, check=True)
    entries = [e.split("\t", 1) for e in listing.stdout.split("\0") if e]
    shas = "".join(meta.split()[1] + "\n" for meta, _ in entries)
    sizes = subprocess.run(["git", "cat-file", "--batch-check=%(objectsize)"], cwd=repo, input=shas,
                           capture_output=True, text=True, check=True).stdout.split()
    return {path: int(s) for (_, path), s in zip(entries, sizes)}


def oversized(sizes: dict[str, int], allowed: dict[str, int] = ALLOWED_LARGE,
              cap: int = MAX_FILE_BYTES) -> list[str]:
    """Files above their ceiling: the allowlist's own, else cap."""
    return [f"{p} ({s / MIB:.2f} MiB > {allowed.get(p, cap) / MIB:.2f})" for p, s in sorted(sizes.items())
            if s > allowed.get(p, cap)]


def result_folder_sizes(sizes: dict[str, int]) -> dict[str, int]:
    """{benchmarks/results/<folder>: summed size} of the tracked files under each result folder."""
    out: dict[str, int] = {}
    for p, s in sizes.items():
        parts = PurePosixPath(p).parts
        if len(parts) > 3 and parts[:2] == ("benchmarks", "results"):
            key = "/".join(parts[:3])
            out[key] = out.get(key, 0) + s
    return out


@pytest.fixture(scope="module")
def sizes() -> dict[str, int]:
    """The repository's tracked files and sizes (skips outside a git checkout)."""
    try:
        return tracked_sizes()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no tracked files to check")


def test_the_checks_catch_what_they_are_for() -> None:
    """On hand-made listings: a new 1.5 MiB file is refused, an allowlisted one only above its own ceiling, a 3 MiB
    result folder is refused."""
    listing = {"benchmarks/results/x/a.json": int(1.5 * MIB), "benchmarks/results/x/b.md": 100,
               "checkpoints/training/lean.pt": 9 * MIB}
    assert oversized(listing) == ["benchmarks/results/x/a.json (1.50 MiB > 1.00)"]
    assert oversized({**listing, "checkpoints/training/lean.pt": 13 * MIB})[1].startswith("checkpoints/training")
    folders = result_folder_sizes({**listing, "benchmarks/results/x/c.npz": int(1.5 * MIB), "README.md": 5 * MIB})
    assert folders == {"benchmarks/results/x": 3 * MIB + 100}
    assert oversized(folders, ALLOWED_LARGE_FOLDERS, MAX_RESULT_FOLDER_BYTES) == [
        "benchmarks/results/x (3.00 MiB > 2.00)"]


def test_no_tracked_file_above_its_cap(sizes: dict[str, int]) -> None:
    """Every tracked file is at most 1 MiB, or within its ALLOWED_LARGE ceiling (docs/RESULTS_POLICY.md)."""
    over = oversized(sizes)
    assert not over, ("files above the results policy's cap (docs/RESULTS_POLICY.md: keep raw archives out of git, "
                      f"or summarise them): {over}")


def test_no_result_folder_above_its_cap(sizes: dict[str, int]) -> None:
    """Every benchmarks/results/<folder> sums to at most 2 MiB, or within its ALLOWED_LARGE_FOLDERS ceiling."""
    over = oversized(result_folder_sizes(sizes), ALLOWED_LARGE_FOLDERS, MAX_RESULT_FOLDER_BYTES)
    assert not over, f"result folders above the results policy's cap (docs/RESULTS_POLICY.md): {over}"


def test_model_files_only_as_the_shipped_policy_and_its_checkpoint(sizes: dict[str, int]) -> None:
    """Model files are tracked only under checkpoints/ (the frozen pre-policy ones aside), and checkpoints/ holds only
    the shipped policy, its metadata JSON and its training checkpoint: no per-chunk checkpoints."""
    stray = [p for p in sizes if p.endswith(MODEL_SUFFIXES) and not p.startswith("checkpoints/")
             and p not in ALLOWED_LARGE]
    assert not stray, f"model files outside checkpoints/ (docs/RESULTS_POLICY.md): {stray}"
    extra = sorted(p for p in sizes if p.startswith("checkpoints/") and p not in CHECKPOINT_FILES)
    assert not extra, f"checkpoints/ holds only {sorted(CHECKPOINT_FILES)}; also tracked: {extra}"


def test_training_checkpoint_moves_only_with_a_shipped_policy() -> None:
    """checkpoints/training/lean.pt is the checkpoint the shipped policy was cut from (its metadata's
    source_checkpoint_sha256): a chunk's lean.pt lands in .device/training/, and the committed one changes only when
    `python -m duetwarp.deployment.ship` ships a new policy from it."""
    lean = REPO / "checkpoints" / "training" / "lean.pt"
    meta = json.loads((REPO / "checkpoints" / "go1_arx5_roboduet.json").read_text())
    if not lean.is_file():
        pytest.skip("checkpoints/training/lean.pt is not in this working tree")
    assert hashlib.sha256(lean.read_bytes()).hexdigest() == meta["source_checkpoint_sha256"], (
        "checkpoints/training/lean.pt is not the shipped policy's source: commit a chunk's lean.pt only together "
        "with the policy shipped from it (docs/RESULTS_POLICY.md)")
