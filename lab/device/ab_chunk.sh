#!/usr/bin/env bash
# Both arms of an A/B of training settings as one GPU call: two lab/device/train_chunk.sh runs at the same time on
# the same GPU (equal wall time, so equal GPU share: the comparison is per GPU-minute, the currency of the training
# budget), one compile overhead instead of two. Each arm gets its own run folder and output folder; when an arm is
# done its outputs (lean.pt, metrics, progress, logs, 20k-sample evaluation) are packed into $OUT/<arm>.tar.gz, so
# the call stays within the 8 files it may bring back and an arm that finishes before the time limit still lands.
# Run it after the wheel bundles are installed (see train_chunk.sh's header). Settings (environment):
#   AB_ARMS   names of the arms ("off fk")
#   AB_FLAGS_<arm>  TRAIN_FLAGS of that arm (e.g. AB_FLAGS_fk=--arm-fk-orientation; empty if unset)
#   everything train_chunk.sh reads (CHUNK_MINUTES, ENVS, INIT, INIT_LOCO, EVAL_SAMPLES, ...) applies to both arms.
# A second call on the same machine resumes both arms exactly (their run folders /tmp/ab_<arm> are still there).
set -uo pipefail
cd "$(dirname "$0")/../.."
final_out=$OUT
for arm in ${AB_ARMS:-off fk}; do
  flags_var="AB_FLAGS_$arm"
  (
    export OUT="/tmp/ab_out_$arm" RUN="/tmp/ab_$arm" TRAIN_FLAGS="${!flags_var:-}"
    rm -rf "$OUT" && mkdir -p "$OUT"
    bash lab/device/train_chunk.sh > "$OUT/chunk.log" 2>&1
    tar -czf "$final_out/$arm.tar.gz" -C "$OUT" .
    echo "== $arm (${TRAIN_FLAGS:-no extra flags})"; tail -16 "$OUT/chunk.log"
  ) &
done
wait
