#!/usr/bin/env bash
# Land one lab/device/train_chunk.sh call's $OUT (the device tool's files_at folder) in the repository:
#   bash lab/device/land_chunk.sh FILES_AT chunkNN
# lean.pt -> .device/training/lean.pt (not committed: the next chunk's --init-from, train_chunk.sh's default INIT when
# it exists; checkpoints/training/lean.pt changes only with a shipped policy, docs/RESULTS_POLICY.md); progress.json,
# train.log, eval.log and eval/* -> the run folder's chunkNN/ (eval files above 1 MiB, the per-sample arrays of a 20k
# evaluation, to .device/eval/RUN/chunkNN/ instead: not committed); the metrics rows past
# the last landed iteration are appended to that folder's metrics.jsonl.gz; kcache.tar.xz (when the machine compiled modules) ->
# .device/kcache.tar.xz; then lab/device/training_progress.py rewrites the progress table and plot.
# Rows past the lean checkpoint's iteration (progress.json; a run killed after its last save logged them) are left
# out: the next chunk continues from the checkpoint and logs those iterations anew.
# The metrics must continue the landed run: rows at iterations already landed must equal the landed ones (a resumed
# run's file repeats them), and the first new row must follow the last landed one; otherwise (another run, e.g. the
# other arm of an A/B) it refuses before changing anything.
# LAND_SIDE=1 lands a run beside the main one (the A/B arm not continued): its files and its own metrics.jsonl.gz
# go to .../side_runs/NAME/ (not read by the progress table), its lean.pt to .device/side_runs/NAME.lean.pt
# (uncommitted: 9 MB), and the main metrics, checkpoint and table are left alone.
# LAND_RUN: the run folder (default benchmarks/results/training_go1_arx5_2026-12-16, the paper-recipe run);
# LAND_NEW=1 starts a new run there with this chunk (refused if the folder exists), keeping every
# LAND_METRICS_EVERY-th iteration's metrics row (default 1: all; written to the run's landing.json, which every
# later landing of that run reads, so the rows stay on one grid and small: docs/RESULTS_POLICY.md's 1 MiB cap).
# LAND_REPO: the repository root (default: this script's); LAND_PYTHON: the python with numpy/matplotlib
# (default: .venv/bin/python of the repository, else python3). Refuses an existing chunk folder.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: bash lab/device/land_chunk.sh FILES_AT chunkNN" >&2; exit 2; }
src=$(cd "$1" 2>/dev/null && pwd) || { echo "error: $1: no such folder" >&2; exit 2; }
name=$2
repo=${LAND_REPO:-$(cd "$(dirname "$0")/../.." && pwd)}
cd "$repo"
py=${LAND_PYTHON:-$([ -x .venv/bin/python ] && echo .venv/bin/python || echo python3)}
R=${LAND_RUN:-benchmarks/results/training_go1_arx5_2026-12-16}
R=${R%/}
side=${LAND_SIDE:-0}
new=${LAND_NEW:-0}
dst=$R/$name
[ "$side" = 1 ] && dst=$R/side_runs/$name
for f in lean.pt metrics.jsonl progress.json; do
  [ -f "$src/$f" ] || { echo "error: $src/$f is missing (not a train_chunk.sh output?)" >&2; exit 2; }
done
[ -e "$dst" ] && { echo "error: $dst exists already" >&2; exit 2; }
if [ "$new" = 1 ]; then
  [ "$side" = 1 ] && { echo "error: LAND_NEW=1 and LAND_SIDE=1 together: a side run lands beside an existing run" >&2; exit 2; }
  [ -e "$R" ] && { echo "error: LAND_NEW=1: $R exists already (a new run needs a new folder)" >&2; exit 2; }
  every=${LAND_METRICS_EVERY:-1}
  [[ "$every" =~ ^[1-9][0-9]*$ ]] || { echo "error: LAND_METRICS_EVERY=$every: expected a whole number >= 1" >&2; exit 2; }
  mkdir -p "$R"
  printf '{"metrics_every": %d}\n' "$every" > "$R/landing.json"
  printf '' | gzip -c > "$R/metrics.jsonl.gz"
fi
[ -f "$R/metrics.jsonl.gz" ] || { echo "error: $R/metrics.jsonl.gz is missing (LAND_NEW=1 starts a new run)" >&2; exit 2; }
if [ "$side" = 1 ]; then
  mkdir -p "$dst" .device/side_runs
  cp "$src/lean.pt" ".device/side_runs/$name.lean.pt" && chmod u+w ".device/side_runs/$name.lean.pt"
  "$py" - "$src/metrics.jsonl" "$src/progress.json" <<'PY' | gzip -c > "$dst/metrics.jsonl.gz"
import json, sys
upto = json.load(open(sys.argv[2]))["iteration"]
sys.stdout.writelines(l if l.endswith("\n") else l + "\n" for l in open(sys.argv[1])
                      if l.strip() and json.loads(l).get("iteration", -1) <= upto)
PY
else
  # check the continuity and append (the first change; nothing is touched when it refuses)
  # a refused new run leaves no folder behind
  "$py" - "$src/metrics.jsonl" "$R/metrics.jsonl.gz" "$src/progress.json" "$R/landing.json" <<'PY' || { rc=$?; [ "$new" = 1 ] && rm -rf "$R"; exit $rc; }
import gzip, json, os, sys
new, gz = sys.argv[1], sys.argv[2]
upto = json.load(open(sys.argv[3]))["iteration"]  # the lean checkpoint's: later rows are of iterations it lacks
every = json.load(open(sys.argv[4]))["metrics_every"] if os.path.isfile(sys.argv[4]) else 1  # the run's row grid
rows = [json.loads(l) for l in gzip.open(gz, "rt") if l.strip()]
landed = {r.get("iteration", -1): r for r in rows}
last = max(landed, default=-1)
lines = [l if l.endswith("\n") else l + "\n" for l in open(new) if l.strip()]
its = [(l, r, r.get("iteration", -1)) for l, r in ((l, json.loads(l)) for l in lines)]
its = [t for t in its if t[2] % every == 0]
differ = [i for _, r, i in its if i in landed and r != landed[i]]
if differ:
    sys.exit(f"error: {new} has other values than the landed metrics at iteration {differ[0]} ({len(differ)} rows):"
             " another run (an A/B arm?); land it with LAND_SIDE=1")
past = sum(1 for _, _, i in its if i > upto)
its = [t for t in its if t[2] <= upto]
add = [(l, i) for l, _, i in its if i > last]
first = min((i for _, i in add), default=None)
if first is not None and last >= 0 and first != last + every:
    sys.exit(f"error: {new} starts at iteration {first}, the landed metrics end at {last}: a gap")
add = [l for l, _ in add]
with gzip.open(gz, "at") as f:
    f.writelines(add)
print(f"metrics: {len(rows)} rows up to iteration {last}, {len(add)} added"
      + (f"; {past} past the checkpoint's iteration {upto} left out (the run stopped before saving them)" if past else ""))
PY
  mkdir -p "$dst" .device/training
  cp "$src/lean.pt" .device/training/lean.pt && chmod u+w .device/training/lean.pt
  echo "checkpoint: .device/training/lean.pt (not committed; carry it with the next chunk's call)"
fi
for f in progress.json train.log eval.log; do [ -f "$src/$f" ] && cp "$src/$f" "$dst/"; done
if [ -d "$src/eval" ]; then
  mkdir -p "$dst/eval"
  for f in "$src"/eval/*; do
    if [ "$(stat -c %s "$f")" -gt 1048576 ]; then  # per-sample arrays of a 20k evaluation: above the 1 MiB cap
      keep=.device/eval/$(basename "$R")/$name
      mkdir -p "$keep" && cp "$f" "$keep/" && chmod u+w "$keep/$(basename "$f")"
      echo "$(basename "$f"): $(du -h "$f" | cut -f1), above the 1 MiB cap: kept in $keep/ (not committed)"
    else
      cp "$f" "$dst/eval/"
    fi
  done
fi
chmod -R u+w "$dst"  # the device tool's files are read-only
if [ -f "$src/kcache.tar.xz" ]; then
  mkdir -p .device && cp "$src/kcache.tar.xz" .device/kcache.tar.xz && chmod u+w .device/kcache.tar.xz
  echo "kernel cache: .device/kcache.tar.xz replaced by the GPU machine's ($(du -h .device/kcache.tar.xz | cut -f1))"
fi
[ "$side" = 1 ] && { echo "side run landed in $dst"; exit 0; }
"$py" lab/device/training_progress.py "$R"
