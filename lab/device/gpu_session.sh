#!/usr/bin/env bash
# One GPU call's worth of measurements, after the wheel bundles are installed under /tmp/site
# (bash ../shared/device/prepare-wheels.sh tyro==1.0.17 trimesh==5.2.4 usd-core==26.8 docstring-parser typeguard shtab).
# A call carries at most 64 MiB, working tree included (~25 MiB by 2026-12-20, ~14 after `bash
# lab/device/device_tree.sh slim`, which takes the committed result archives out until `... restore`), so re-cut the
# bundles first: `python lab/device/rebundle.py --device-slim --dst .device/t --max-mib 46` writes .device/t1..t3
# (LZMA members, less usd-core and the unimported examples/tests/studio; `--lzma --max-mib 38` keeps everything in
# four, .device/c1..c4). Calls 1..N-1:
# `mkdir -p /tmp/dw && cp .device/tK/* /tmp/dw/` with carry [".device/tK"], back to back (a machine goes back
# after ~30 s idle); call N copies the last bundle, reassembles and installs (lab/device/install_wheels.sh), then
# runs the work:
#   export CALL_T0=$(date +%s); bash lab/device/install_wheels.sh .device/tN [.device/viewer] && \
#     bash lab/device/gpu_session.sh ...   (or bash lab/device/train_chunk.sh / ab_chunk.sh: CALL_T0 lets a chunk
#   stop training in time to land its checkpoint and evaluation)
# Carry ".device/kcache.tar.xz" too in call N when it exists (lab/device/prebuild_kernel_cache.py: the sm_90 kernel
# cache built on the CPU; gpu_env.sh unpacks it, so a fresh machine loads the modules instead of compiling them).
# Results land in $OUT. The suite writes its JSON after every part, so a call cut short by the time limit still
# returns what it measured.
#   bash lab/device/gpu_session.sh [tests] [suite] [train] [quick] [parity] [eval] [check] [baselines] [viewer] | all
# "viewer" needs the viewer wheels too (.device/viewer: viser, msgspec, zstandard, websockets; lab/device/README.md,
# "The viewer's run"): lab/device/viewer_check.py, the browser viewer's server on cuda:0 driven by a websocket
# client, ~20 s plus the env build, into $OUT/viewer_check.json.
# One 600 s call fits "tests suite" (<= 570 s); run "eval" (<= 420 s, ~200 s expected) in its own call.
set -uo pipefail
cd "$(dirname "$0")/../.."
source lab/device/gpu_env.sh
what=" ${*:-all} "
[[ "$what" == *" all "* ]] && what=" tests suite eval "
quiet() { grep -v "^Module\|linesearch\|To disable\|^   "; }
if [[ "$what" == *" tests "* ]]; then
  timeout 100 python3 -m pytest -q -p no:cacheprovider tests/test_cuda_graphs.py 2>&1 | tail -15
fi
if [[ "$what" == *" suite "* ]]; then
  timeout 470 python3 benchmarks/suite.py --num-envs 4096 16384 1024 --steps 100 --iterations 3 \
    --cuda-graphs --tf32 --env-ab --stand-robots go1_arx5 go2_arx5 a1_arx5 --out "$OUT/suite.json" 2>&1 | quiet | tail -8
fi
if [[ "$what" == *" train "* ]]; then  # learner rows only: eager vs graphed vs graphed+TF32 at 4096 and 16384 envs
  timeout 400 python3 benchmarks/suite.py --num-envs ${TRAIN_ENVS:-16384 4096} --steps 100 --iterations 3 --parts physics rollout train \
    --cuda-graphs --tf32 --out "$OUT/suite_train.json" 2>&1 | quiet | tail -12
fi
if [[ "$what" == *" quick "* ]]; then  # low budget: standing + 4096 envs, eager vs graphed learner
  timeout 300 python3 benchmarks/suite.py --num-envs 4096 --steps 100 --iterations 3 --cuda-graphs --tf32 \
    --stand-robots go1_arx5 go2_arx5 a1_arx5 --out "$OUT/suite_quick.json" 2>&1 | quiet | tail -8
fi
if [[ "$what" == *" parity "* ]]; then
  # eager (--no-cuda-graphs) vs --cuda-graphs $PARITY_GRAPH_FLAGS (e.g. --tf32) learning curves (seed 0), with a
  # second eager seed as the run-to-run noise reference; PARITY_STAGE1 < PARITY_ITERS also covers stage 2
  iters=${PARITY_ITERS:-140}; stage1=${PARITY_STAGE1:-40}
  for run in eager eager_seed1 graphs; do
    flag=$([ $run = graphs ] && echo --cuda-graphs ${PARITY_GRAPH_FLAGS:-} || echo --no-cuda-graphs)
    seed=$([ $run = eager_seed1 ] && echo 1 || echo 0)
    timeout 330 python3 train.py --robot go1_arx5 --num-envs ${PARITY_ENVS:-4096} --stage1-iterations $stage1 --max-iterations $iters \
      --seed $seed --save-interval 1000000 --no-tensorboard --log-interval 25 --run-dir "/tmp/parity_$run" $flag 2>&1 | quiet | tail -2
    mkdir -p "$OUT/parity_$run" && cp "/tmp/parity_$run/metrics.jsonl" "$OUT/parity_$run/"  # no 50 MB checkpoints in $OUT
  done
  python3 - <<'PY'
import importlib.util, json, os
spec = importlib.util.spec_from_file_location("scaling", "benchmarks/scaling.py"); m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
out = os.environ["OUT"]; runs = {k: m.read_metrics(f"{out}/parity_{k}") for k in ("eager", "eager_seed1", "graphs")}
keys = ("loco_reward", "arm_reward", "term/tracking_lin_vel", "term/ee_tracking")
res = {"throughput": {k: {s: m.throughput([r for r in v if r["stage"] == s], 3) for s in (1, 2)
                          if any(r["stage"] == s for r in v)} for k, v in runs.items()},
       "graphs_vs_eager": {k: m.curve_gap(runs["eager"], runs["graphs"], k, 10) for k in keys},
       "seed1_vs_eager": {k: m.curve_gap(runs["eager"], runs["eager_seed1"], k, 10) for k in keys}}
json.dump(res, open(f"{out}/parity.json", "w"), indent=1); print(json.dumps(res))
PY
fi
if [[ "$what" == *" check "* ]]; then  # torch only: graphed vs eager updates x FP32/TF32 on the real loco/arm models
  timeout 150 python3 benchmarks/graph_parity_check.py --updates 4 --num-envs 4096 --out "$OUT/graph_parity_check.json"
fi
if [[ "$what" == *" viewer "* ]]; then  # issue 50: the viewer's server on the GPU (steps/s, D after drags over the wire)
  timeout 240 python3 lab/device/viewer_check.py --device cuda:0 --verbose --out "$OUT/viewer_check.json" 2>&1 \
    | tee "$OUT/viewer_check.log" | grep -v "^Module\|linesearch\|To disable\|^   " | tail -6
fi
if [[ "$what" == *" eval "* ]]; then
  # progress lines (batch, samples, elapsed s) go to $OUT as they come, so a call cut short still shows the rate;
  # EVAL_CK: the checkpoint (default the shipped policy's training checkpoint; a slimmed one, e.g. best_lean.pt, is
  # carried from .device/: cp checkpoints/training/best_lean.pt .device/training/best_lean.pt)
  ck=${EVAL_CK:-checkpoints/training/lean.pt}
  [ -f "$ck" ] || { echo "error: EVAL_CK=$ck: no such file (carry it)" >&2; exit 2; }
  timeout 420 python3 evaluate.py --samples 200000 \
    --checkpoint "$ck" --output "$OUT/eval" 2>&1 | grep --line-buffered -v \
    "^Module\|linesearch\|To disable\|^   " | tee "$OUT/eval_progress.log" | tail -4
  python3 -c "import json,sys; r=json.load(open('$OUT/eval/eval.json'))['results']['default']; print('eval elapsed_s', r['elapsed_s'], 'samples/s', r['samples_per_s'])"
fi
if [[ "$what" == *" baselines "* ]]; then
  # issue 19: FB+IK and AFB+ID on the 200k-sample protocol (still + move), IK thresholds = the RoboDuet
  # checkpoint's own mean D / zeta (its eval.json first, from the "eval" part or run here), then the two
  # scenarios for RoboDuet and the baselines; zero_shot and niter (not in the default parts) are the checkpoint's
  # transfer evaluation and a solver-iteration diagnostic. One 600 s call may not hold it all: BASELINE_PARTS picks parts.
  ck=${BASELINE_CK:-checkpoints/go1_arx5_roboduet.pt}
  n=${BASELINE_SAMPLES:-200000}  # samples per mode of the 200k protocol; fewer only where device time is short
  parts=" ${BASELINE_PARTS:-roboduet fb_ik afb_id extreme transfer} "
  q() { grep --line-buffered -v "^Module\|linesearch\|To disable\|^   " | tail -${1:-4}; }
  # every run's whole log (Warp's module loads/compiles included) goes into one $OUT/baseline_logs.tar.gz, so a
  # slow or cut run can be read afterwards (a call brings back 8 files: 3 eval folders x 2 + scenarios + logs;
  # with zero_shot, leave one of the others to another call)
  lg=/tmp/baseline_logs; rm -rf "$lg"; mkdir -p "$lg"
  [[ "$parts" == *" roboduet "* ]] && timeout 300 python3 evaluate.py --verbose --samples $n --checkpoint "$ck" --output "$OUT/eval_roboduet" 2>&1 | tee "$lg/eval_roboduet.log" | q
  # zero_shot (issue 16's transfer table): the checkpoint on go1/go2/a1 + ARX5, ZERO_SHOT_SAMPLES per mode and robot
  # (default 20000, the size of the shipped policy's Go1 evaluation, so the three workspaces compare at equal N)
  [[ "$parts" == *" zero_shot "* ]] && timeout ${ZERO_SHOT_TIMEOUT:-300} python3 evaluate.py --verbose --transfer \
    --samples ${ZERO_SHOT_SAMPLES:-20000} --checkpoint "$ck" --output "$OUT/eval_zero_shot" 2>&1 | tee "$lg/eval_zero_shot.log" | q 12
  # niter: MJWarp's solver iterations per world in FB+IK move batches of the protocol's size (the 2026-12-22 stall:
  # does one batch carry a world at the iteration cap?), 7 x 14286 envs, one JSON
  [[ "$parts" == *" niter "* ]] && timeout ${NITER_TIMEOUT:-240} python3 lab/analysis/solver_iterations.py --device cuda \
    --baseline fb_ik --mode move --num-envs 14286 --batches ${NITER_BATCHES:-7} \
    --ik-thresholds "${BASELINE_THR:-benchmarks/results/training_go1_arx5_2026-12-16/chunk17/eval/eval.json}" \
    --checkpoint "$ck" --out "$OUT/solver_iterations_fb_ik.json" 2>&1 | tee "$lg/solver_iterations.log" | q 8
  # BASELINE_THR: a RoboDuet eval.json to take the IK thresholds from instead (e.g. the chunk's committed 20k one)
  thr=$([ -f "$OUT/eval_roboduet/eval.json" ] && echo --ik-thresholds "$OUT/eval_roboduet/eval.json")
  [ -n "${BASELINE_THR:-}" ] && thr="--ik-thresholds $BASELINE_THR"
  for b in fb_ik afb_id; do
    [[ "$parts" == *" $b "* ]] && timeout ${BASELINE_TIMEOUT:-400} python3 evaluate.py --verbose --samples $n --baseline $b --checkpoint "$ck" $thr \
      --output "$OUT/eval_$b" 2>&1 | tee "$lg/eval_$b.log" | q 12
  done
  # the scenarios' five output folders (10 files) go into one $OUT/scenarios.tar.gz: a call brings back 8 files
  sc=/tmp/scenarios_out
  rm -rf "$sc"  # a later call on the same machine must not pack an earlier call's folders
  if [[ "$parts" == *" extreme "* ]]; then
    timeout 120 python3 evaluate.py --verbose --scenario extreme_poses --checkpoint "$ck" --output "$sc/extreme_roboduet" 2>&1 | tee "$lg/extreme_roboduet.log" | q 20
    timeout 120 python3 evaluate.py --verbose --scenario extreme_poses --baseline fb_ik --checkpoint "$ck" $thr --output "$sc/extreme_fb_ik" 2>&1 | tee "$lg/extreme_fb_ik.log" | q 20
  fi
  if [[ "$parts" == *" transfer "* ]]; then
    timeout 120 python3 evaluate.py --verbose --scenario height_transfer --checkpoint "$ck" --output "$sc/transfer_roboduet" 2>&1 | tee "$lg/transfer_roboduet.log" | q 6
    for b in fb_ik afb_id; do
      timeout 120 python3 evaluate.py --verbose --scenario height_transfer --baseline $b --checkpoint "$ck" $thr --output "$sc/transfer_$b" 2>&1 | tee "$lg/transfer_$b.log" | q 6
    done
  fi
  [ -d "$sc" ] && tar -czf "$OUT/scenarios.tar.gz" -C "$sc" . && echo "scenarios: $OUT/scenarios.tar.gz"
  for f in "$lg"/*.log; do  # --verbose: Warp's module lines; a module compiled here missed the kernel cache
    [ -f "$f" ] && echo "$(basename "$f" .log): warp modules $(grep -c '^Module.*(cached)' "$f") cached, $(grep -c '^Module.*(compiled)' "$f") compiled"
  done
  tar -czf "$OUT/baseline_logs.tar.gz" -C "$lg" . && echo "logs: $OUT/baseline_logs.tar.gz"
fi
