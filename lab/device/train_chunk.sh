#!/usr/bin/env bash
# One training chunk of the RoboDuet policy in one GPU call, after the wheel bundles are installed under
# /tmp/site (../shared/device/prepare-wheels.sh; the last bundle call runs this script). It
#   1. continues the run: --resume of this machine's own latest.pt if the machine is still the same (exact),
#      else --init-from the carried lean checkpoint $INIT (fresh env, not bit-exact), else starts a new run;
#   2. trains for $CHUNK_MINUTES of wall time (stops at an iteration boundary and saves);
#   3. evaluates the lean checkpoint with the paper's protocol on $EVAL_SAMPLES samples per mode;
#   4. leaves lean.pt, progress.json, metrics.jsonl, the eval JSON/table and the logs in $OUT (7 files, each
#      < 16 MiB), and kcache.tar.xz when this machine compiled modules (the 8th); lab/device/training_progress.py
#      turns the chunks into a table and a plot, lab/device/land_chunk.sh lands them all.
# Carrying it: the tree (committed checkpoints included) is ~21 MiB, too much beside prepare-wheels.sh's 49-55 MiB
# bundles, so re-cut them first: `python lab/device/rebundle.py --device-slim --dst .device/t --max-mib 46`
# (.device/t1..t3). Call K copies its bundle (`mkdir -p /tmp/dw && cp .device/tK/* /tmp/dw/`, carry [".device/tK"]);
# the last call also reassembles, installs and runs this script (the full lines: lab/device/gpu_session.sh's header).
# A kernel cache prebuilt on the CPU (lab/device/prebuild_kernel_cache.py -> .device/kcache.tar.xz, carried with the
# last bundle call) saves the cold compile; the log's last line counts the modules loaded cached / compiled.
# Settings (environment): CHUNK_MINUTES (6), ENVS (4096), STAGE1 (600 stage-1 iterations), STAGE2 (40000),
# INIT (.device/training/lean.pt, the last landed chunk's, when it exists, else checkpoints/training/lean.pt, the
# shipped run's; carry the first in the call; "none" = a new run), RUN (/tmp/duet_run: the run folder on the machine),
# INIT_LOCO (with INIT=none: a new run starting stage 2 from this checkpoint's loco policy, fresh arm),
# CALL_T0 (epoch seconds when the device call began, before the install: `export CALL_T0=$(date +%s)` first; default
# this script's start) and CALL_S (the call's limit, 600): training is stopped (SIGTERM: exact checkpoint and lean.pt)
# early enough to leave EVAL_RESERVE_S (150) for the copies and the evaluation, so a slow start cannot lose the
# chunk to the call's own kill, and the evaluation gets what is left (at most EVAL_MAX_S, default 240 s: four arms'
# evaluations at once may need more). When the session has less
# device time left than a full call, the device tool cuts the call at that budget: set CALL_S to the budget left
# at the call (less ~40 s for the transfers) so the chunk still lands.
# CHUNK_MINUTES=fill: the longest chunk the call leaves room for (CALL_S − elapsed − EVAL_RESERVE_S − FILL_STARTUP_S
# (60)); with EVAL_RESERVE_S=120 (a 20k evaluation took 65-80 s on 2026-12-24, two arms sharing the GPU) a call of
# CALL_S=590 trains 6.8 minutes, so the session's last call spends the budget it has instead of leaving it unspent.
# EVAL_SAMPLES (20000; 0 = no evaluation: a call that only trains, e.g. the first of two on one machine when four
# arms share it, with a small EVAL_RESERVE_S; the next call resumes exactly and evaluates), EVAL_FLAGS (extra
# evaluate.py flags, e.g. --per-sample), TRAIN_FLAGS (extra train.py flags of the first chunk, e.g. --arm-fk-orientation; later
# chunks resume with the run's own settings, so the flag may stay).
# GPU_SHARE (1; lab/device/ab_chunk.sh sets 1 / its arms): written to progress.json as gpu_share, the GPU fraction
# the chunk had, so the progress table can tell GPU-minutes from the arm's wall minutes.
# The FK arm input on the committed run, without losing its training: INIT=checkpoints/training/lean.pt
#   TRAIN_FLAGS=--arm-fk-orientation (--init-from widens the arm actor with zero-weighted FK inputs); the
#   orientation-error input on top of it: TRAIN_FLAGS="--arm-fk-orientation --arm-orientation-error".
# A/B of the arm input on one loco prior, two new runs on the same machine:
#   RUN=/tmp/ab_off INIT=none INIT_LOCO=checkpoints/go1_arx5_roboduet.pt
#   RUN=/tmp/ab_fk  INIT=none INIT_LOCO=checkpoints/go1_arx5_roboduet.pt TRAIN_FLAGS=--arm-fk-orientation
set -uo pipefail
cd "$(dirname "$0")/../.."
source lab/device/gpu_env.sh
quiet() { grep --line-buffered -v "^Module\|linesearch\|To disable\|^   \|^Warp "; }
RUN=${RUN:-/tmp/duet_run}
INIT=${INIT:-$([ -f .device/training/lean.pt ] && echo .device/training/lean.pt || echo checkpoints/training/lean.pt)}
if [ -f "$RUN/checkpoints/latest.pt" ]; then
  how=(--resume "$RUN/checkpoints/latest.pt")
elif [ "$INIT" != none ] && [ -f "$INIT" ]; then
  how=(--init-from "$INIT")
elif [ -n "${INIT_LOCO:-}" ]; then
  how=(--init-loco-from "$INIT_LOCO")
else
  how=()
fi
eval_samples=${EVAL_SAMPLES:-20000}
if ! [[ "$eval_samples" =~ ^[0-9]+$ ]]; then
  echo "error: EVAL_SAMPLES=$eval_samples: give a number of samples per mode (0 = no evaluation)" >&2
  exit 2
fi
eval_max=${EVAL_MAX_S:-240}
if ! [[ "$eval_max" =~ ^[0-9]+$ ]]; then
  echo "error: EVAL_MAX_S=$eval_max: give the evaluation's longest time in seconds" >&2
  exit 2
fi
t0=$(date +%s)
call_end=$(( ${CALL_T0:-$t0} + ${CALL_S:-600} ))
chunk_min=${CHUNK_MINUTES:-6}
if [ "$chunk_min" = fill ]; then
  # the chunk that fills the call: what is left of it less the evaluation's reserve and FILL_STARTUP_S for the
  # start-up and the final save (30-54 s measured on 2026-12-24: env build, checkpoint load, graph capture, save)
  fill_s=$(( call_end - t0 - ${EVAL_RESERVE_S:-150} - ${FILL_STARTUP_S:-60} ))
  chunk_min=$(awk -v s="$fill_s" 'BEGIN {printf "%.1f", s / 60}')
fi
if ! [[ "$chunk_min" =~ ^[0-9]+(\.[0-9]+)?$ ]] || [ "$(awk -v m="$chunk_min" 'BEGIN {print (m >= 1)}')" != 1 ]; then
  echo "error: CHUNK_MINUTES=${CHUNK_MINUTES:-6} gives a ${chunk_min}-minute chunk: give minutes >= 1 or 'fill'" \
    "(with CALL_T0/CALL_S leaving at least a minute of training)" >&2
  exit 2
fi
train_timeout=$(( ${chunk_min%.*} * 60 + 280 ))
left=$(( call_end - t0 - ${EVAL_RESERVE_S:-150} ))
[ "$left" -lt "$train_timeout" ] && train_timeout=$left
if [ "$train_timeout" -lt 60 ]; then
  echo "error: only ${train_timeout} s of the call are left for training (CALL_T0/CALL_S/EVAL_RESERVE_S)" >&2
  exit 2
fi
echo "chunk: ${how[*]:-new run} for $chunk_min min (train timeout ${train_timeout} s)" | tee "$OUT/train.log"
raw=/tmp/train_raw_$(basename "$RUN").log  # unfiltered log (Warp's module lines); one per run, ab_chunk.sh runs two
timeout "$train_timeout" python3 train.py --robot go1_arx5 --num-envs "${ENVS:-4096}" \
  --stage1-iterations "${STAGE1:-600}" --stage2-iterations "${STAGE2:-40000}" --run-dir "$RUN" \
  --max-minutes "$chunk_min" --save-interval 200 --log-interval 50 --no-tensorboard --verbose \
  ${TRAIN_FLAGS:-} "${how[@]}" 2>&1 | tee "$raw" | quiet | tee -a "$OUT/train.log" | tail -6
echo "train wall $(( $(date +%s) - t0 )) s; warp modules: $(grep -c '^Module.*(cached)' "$raw") cached," \
  "$(grep -c '^Module.*(compiled)' "$raw") compiled" | tee -a "$OUT/train.log"
# which modules missed the kernel cache (name, hash, load ms), and their load seconds together
grep '^Module.*(compiled)' "$raw" | awk '{n = n " " $2 ":" $3 ":" $(NF-2); s += $(NF-2)}
  END {if (NR) printf "compiled modules (%.0f s):%s\n", s / 1000, n}' | tee -a "$OUT/train.log"
# modules compiled here (those the CPU prebuild cannot make): pack this machine's whole kernel cache as the 8th file,
# to replace .device/kcache.tar.xz, so the next fresh machine loads them too
if grep -q '^Module.*(compiled)' "$raw"; then
  python3 lab/device/prebuild_kernel_cache.py --pack "$WARP_CACHE_PATH" --out "$OUT/kcache.tar.xz" 2>&1 |
    tee -a "$OUT/train.log"
fi
cp "$RUN/checkpoints/lean.pt" "$OUT/lean.pt"
cp "$RUN/metrics.jsonl" "$OUT/metrics.jsonl"
python3 - <<'PY'
import json, os, torch
ck = torch.load(os.environ["OUT"] + "/lean.pt", map_location="cpu", weights_only=True)  # format 2: plain data
dev = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
p = {k: ck[k] for k in ("iteration", "stage", "env_steps", "train_seconds", "num_envs")}
p["gpu_share"] = float(os.environ.get("GPU_SHARE") or 1.0)  # ab_chunk.sh: 1 / its arms (they share one GPU)
json.dump({**p, "device": dev}, open(os.environ["OUT"] + "/progress.json", "w"), indent=1); print("progress", p)
PY
eval_timeout=$(( call_end - $(date +%s) - 10 ))
[ "$eval_timeout" -gt "$eval_max" ] && eval_timeout=$eval_max
echo "evaluation timeout ${eval_timeout} s" >> "$OUT/train.log"
if [ "$eval_samples" = 0 ]; then
  echo "evaluation skipped: EVAL_SAMPLES=0" | tee "$OUT/eval.log"
  exit 0
fi
if [ "$eval_timeout" -lt 20 ]; then
  echo "evaluation skipped: ${eval_timeout} s of the call left" | tee "$OUT/eval.log"
  exit 0
fi
timeout "$eval_timeout" python3 evaluate.py --samples "$eval_samples" --checkpoint "$OUT/lean.pt" \
  --output "$OUT/eval" ${EVAL_FLAGS:-} 2>&1 | quiet | tail -30 > "$OUT/eval.log"
tail -22 "$OUT/eval.log"
