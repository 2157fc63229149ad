#!/usr/bin/env bash
# The last bundle call's install in one line (the bundles: lab/device/rebundle.py, .device/t1..tN; calls 1..N-1 ran
# `mkdir -p /tmp/dw && cp .device/tK/* /tmp/dw/`): copy the last bundle beside the others, reassemble every wheel
# from its parts (name order: part.00, part.01, ...), install them all under /tmp/site, then the optional extra
# wheels (e.g. the viewer's, .device/viewer) over them with --upgrade, and check that what the work imports imports:
#   export CALL_T0=$(date +%s); bash lab/device/install_wheels.sh .device/t3 [.device/viewer] && \
#     bash lab/device/ab_chunk.sh ...   (or train_chunk.sh, gpu_session.sh: they source lab/device/gpu_env.sh)
# Environment: DW (/tmp/dw, where the bundles were copied), SITE (/tmp/site, the install target; gpu_env.sh puts it on
# PYTHONPATH). Exit 2 on a bad argument, 3 when an import fails (one error line each), before any work starts.
set -euo pipefail
cd "$(dirname "$0")/../.."
[ $# -ge 1 ] && [ $# -le 2 ] || { echo "usage: bash lab/device/install_wheels.sh LAST_BUNDLE [EXTRA_WHEELS]" >&2; exit 2; }
last=$1 extra=${2:-}
dw=${DW:-/tmp/dw} site=${SITE:-/tmp/site}
[ -d "$last" ] || { echo "error: $last: no such folder (the last bundle, e.g. .device/t3)" >&2; exit 2; }
if [ -n "$extra" ] && ! ls "$extra"/*.whl >/dev/null 2>&1; then
  echo "error: $extra: no wheels there" >&2
  exit 2
fi
mkdir -p "$dw"
cp "$last"/* "$dw"/
shopt -s nullglob
parts=("$dw"/*.part.*)
[ ${#parts[@]} -gt 0 ] || { echo "error: $dw holds no wheel parts (*.part.NN)" >&2; exit 2; }
for w in $(printf '%s\n' "${parts[@]}" | sed 's/\.part\.[0-9]*$//' | sort -u); do
  cat "$w".part.* > "$w.tmp" && mv "$w.tmp" "$w"
done
python3 -m pip install -q --no-index --no-deps --no-compile --target "$site" "$dw"/*.whl
modules="warp, newton, mujoco_warp, torch, duetwarp"
if [ -n "$extra" ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --upgrade --target "$site" "$extra"/*.whl
  case " $(ls "$extra") " in *viser-*) modules="$modules, viser" ;; esac
fi
source lab/device/gpu_env.sh
if ! out=$(python3 -c "import $modules; import warp; print('installed: warp', warp.__version__)" 2>&1); then
  echo "error: after the install, 'import $modules' failed: $(echo "$out" | tail -1)" >&2
  exit 3
fi
echo "$out" | tail -1
