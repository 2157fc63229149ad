#!/usr/bin/env bash
# Land one benchmarks/train_chunk.sh call's $OUT (the device tool's files_at folder) in the repository:
#   bash benchmarks/land_chunk.sh FILES_AT chunkNN
# lean.pt -> checkpoints/training/lean.pt (the next chunk's --init-from); progress.json, train.log, eval.log and
# eval/* -> benchmarks/results/training_go1_arx5_2026-12-16/chunkNN/; the metrics rows past the last landed
# iteration are appended to that folder's metrics.jsonl.gz; kcache.tar.xz (when the machine compiled modules) ->
# .device/kcache.tar.xz; then benchmarks/training_progress.py rewrites the progress table and plot.
# LAND_REPO: the repository root (default: this script's); LAND_PYTHON: the python with numpy/matplotlib
# (default: .venv/bin/python of the repository, else python3). Refuses an existing chunk folder.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: bash benchmarks/land_chunk.sh FILES_AT chunkNN" >&2; exit 2; }
src=$(cd "$1" 2>/dev/null && pwd) || { echo "error: $1: no such folder" >&2; exit 2; }
name=$2
repo=${LAND_REPO:-$(cd "$(dirname "$0")/.." && pwd)}
cd "$repo"
py=${LAND_PYTHON:-$([ -x .venv/bin/python ] && echo .venv/bin/python || echo python3)}
R=benchmarks/results/training_go1_arx5_2026-12-16
for f in lean.pt metrics.jsonl progress.json; do
  [ -f "$src/$f" ] || { echo "error: $src/$f is missing (not a train_chunk.sh output?)" >&2; exit 2; }
done
[ -e "$R/$name" ] && { echo "error: $R/$name exists already" >&2; exit 2; }
[ -f "$R/metrics.jsonl.gz" ] || { echo "error: $R/metrics.jsonl.gz is missing" >&2; exit 2; }
mkdir -p "$R/$name" checkpoints/training
cp "$src/lean.pt" checkpoints/training/lean.pt
for f in progress.json train.log eval.log; do [ -f "$src/$f" ] && cp "$src/$f" "$R/$name/"; done
if [ -d "$src/eval" ]; then mkdir -p "$R/$name/eval" && cp "$src"/eval/* "$R/$name/eval/"; fi
chmod -R u+w "$R/$name" checkpoints/training/lean.pt  # the device tool's files are read-only
if [ -f "$src/kcache.tar.xz" ]; then
  mkdir -p .device && cp "$src/kcache.tar.xz" .device/kcache.tar.xz && chmod u+w .device/kcache.tar.xz
  echo "kernel cache: .device/kcache.tar.xz replaced by the GPU machine's ($(du -h .device/kcache.tar.xz | cut -f1))"
fi
"$py" - "$src/metrics.jsonl" "$R/metrics.jsonl.gz" <<'PY'
import gzip, json, sys
new, gz = sys.argv[1], sys.argv[2]
rows = [json.loads(l) for l in gzip.open(gz, "rt") if l.strip()]
last = max((r.get("iteration", -1) for r in rows), default=-1)
add = [l if l.endswith("\n") else l + "\n" for l in open(new) if l.strip() and json.loads(l).get("iteration", -1) > last]
with gzip.open(gz, "at") as f:
    f.writelines(add)
print(f"metrics: {len(rows)} rows up to iteration {last}, {len(add)} added")
PY
"$py" benchmarks/training_progress.py "$R"
