#!/usr/bin/env bash
# The arms of an A/B of training settings as one GPU call: lab/device/train_chunk.sh runs at the same time on the
# same GPU (equal wall time, so equal GPU share: the comparison is per GPU-minute, the currency of the training
# budget), one compile overhead instead of several. Each arm gets its own run folder and output folder; when an arm
# is done its lean checkpoint goes to $OUT/<arm>.lean.pt and everything else it wrote (metrics, progress, logs,
# 20k-sample evaluation, per-sample arrays) to $OUT/<arm>.tar.gz, so an arm that finishes before the time limit
# still lands and up to 4 arms fit the 8 files a call brings back (16 MiB each, 64 MiB in all: ~9 MiB + ~10 MiB an
# arm with --per-sample, ~9 + ~3 without). A file above AB_PART_BYTES (default 15 MiB, under the 16 MiB a returned
# file may have: the unified variant's lean checkpoint is ~27 MB, its Adam state twice its 2.3 M weights) comes back
# cut into <file>.part<k>of<n> (k = 1..n); more than 8 files or 64 MiB in all need a second call on the warm machine
# that copies the rest from /tmp/ab_files to $OUT. lab/device/ab_unpack.sh joins the parts and turns a call's files
# into chunk folders.
# Run it after the wheel bundles are installed (see train_chunk.sh's header). Settings (environment):
#   AB_ARMS   names of the arms ("off fk"; letters, digits and _)
#   AB_FLAGS_<arm>  TRAIN_FLAGS of that arm (e.g. AB_FLAGS_fk=--arm-fk-orientation; empty if unset)
#   AB_INIT_<arm>, AB_INIT_LOCO_<arm>, AB_EVAL_FLAGS_<arm>  that arm's INIT, INIT_LOCO, EVAL_FLAGS (default: the
#     common ones), e.g. the main run's continuation (INIT=.device/training/lean.pt) beside new arms from a loco prior
#   everything train_chunk.sh reads (CHUNK_MINUTES, ENVS, INIT, INIT_LOCO, EVAL_SAMPLES, ...) applies to every arm.
# A second call on the same machine resumes every arm exactly (their run folders /tmp/ab_<arm> are still there).
set -uo pipefail
cd "$(dirname "$0")/../.."
final_out=$OUT
arms=(${AB_ARMS:-off fk})
for arm in "${arms[@]}"; do
  [[ "$arm" =~ ^[A-Za-z0-9_]+$ ]] || { echo "error: arm name '$arm': letters, digits and _ only" >&2; exit 2; }
done
export GPU_SHARE
GPU_SHARE=$(awk -v n="${#arms[@]}" 'BEGIN {printf "%.4f", 1 / n}')  # each arm's share, in its progress.json
for arm in "${arms[@]}"; do
  flags_var="AB_FLAGS_$arm" init_var="AB_INIT_$arm" loco_var="AB_INIT_LOCO_$arm" eval_var="AB_EVAL_FLAGS_$arm"
  (
    export OUT="/tmp/ab_out_$arm" RUN="/tmp/ab_$arm" TRAIN_FLAGS="${!flags_var:-}"
    [ -n "${!init_var:-}" ] && export INIT="${!init_var}"
    [ -n "${!loco_var:-}" ] && export INIT_LOCO="${!loco_var}"
    [ -n "${!eval_var:-}" ] && export EVAL_FLAGS="${!eval_var}"
    rm -rf "$OUT" && mkdir -p "$OUT"
    bash lab/device/train_chunk.sh > "$OUT/chunk.log" 2>&1
    [ -f "$OUT/lean.pt" ] && mv "$OUT/lean.pt" "$final_out/$arm.lean.pt"
    tar -czf "$final_out/$arm.tar.gz" -C "$OUT" .
    echo "== $arm (${TRAIN_FLAGS:-no extra flags}; INIT=${INIT:-} INIT_LOCO=${INIT_LOCO:-})"; tail -16 "$OUT/chunk.log"
  ) &
done
wait
part_bytes=${AB_PART_BYTES:-15728640}
for f in "$final_out"/*; do
  [ -f "$f" ] && [ "$(stat -c %s "$f")" -gt "$part_bytes" ] || continue
  rm -f "$f".part*
  split -b "$part_bytes" -d -a 3 "$f" "$f.cut"
  cuts=("$f".cut*)
  for i in "${!cuts[@]}"; do mv "${cuts[$i]}" "$f.part$((i + 1))of${#cuts[@]}"; done
  rm "$f" && echo "$(basename "$f"): above $part_bytes bytes, cut into ${#cuts[@]} parts"
done
rm -rf /tmp/ab_files && mkdir -p /tmp/ab_files && cp "$final_out"/* /tmp/ab_files/  # for a second call when not all come back
ls -la "$final_out"
