"""Build the CUDA kernel cache of a GPU call on this CPU-only machine, so a fresh GPU machine loads instead of compiles.

A fresh device machine has an empty Warp kernel cache: a cold train.py call spent ~170 s of a 600 s call outside
training (a warm evaluate.py process starts in ~41 s), much of it compiling Newton, MuJoCo-Warp and duetwarp
modules. Warp's NVRTC runs without a GPU, so this script runs short CPU versions of the GPU workloads (one stage-2
training iteration from the committed lean checkpoint with the FK arm input, a small evaluation, both baselines)
with a hook on ``Module.load``: every module Warp loads for the CPU is also compiled for ``sm_<arch>`` (cubin; H100
and H200 are sm_90) into the same cache, under the name the CUDA load looks for (module hash at the module's default
block_dim and at the block_dim the launch asks for, e.g. the env kernels' 64 or MuJoCo-Warp's tiled solver kernels).
The cubins and their .meta files are packed into one .tar.xz (2.3 MiB, 67 modules on 2026-12-20) to carry;
lab/device/gpu_env.sh unpacks it into ``$WARP_CACHE_PATH``. A module the GPU run builds differently (a CUDA-only
kernel or code path) is simply compiled there as before; train_chunk.sh logs how many modules were cached /
compiled, and which.

Warp picks cubin over PTX when the driver's CUDA version is older than its NVRTC (device driver 580 = CUDA 13.0,
warp 1.19's NVRTC 13.4: cubin). The cache holds only cubins, so on a newer driver it would be ignored (PTX names).

    python lab/device/prebuild_kernel_cache.py --out .device/kcache.tar.xz      # ~11 min on 2 cores

Then carry ".device/kcache.tar.xz" with the last bundle call. The modules the CPU cannot build under their CUDA
hash (MuJoCo-Warp picks other kernel variants on a CPU device: tile sizes, threads per group; 10 modules, 28 s of
compile in chunk 7 on an H200) are compiled on the first GPU call; train_chunk.sh then packs the GPU machine's
whole cache with ``--pack`` into $OUT/kcache.tar.xz, which replaces .device/kcache.tar.xz for the next machine:

    python lab/device/prebuild_kernel_cache.py --pack "$WARP_CACHE_PATH" --out "$OUT/kcache.tar.xz"

Same warp / newton / mujoco-warp versions on both
machines (the cache folder is named by warp's version; module hashes cover the kernel sources).
"""

from __future__ import annotations

import argparse
import os
import runpy
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

WORKLOADS: tuple[tuple[str, ...], ...] = (
    ("train.py", "--robot", "go1_arx5", "--num-envs", "8", "--device", "cpu", "--init-from",
     "checkpoints/training/lean.pt", "--arm-fk-orientation", "--max-iterations", "{next_iteration}", "--no-tensorboard",
     "--run-dir", "{tmp}/train"),
    ("evaluate.py", "--device", "cpu", "--samples", "8", "--num-envs", "8", "--checkpoint",
     "checkpoints/training/lean.pt", "--output", "{tmp}/eval"),
    ("evaluate.py", "--device", "cpu", "--samples", "8", "--num-envs", "8", "--baseline", "fb_ik", "--output",
     "{tmp}/fb_ik"),
    ("evaluate.py", "--device", "cpu", "--samples", "8", "--num-envs", "8", "--baseline", "afb_id", "--output",
     "{tmp}/afb_id"),
)
"""CPU stand-ins of the GPU calls (train_chunk.sh, its evaluation, gpu_session.sh baselines); {tmp}: a scratch dir,
{next_iteration}: one past the lean checkpoint's iteration (one training iteration, whatever chunk it is at)."""

LEAN = REPO / "checkpoints" / "training" / "lean.pt"
"""The committed training checkpoint the training workload continues."""


def workload_commands(tmp: str, lean: Path = LEAN) -> list[list[str]]:
    """WORKLOADS with {tmp} and {next_iteration} filled in from the lean checkpoint (CheckpointError if unreadable)."""
    from duetwarp.checkpoint import load_checkpoint

    iteration = int(load_checkpoint(lean)["iteration"])
    return [[w.format(tmp=tmp, next_iteration=iteration + 1) for w in work] for work in WORKLOADS]


CUDA_DEFAULT_BLOCK_DIM = 256
"""Block size a CUDA launch without ``block_dim`` resolves to (warp's ``_resolve_launch_block_dim``)."""


def install_hook(arch: int) -> dict[str, float]:
    """Make every CPU ``Module.load`` also compile the module for sm_<arch> (cubin) into the kernel cache, at the
    module's default block_dim and at the block_dim the same launch asks for on CUDA; returns live counters
    (compiled, seconds, failed) that an atexit line prints.

    A CPU launch resolves its block_dim to 1 before it loads the module, and a module's hash (so its cache name)
    depends on the block_dim, so launches like MuJoCo-Warp's ``block_dim=m.block_dim.<kernel>`` would miss a cache
    built at the default only. The hook notes the requested block_dim as warp resolves it and compiles that variant.
    """
    from warp._src import context as ctx

    original = ctx.Module.load
    original_resolve = ctx._resolve_launch_block_dim
    stats = {"compiled": 0, "seconds": 0.0, "failed": 0}
    requested: list[int | None] = [None]  # block_dim of the CPU launch being resolved, for the load that follows
    tried: set[tuple[str, int, bytes]] = set()  # (module, block_dim, hash) variants already compiled or refused

    def resolve(device, block_dim):  # noqa: ANN001, ANN202 - warp's own signature
        if device.is_cpu:
            requested[0] = int(block_dim) if block_dim is not None and int(block_dim) > 0 else None
        return original_resolve(device, block_dim)

    def load(self, device, block_dim=None, *args, **kwargs):  # noqa: ANN001, ANN202 - Warp's own signature
        result = original(self, device, block_dim, *args, **kwargs)
        if ctx.runtime.get_device(device).is_cpu:
            launch_dim, requested[0] = requested[0], None
            # block_dim 1 is the CPU's own (a CUDA launch without one resolves to 256), and a launch that asks
            # for 1 on the CPU asks for something else on CUDA: neither is a variant a GPU run loads
            dims = [d for d in dict.fromkeys((self.options["block_dim"], launch_dim or CUDA_DEFAULT_BLOCK_DIM))
                    if d > 1]
            t0 = time.perf_counter()
            for dim in dims:
                try:
                    key = (self.name, dim, self.get_module_hash(dim))  # also resolves the variant's options
                    if key in tried:
                        continue
                    tried.add(key)
                    stats["compiled"] += bool(self._compile(None, None, output_arch=arch, use_ptx=False,
                                                            options=self.resolved_options[dim]))
                except Exception as exc:  # a module NVRTC refuses is compiled on the GPU as before
                    stats["failed"] += 1
                    print(f"prebuild: sm_{arch} compile of {self.name} (block_dim {dim}) failed: {exc!r:.200}",
                          file=sys.stderr)
            stats["seconds"] += time.perf_counter() - t0
        return result

    ctx.Module.load = load
    ctx._resolve_launch_block_dim = resolve
    return stats


def pack(cache_root: Path, out: Path) -> int:
    """Write the .cubin and .meta files under cache_root (WARP_CACHE_PATH) to out (.tar.xz, paths relative to
    cache_root, i.e. starting with warp's version); returns the number of cubins."""
    files = sorted(p for p in cache_root.rglob("*") if p.suffix in (".cubin", ".meta"))
    cubins = sum(p.suffix == ".cubin" for p in files)
    if cubins == 0:
        raise SystemExit(f"error: no .cubin under {cache_root}: nothing was compiled for the GPU")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with tarfile.open(tmp, "w:xz") as tar:
        for p in files:
            tar.add(p, arcname=str(p.relative_to(cache_root)))
    tmp.replace(out)
    return cubins


def main(argv: list[str] | None = None) -> None:
    """CLI: run the workloads under the hook in a fresh kernel cache, then pack its cubins."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=REPO / ".device" / "kcache.tar.xz", help="the .tar.xz to write")
    ap.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100 / H200)")
    ap.add_argument("--pack", type=Path, metavar="CACHE_DIR",
                    help="only pack the cubins of an existing kernel cache (a GPU machine's $WARP_CACHE_PATH after a "
                         "run: the prebuilt modules plus those it compiled) into --out; no workloads, no warp import")
    ap.add_argument("--child", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.pack is not None:
        if not args.pack.is_dir():
            raise SystemExit(f"error: --pack {args.pack}: no such folder")
        n = pack(args.pack, args.out)
        print(f"{args.out}: {n} cubins from {args.pack}, {args.out.stat().st_size / 2**20:.1f} MiB")
        return
    if args.child:  # one workload, in this process, under the hook
        stats = install_hook(args.arch)
        import atexit

        atexit.register(lambda: print(f"prebuild: {stats['compiled']} modules compiled for sm_{args.arch} in "
                                      f"{stats['seconds']:.0f} s, {stats['failed']} failed", file=sys.stderr))
        sys.argv = args.child
        runpy.run_path(str(REPO / args.child[0]), run_name="__main__")
        return
    if not LEAN.is_file():
        raise SystemExit("error: checkpoints/training/lean.pt is missing (the training workload starts from it)")
    from duetwarp.learning.policy_io import CheckpointError

    with tempfile.TemporaryDirectory() as tmp:
        try:
            works = workload_commands(tmp)
        except CheckpointError as exc:
            raise SystemExit(f"error: {exc}") from None
        cache = Path(tmp) / "cache"
        env = {**os.environ, "WARP_CACHE_PATH": str(cache)}
        for work in works:
            cmd = [sys.executable, __file__, "--arch", str(args.arch), "--child", *work]
            t0 = time.perf_counter()
            r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
            tail = [ln for ln in r.stderr.splitlines() if ln.startswith("prebuild:")]
            print(f"{work[0]} {' '.join(work[1:4])}: rc {r.returncode}, {time.perf_counter() - t0:.0f} s; "
                  + "; ".join(tail))
            if r.returncode != 0:
                raise SystemExit(f"error: workload {' '.join(work)} failed:\n{r.stderr[-2000:]}")
        n = pack(cache, args.out)
    print(f"{args.out}: {n} cubins, {args.out.stat().st_size / 2**20:.1f} MiB; carry it with the last bundle call")


if __name__ == "__main__":
    main()
