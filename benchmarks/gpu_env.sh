#!/usr/bin/env bash
# Source on the GPU machine after the wheel bundles are installed under /tmp/site (see
# ../shared/device/prepare-wheels.sh): makes the repo importable as the installed package would be.
export PYTHONPATH=/tmp/site:$PWD/.gpu_pkg
mkdir -p .gpu_pkg/duetwarp
rm -rf .gpu_pkg/duetwarp/*
for f in duetwarp/*; do ln -sfn "$PWD/$f" ".gpu_pkg/duetwarp/$(basename "$f")"; done
ln -sfn "$PWD/kernels" .gpu_pkg/duetwarp/kernels
ln -sfn "$PWD/robots" .gpu_pkg/duetwarp/robots
