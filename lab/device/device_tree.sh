#!/usr/bin/env bash
# Keep a device call within its 64 MiB (working tree + carried paths): the committed result archives under
# benchmarks/results (*.gz, *.npz, metrics.jsonl, side runs' policy *.pt, and the JSON summaries: ~23 MB by
# 2026-12-24, growing with every landed chunk) and the viewer's self-contained HTML pages (docs/media/*.html, 4.5 MB)
# are not needed by a training or evaluation call, so take them out of the working tree for the calls and bring them
# back from git after (the test suite wants them: restore before running tests on the GPU machine).
#   bash lab/device/device_tree.sh size [CARRY...]  the call's size: present tracked + untracked-not-ignored + CARRY
#   bash lab/device/device_tree.sh slim             delete those files (refuses if any has uncommitted changes);
#                                                   SLIM_SHIPPED=1 also checkpoints/training/lean.pt (9 MiB)
#   bash lab/device/device_tree.sh restore          bring the missing ones back from HEAD (git checkout)
# Restore before landing a chunk (lab/device/land_chunk.sh appends to metrics.jsonl.gz); slim again only after
# committing what was landed, so nothing uncommitted is deleted. Slimmed files are marked skip-worktree in the
# index, so a `git commit -a` made while slim does not record them as deleted (restore clears the mark).
set -euo pipefail
cd "$(dirname "$0")/../.."
archives() {  # result archives and JSON summaries, the viewer's HTML pages, and the original-recipe run's and the
  # candidate arm's committed resume points and the main line's best evaluated policy (a call that continues or
  # evaluates them carries them from .device/): nothing a call reads
  { git ls-files benchmarks/results | grep -E '\.(gz|npz|pt|json)$|/metrics\.jsonl$'; git ls-files docs/media | grep -E '\.html$'
    git ls-files checkpoints/training/original_recipe_lean.pt checkpoints/training/candidate_lean.pt \
      checkpoints/training/best_lean.pt
    # the shipped policy's training checkpoint: with SLIM_SHIPPED=1 (A/B and training calls do not read it; the
    # evaluation of gpu_session.sh does), and always for restore
    if [ "${1:-}" = all ] || [ "${SLIM_SHIPPED:-0}" = 1 ]; then git ls-files checkpoints/training/lean.pt; fi; } || true
}
case "${1:-}" in
  size)
    shift
    bytes=$( { git ls-files -z; git ls-files -z --others --exclude-standard; } |
      { xargs -0 -r du -cb 2>/dev/null || true; } | awk '$2 == "total" {s += $1} END {print s + 0}')
    carried=0
    [ $# -gt 0 ] && carried=$(du -cb "$@" | tail -1 | cut -f1)
    total=$(( bytes + carried ))
    printf 'working tree %.1f MiB + carry %.1f MiB = %.1f MiB of 64\n' \
      "$(echo "$bytes / 1048576" | bc -l)" "$(echo "$carried / 1048576" | bc -l)" "$(echo "$total / 1048576" | bc -l)"
    [ "$total" -le $(( 64 * 1048576 )) ] || { echo "error: over 64 MiB: run 'bash $0 slim' first" >&2; exit 1; }
    ;;
  slim)
    mapfile -t files < <(archives)
    [ ${#files[@]} -gt 0 ] || { echo "nothing to slim"; exit 0; }
    present=()
    for f in "${files[@]}"; do [ -e "$f" ] && present+=("$f"); done
    [ ${#present[@]} -gt 0 ] || { echo "already slim"; exit 0; }
    if ! git diff --quiet HEAD -- "${present[@]}"; then
      echo "error: uncommitted changes in result archives; commit them before slimming:" >&2
      git diff --stat HEAD -- "${present[@]}" >&2
      exit 1
    fi
    git update-index --skip-worktree -- "${present[@]}"
    rm -- "${present[@]}"
    echo "slimmed: ${#present[@]} result archives out of the working tree (bash $0 restore brings them back)"
    ;;
  restore)
    mapfile -t files < <(archives all)
    missing=()
    for f in "${files[@]}"; do [ -e "$f" ] || missing+=("$f"); done
    [ ${#files[@]} -gt 0 ] && git update-index --no-skip-worktree -- "${files[@]}"
    # only the missing ones: a present archive may hold landed, uncommitted rows
    [ ${#missing[@]} -gt 0 ] && git checkout HEAD -- "${missing[@]}"
    echo "restored: ${#missing[@]} result archives"
    ;;
  *)
    echo "usage: bash lab/device/device_tree.sh size [CARRY...] | slim | restore" >&2
    exit 2
    ;;
esac
