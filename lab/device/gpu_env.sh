#!/usr/bin/env bash
# Source on the GPU machine after the wheel bundles are installed under /tmp/site (see
# ../shared/device/prepare-wheels.sh): makes the repo importable as the installed package would be.
export PYTHONPATH=/tmp/site:$PWD/.gpu_pkg
mkdir -p .gpu_pkg/duetwarp
rm -rf .gpu_pkg/duetwarp/*
for f in duetwarp/*; do ln -sfn "$PWD/$f" ".gpu_pkg/duetwarp/$(basename "$f")"; done
ln -sfn "$PWD/kernels" .gpu_pkg/duetwarp/kernels
ln -sfn "$PWD/robots" .gpu_pkg/duetwarp/robots
# A kernel cache built on the CPU machine (lab/device/prebuild_kernel_cache.py: sm_90 cubins of the training,
# evaluation and baseline modules), carried as .device/kcache.tar.xz: unpacked once, so the modules load instead
# of compiling on a fresh machine. Without it Warp compiles as before.
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-/tmp/wpcache}
if [ -f .device/kcache.tar.xz ] && [ ! -f "$WARP_CACHE_PATH/.from_kcache" ]; then
  mkdir -p "$WARP_CACHE_PATH" && tar -xJf .device/kcache.tar.xz -C "$WARP_CACHE_PATH" && touch "$WARP_CACHE_PATH/.from_kcache"
  echo "kernel cache: $(find "$WARP_CACHE_PATH" -name '*.cubin' | wc -l) prebuilt cubins in $WARP_CACHE_PATH"
fi
