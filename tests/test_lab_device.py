"""lab/device/ on the CPU: the GPU-call scripts (bundles, kernel cache, tree slimming, chunk landing, the chunked run's
progress table) on hand-made inputs and scratch repositories; none of them needs a GPU here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cli_harness import run_main, script

REPO = Path(__file__).resolve().parents[1]
DEVICE = REPO / "lab" / "device"
"""The GPU-call scripts."""


def test_rebundle_cuts_every_wheel_into_small_bundles_that_reassemble_exactly(tmp_path: Path) -> None:
    """lab/device/rebundle.py: wheels spread over b1..b2 in parts come back byte for byte when every new bundle is
    copied into one folder and the parts are concatenated in name order (the device's install loop), and no new
    bundle exceeds the limit."""
    rb = script("rebundle", DEVICE)
    rng = np.random.default_rng(0)
    data = {"a-1.0-py3-none-any.whl": rng.bytes(2500), "b-2.0-py3-none-any.whl": rng.bytes(700)}
    (tmp_path / "b1").mkdir()
    (tmp_path / "b2").mkdir()
    a = data["a-1.0-py3-none-any.whl"]
    (tmp_path / "b1" / "a-1.0-py3-none-any.whl.part.00").write_bytes(a[:1800])
    (tmp_path / "b2" / "a-1.0-py3-none-any.whl.part.01").write_bytes(a[1800:])
    (tmp_path / "b2" / "b-2.0-py3-none-any.whl.part.00").write_bytes(data["b-2.0-py3-none-any.whl"])
    folders = rb.rebundle(tmp_path, str(tmp_path / "c"), 1000)
    assert [f.name for f in folders] == ["c1", "c2", "c3", "c4"]  # 3200 bytes in bundles of <= 1000
    assert all(sum(p.stat().st_size for p in f.iterdir()) <= 1000 for f in folders)
    flat = tmp_path / "device"
    flat.mkdir()
    for f in folders:
        for p in f.iterdir():
            (flat / p.name).write_bytes(p.read_bytes())
    for wheel, want in data.items():
        got = b"".join(p.read_bytes() for p in sorted(flat.glob(f"{wheel}.part.*")))
        assert got == want


def test_rebundle_lzma_keeps_every_wheel_member_and_shrinks_it(tmp_path: Path) -> None:
    """rebundle --lzma: the recompressed wheel has the same members in the same order with the same bytes, dates and
    permissions, each LZMA-compressed, and is smaller than the deflated original for compressible contents."""
    import io
    import zipfile

    rb = script("rebundle", DEVICE)
    rng = np.random.default_rng(1)
    members = {"pkg/__init__.py": b"x = 1\n" * 400, "pkg/lib.so": bytes(rng.integers(0, 4, 60000, dtype=np.uint8)),
               "pkg-1.0.dist-info/RECORD": b"pkg/__init__.py,sha256=...,2400\n"}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for i, (name, data) in enumerate(members.items()):
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1 + i, 0, 0, 0))
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, data)
    wheel = buf.getvalue()
    out = rb.recompress_lzma(wheel)
    assert len(out) < len(wheel)
    with zipfile.ZipFile(io.BytesIO(wheel)) as a, zipfile.ZipFile(io.BytesIO(out)) as b:
        ia, ib = a.infolist(), b.infolist()
        assert [i.filename for i in ib] == list(members)
        for x, y in zip(ia, ib):
            assert y.compress_type == zipfile.ZIP_LZMA and b.read(y) == a.read(x)
            assert (y.date_time, y.external_attr) == (x.date_time, x.external_attr)


def test_rebundle_device_slim_leaves_out_unimported_wheels_and_members_and_their_record_lines(tmp_path: Path) -> None:
    """rebundle --device-slim: the usd-core wheel is left out, a kept wheel loses exactly the members under
    DEVICE_SLIM_MEMBERS and their RECORD lines, and every other member and RECORD line comes back byte for byte."""
    import io
    import zipfile

    rb = script("rebundle", DEVICE)
    keep = {"mujoco/__init__.py": b"from mujoco import _specs\n", "mujoco/libmujoco.so": bytes(range(256)) * 40}
    gone = {"mujoco/experimental/studio/web.wasm": b"w" * 5000, "mujoco/experimental/__init__.py": b"\n"}
    record = "".join(f"{n},sha256=x,{len(d)}\n" for n, d in {**keep, **gone}.items()) + "mujoco-3.dist-info/RECORD,,\n"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in {**keep, **gone, "mujoco-3.dist-info/RECORD": record.encode()}.items():
            z.writestr(name, data)
    (tmp_path / "b1").mkdir()
    (tmp_path / "b1" / "mujoco-3-cp312-none-any.whl.part.00").write_bytes(buf.getvalue())
    (tmp_path / "b1" / "usd_core-26.8-cp312-none-any.whl.part.00").write_bytes(b"usd" * 100)
    folders = rb.rebundle(tmp_path, str(tmp_path / "s"), 10**6, slim=True)
    names = [p.name for f in folders for p in f.iterdir()]
    assert names == ["mujoco-3-cp312-none-any.whl.part.00"]
    with zipfile.ZipFile(folders[0] / names[0]) as z:
        assert z.namelist() == [*keep, "mujoco-3.dist-info/RECORD"]
        assert all(z.read(n) == d for n, d in keep.items())
        lines = z.read("mujoco-3.dist-info/RECORD").decode().splitlines()
    assert lines == [f"{n},sha256=x,{len(d)}" for n, d in keep.items()] + ["mujoco-3.dist-info/RECORD,,"]
    plain = rb.rebundle(tmp_path, str(tmp_path / "p"), 10**6)  # without --device-slim nothing is left out
    assert sorted(p.name for f in plain for p in f.iterdir()) == [
        "mujoco-3-cp312-none-any.whl.part.00", "usd_core-26.8-cp312-none-any.whl.part.00"]


def test_training_progress_table_from_hand_made_chunks(tmp_path: Path, capsys) -> None:
    """lab/device/training_progress.py: one row per chunk folder holding both files, sorted by name, values read
    from each mode's [mean, spread] pair; a metric missing from an older eval.json is a blank cell, not an error;
    the paper row carries the paper's D; an empty folder is one error line."""
    tp = script("training_progress", DEVICE)
    metrics = ("D", "zeta", "theta", "success", "survival", "workspace", "vx", "vy", "wz", "self_collision")

    def chunk(name: str, iteration: int, scale: float, drop: tuple[str, ...] = (), newer: bool = False) -> None:
        d = tmp_path / name
        (d / "eval").mkdir(parents=True)
        prog = {"iteration": iteration, "stage": 2, "env_steps": iteration * 1e5, "train_seconds": iteration * 0.3,
                "device": "cpu"}
        (d / "progress.json").write_text(json.dumps({**prog, "gpu_share": 1 / 3} if newer else prog))
        modes = {m: {k: [scale * (i + 1) + (m == "move"), 0.0] for i, k in enumerate(metrics) if k not in drop}
                 for m in ("still", "move")}
        ev = {"results": {"default": {"modes": modes}}}
        (d / "eval" / "eval.json").write_text(json.dumps({**ev, "config": {"samples": 4096}} if newer else ev))

    chunk("chunk02", 2000, 0.2, newer=True)
    chunk("chunk01", 1000, 0.1, drop=("theta", "success"))
    (tmp_path / "chunk03").mkdir()  # no files: skipped
    rows = tp.read_chunks(tmp_path)
    assert [r["chunk"] for r in rows] == ["chunk01", "chunk02"]
    assert rows[1]["D_still"] == pytest.approx(0.2) and rows[1]["D_move"] == pytest.approx(1.2)
    assert rows[1]["theta_move"] == pytest.approx(0.6 + 1.0) and rows[1]["success_still"] == pytest.approx(0.8)
    assert rows[0]["theta_still"] != rows[0]["theta_still"]  # NaN: that eval.json predates the column
    md = tp.markdown(rows).splitlines()
    head = md[0].split(" | ")
    c1, c2 = md[2].split(" | "), md[3].split(" | ")
    assert c1[head.index("θ still [rad]")] == "" and c2[head.index("θ still [rad]")] == "0.600"
    assert c2[head.index("succ. move [%]")] == "1.800"
    assert c2[head.index("self-coll. move [%]")] == "3.000"  # beside D and ζ, which average the samples without it
    # the GPU share and the evaluation's sample count where the chunk's files have them, blank where they predate them
    assert c2[head.index("GPU share")] == "0.33" and c2[head.index("eval samples")] == "4,096"
    assert c1[head.index("GPU share")] == "" and c1[head.index("eval samples")] == ""
    assert md[-1].startswith("| paper (RoboDuet) |") and "0.111" in md[-1]
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, errs, _ = run_main(tp.main, [str(empty)], capsys)
    assert rc == 2 and len(errs) == 1 and "no chunk folder" in errs[0]


def test_training_progress_trend_lines(tmp_path: Path, capsys) -> None:
    """The trend table of training_progress.py, in env-steps: on chunks whose zeta falls exactly linearly (1 - 1e-4
    per M env-steps) the slope is -0.01 per 100 M with zero residual, the value at the paper's budget (4,915 M) and
    the env-steps that meet the paper's zeta are the line's (hand-computed); the last chunk has 4x the envs, so its
    iteration says nothing about its samples and a line in iteration would be bent: the fit is by env-steps; a D
    that rises never meets the paper's (–), also when it is below the paper's and rises to it; the table gives each
    chunk's env count; progress.md carries the default spans (last 3, last 7); a --fit naming a missing chunk is one
    error line, rc 2."""
    tp = script("training_progress", DEVICE)
    assert tp.PAPER_BUDGET_M == pytest.approx(4915.2)
    for n, (it, steps_m, envs) in enumerate(((1000, 100, 4096), (1200, 120, 4096), (1500, 150, 4096),
                                              (1550, 170, 16384)), start=1):
        d = tmp_path / f"chunk{n:02d}"
        (d / "eval").mkdir(parents=True)
        (d / "progress.json").write_text(json.dumps({"iteration": it, "stage": 2, "env_steps": steps_m * 1e6,
                                                     "train_seconds": it * 0.3, "device": "cpu", "num_envs": envs}))
        modes = {m: {"zeta": [1.0 - 1e-4 * steps_m, 0.0], "D": [0.12 + 1e-5 * steps_m, 0.0]} for m in ("still", "move")}
        (d / "eval" / "eval.json").write_text(json.dumps({"results": {"default": {"modes": modes}}}))
    rows = tp.read_chunks(tmp_path)
    paper_zeta = tp.paper_row()["zeta_still"]
    t = tp.trend(rows, "zeta_still", 4915.2, paper_zeta)
    assert t["slope_per_100m"] == pytest.approx(-0.01) and t["rms"] == pytest.approx(0.0, abs=1e-12)
    assert t["at_end"] == pytest.approx(1.0 - 0.49152) and t["reach"] == pytest.approx((1.0 - paper_zeta) / 1e-4)
    d = tp.trend(rows, "D_still", 4915.2, tp.paper_row()["D_still"])
    assert d["slope_per_100m"] == pytest.approx(0.001) and d["reach"] != d["reach"]  # rising: never
    # an error already below the paper's that rises meets the paper's value by getting worse: not a "reach"
    worse = tp.trend(rows, "D_still", 4915.2, 0.123)  # the line (0.1217 at the last chunk) gets there at 300 M
    assert worse["slope_per_100m"] == pytest.approx(0.001) and worse["reach"] != worse["reach"]
    one = tp.trend(rows[:1], "zeta_still", 4915.2, paper_zeta)  # one chunk: no line, the same keys, all NaN
    assert one.keys() == t.keys() and all(v != v for v in one.values())
    assert tp.default_spans(rows) == [("chunk02", "chunk04"), ("chunk01", "chunk04")]
    rc, _, _ = run_main(tp.main, [str(tmp_path), "--fit", "chunk02:chunk04"], capsys)
    text = (tmp_path / "progress.md").read_text()
    assert rc == 0 and "| chunk02-chunk04 | 120-170 | zeta_still | -0.0100 | 0.0000 | 0.508 |" in text
    assert "| chunk02-chunk04 | 120-170 | D_still | +0.0010 |" in text and text.count("chunk02-chunk04") == 4
    assert "| chunk04 | cpu | 16384 | 1550 | 2 | 170 |" in text and "| paper (RoboDuet) | | 4096 | 50000 |" in text
    rc, errs, _ = run_main(tp.main, [str(tmp_path), "--fit", "chunk01:chunk09"], capsys)
    assert rc == 2 and len(errs) == 1 and "no chunk chunk09" in errs[0]


_KCACHE_CHILD = r'''
import sys, importlib.util
from pathlib import Path
sys.path.insert(0, sys.argv[1])
spec = importlib.util.spec_from_file_location("prebuild", sys.argv[2]); pb = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pb)
stats = pb.install_hook(90)
import warp as wp
import kc_probe_module as m
import kc_probe_module3 as m3
a = wp.zeros(4, dtype=float, device="cpu")
wp.launch(m.twice, dim=4, inputs=[a], device="cpu")
mod = m.twice.module
cubin = Path(wp.config.kernel_cache_dir) / mod.get_module_identifier() / mod._get_compile_output_name(None, 90, use_ptx=False)
# a launch that asks for another block size: on the CPU it runs at block_dim 1, on CUDA it loads the 64 variant
wp.launch(m3.thrice, dim=4, inputs=[a], device="cpu", block_dim=64)
mod3 = m3.thrice.module
cubin64 = (Path(wp.config.kernel_cache_dir) / mod3.get_module_identifier(block_dim=64)
           / mod3._get_compile_output_name(None, 90, use_ptx=False, block_dim=64))
print(stats["compiled"], stats["failed"], cubin, cubin64)
'''


def test_prebuilt_kernel_cache_holds_the_cubin_a_cuda_load_looks_for(tmp_path: Path) -> None:
    """A module loaded on the CPU under the hook gets an sm_90 cubin (an ELF with its kernel) at the cache path that
    Warp's CUDA load of the same module uses; pack() keeps only cubins and metas, under warp's version folder."""
    import warp
    from warp._src import context

    warp.init()
    if 90 not in (context.runtime.nvrtc_supported_archs or ()):
        pytest.skip("this warp build has no NVRTC for sm_90")
    pb = script("prebuild_kernel_cache", DEVICE)
    (tmp_path / "kc_probe_module.py").write_text(
        "import warp as wp\n\n@wp.kernel\ndef twice(a: wp.array(dtype=float)):\n    i = wp.tid()\n"
        "    a[i] = 2.0 * a[i] + 1.0\n")
    (tmp_path / "kc_probe_module3.py").write_text(
        "import warp as wp\n\n@wp.kernel\ndef thrice(a: wp.array(dtype=float)):\n    i = wp.tid()\n"
        "    a[i] = 3.0 * a[i]\n")
    cache = tmp_path / "cache"
    r = subprocess.run([sys.executable, "-c", _KCACHE_CHILD, str(tmp_path), str(pb.__file__)], capture_output=True,
                       text=True, env={**__import__("os").environ, "WARP_CACHE_PATH": str(cache)}, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    compiled, failed, path, path64 = r.stdout.split()[-4:]
    cubin, cubin64 = Path(path), Path(path64)
    assert (compiled, failed) == ("3", "0")  # twice at 256; thrice at its default 256 and at the launch's 64
    assert cubin64.is_file() and cubin64.parent != cubin.parent and b"thrice" in cubin64.read_bytes()
    assert len(list(cache.rglob("*.cubin"))) == 3
    assert cubin.is_file() and cubin.name.endswith(".sm90.cubin") and cubin.is_relative_to(cache)
    blob = cubin.read_bytes()
    assert blob[:4] == b"\x7fELF" and b"twice" in blob  # CUDA ELF with the kernel's symbol
    assert (cubin.parent / (cubin.parent.name + ".meta")).is_file()
    out = tmp_path / "k.tar.xz"
    assert pb.pack(cache, out) == 3
    import tarfile

    names = tarfile.open(out).getnames()
    assert names and all(n.endswith((".cubin", ".meta")) for n in names)
    assert str(cubin.relative_to(cache)) in names and all(n.startswith(warp.config.version + "/") for n in names)
    with pytest.raises(SystemExit, match="no .cubin"):
        pb.pack(tmp_path / "kc_empty", tmp_path / "e.tar.xz")


def test_prebuild_training_workload_runs_one_iteration_past_the_committed_lean_checkpoint(tmp_path: Path) -> None:
    """The kernel-cache training workload must train (a --max-iterations at or below the checkpoint's iteration
    trains nothing and leaves the training modules out of the cache): it stops one past the lean iteration."""
    import torch

    pb = script("prebuild_kernel_cache", DEVICE)
    lean = REPO / "checkpoints" / "training" / "lean.pt"
    expected = int(torch.load(lean, map_location="cpu", weights_only=False)["iteration"]) + 1
    train = next(c for c in pb.workload_commands(str(tmp_path)) if c[0] == "train.py")
    assert train[train.index("--max-iterations") + 1] == str(expected)
    assert train[train.index("--init-from") + 1] == "checkpoints/training/lean.pt"
    assert all("{" not in w for c in pb.workload_commands(str(tmp_path)) for w in c)


def test_land_chunk_lands_a_hand_made_chunk_output(tmp_path: Path) -> None:
    """lab/device/land_chunk.sh on a fake train_chunk.sh output: the lean checkpoint (to .device/training/, not to the
    committed checkpoints/), logs, eval files and kernel cache go to their places (writable), only metrics rows past the last landed iteration are appended, the progress
    table gains the chunk; landing the same chunk name again, or a folder without lean.pt, is one error line, rc 2.
    Another run's metrics (rows differing at landed iterations: the other A/B arm) or a gap are refused with nothing
    changed; LAND_SIDE=1 lands such a run beside the main one without touching its metrics or checkpoint."""
    import gzip
    import shutil

    repo = tmp_path / "repo"
    res = repo / "benchmarks" / "results" / "training_go1_arx5_2026-12-16"
    res.mkdir(parents=True)
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "training_progress.py", repo / "lab" / "device")
    with gzip.open(res / "metrics.jsonl.gz", "wt") as f:
        f.writelines(json.dumps({"iteration": i, "loss": i}) + "\n" for i in (1, 2, 3))
    src = tmp_path / "files_at"
    (src / "eval").mkdir(parents=True)
    (src / "lean.pt").write_bytes(b"lean-bytes")
    (src / "kcache.tar.xz").write_bytes(b"cache-bytes")
    (src / "train.log").write_text("log\n")
    # a resumed run's file repeats the landed rows (2, 3) exactly, then continues; its row 6 is past the lean
    # checkpoint's iteration 5 (the run was killed after its last save) and must not be landed
    (src / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i, "loss": i if i <= 3 else 10 * i}) + "\n"
                                               for i in (2, 3, 4, 5, 6)))
    (src / "progress.json").write_text(json.dumps({"iteration": 5, "stage": 2, "env_steps": 5e5, "train_seconds": 60.0,
                                                   "device": "cpu"}))
    modes = {m: {k: [0.5, 0.0] for k in ("D", "zeta", "survival", "workspace")} for m in ("still", "move")}
    (src / "eval" / "eval.json").write_text(json.dumps({"results": {"default": {"modes": modes}}}))
    for p in src.rglob("*"):
        p.chmod(0o555 if p.is_dir() else 0o444)  # the device tool's files are read-only
    script_path = DEVICE / "land_chunk.sh"
    env = {**os.environ, "LAND_REPO": str(repo), "LAND_PYTHON": sys.executable}

    def land(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(script_path), *args], capture_output=True, text=True, env=env, timeout=120)

    r = land(str(src), "chunk01")
    assert r.returncode == 0, r.stderr
    assert (repo / ".device" / "training" / "lean.pt").read_bytes() == b"lean-bytes"
    assert not (repo / "checkpoints").exists()  # the committed checkpoint changes only with a shipped policy
    assert (repo / ".device" / "kcache.tar.xz").read_bytes() == b"cache-bytes"
    assert (res / "chunk01" / "train.log").read_text() == "log\n"
    assert os.access(res / "chunk01" / "eval" / "eval.json", os.W_OK)
    rows = [json.loads(ln) for ln in gzip.open(res / "metrics.jsonl.gz", "rt")]
    assert [(x["iteration"], x["loss"]) for x in rows] == [(1, 1), (2, 2), (3, 3), (4, 40), (5, 50)]
    assert "1 past the checkpoint's iteration 5 left out" in r.stdout
    assert "| chunk01 |" in (res / "progress.md").read_text()
    again = land(str(src), "chunk01")
    assert again.returncode == 2 and again.stderr.count("\n") == 1 and "exists already" in again.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = land(str(empty), "chunk02")
    assert bad.returncode == 2 and "lean.pt is missing" in bad.stderr and not (res / "chunk02").exists()

    def other_run(folder: str, iterations: tuple[int, ...], lean: bytes, upto: int | None = None) -> Path:
        """A chunk output whose metrics rows are at `iterations` and whose lean checkpoint is at `upto` (the last)."""
        o = tmp_path / folder
        o.mkdir()
        (o / "lean.pt").write_bytes(lean)
        (o / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i, "loss": -i}) + "\n" for i in iterations))
        progress = json.loads((src / "progress.json").read_text())
        (o / "progress.json").write_text(json.dumps({**progress, "iteration": upto or iterations[-1]}))
        return o

    before = (res / "metrics.jsonl.gz").read_bytes()
    arm_b = other_run("arm_b", (4, 5, 6), b"arm-b", upto=5)  # the other arm: continues iteration 3 too, other values
    refused = land(str(arm_b), "chunk02")
    assert refused.returncode != 0 and "another run" in refused.stderr and "LAND_SIDE=1" in refused.stderr
    assert (res / "metrics.jsonl.gz").read_bytes() == before and not (res / "chunk02").exists()
    assert (repo / ".device" / "training" / "lean.pt").read_bytes() == b"lean-bytes"
    gap = land(str(other_run("gap", (8, 9), b"gap")), "chunk03")
    assert gap.returncode != 0 and "a gap" in gap.stderr and (res / "metrics.jsonl.gz").read_bytes() == before
    env["LAND_SIDE"] = "1"
    side = land(str(arm_b), "ab_b")
    assert side.returncode == 0, side.stderr
    assert (res / "metrics.jsonl.gz").read_bytes() == before
    assert (repo / ".device" / "training" / "lean.pt").read_bytes() == b"lean-bytes"
    assert (repo / ".device" / "side_runs" / "ab_b.lean.pt").read_bytes() == b"arm-b"
    side_rows = [json.loads(ln) for ln in gzip.open(res / "side_runs" / "ab_b" / "metrics.jsonl.gz", "rt")]
    assert [x["iteration"] for x in side_rows] == [4, 5]  # its progress.json says iteration 5 too
    assert "ab_b" not in (res / "progress.md").read_text()


def test_land_chunk_starts_a_new_run_on_a_metrics_grid(tmp_path: Path) -> None:
    """LAND_RUN + LAND_NEW=1 start a new run folder with LAND_METRICS_EVERY: only rows on that grid are landed, the
    grid is remembered (landing.json) for the next chunk, whose continuation must start one grid step on; an eval file
    above 1 MiB goes to .device/eval/ instead of the committed folder; LAND_NEW=1 on an existing folder is refused,
    and a refused new run leaves no folder behind."""
    import gzip
    import shutil

    repo = tmp_path / "repo"
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "training_progress.py", repo / "lab" / "device")
    run = "benchmarks/results/training_new"
    res = repo / run
    modes = {m: {k: [0.5, 0.0] for k in ("D", "zeta", "survival", "workspace")} for m in ("still", "move")}

    def chunk(folder: str, its: range, upto: int, big: bool = False) -> Path:
        o = tmp_path / folder
        (o / "eval").mkdir(parents=True)
        (o / "lean.pt").write_bytes(folder.encode())
        (o / "metrics.jsonl").write_text("".join(json.dumps({"iteration": i, "loss": i}) + "\n" for i in its))
        (o / "progress.json").write_text(json.dumps({"iteration": upto, "stage": 2, "env_steps": 1e5 * upto,
                                                     "train_seconds": 1.0 * upto, "device": "cpu"}))
        (o / "eval" / "eval.json").write_text(json.dumps({"results": {"default": {"modes": modes}}}))
        if big:
            (o / "eval" / "samples_go1_arx5_still.npz").write_bytes(b"\0" * (1024 * 1024 + 1))
        return o

    env = {**os.environ, "LAND_REPO": str(repo), "LAND_PYTHON": sys.executable, "LAND_RUN": run}

    def land(src: Path, name: str, **extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", str(DEVICE / "land_chunk.sh"), str(src), name], capture_output=True,
                              text=True, env={**env, **extra}, timeout=120)

    no_run = land(chunk("c0", range(1, 4), 3), "chunk01")
    assert no_run.returncode == 2 and "LAND_NEW=1" in no_run.stderr and not res.exists()
    bad = tmp_path / "bad"
    shutil.copytree(tmp_path / "c0", bad)
    (bad / "metrics.jsonl").write_text("not json\n")
    refused = land(bad, "chunk01", LAND_NEW="1", LAND_METRICS_EVERY="5")
    assert refused.returncode != 0 and not res.exists()
    r = land(chunk("c1", range(601, 613), 612, big=True), "chunk01", LAND_NEW="1", LAND_METRICS_EVERY="5")
    assert r.returncode == 0, r.stderr
    assert json.loads((res / "landing.json").read_text()) == {"metrics_every": 5}
    assert [x["iteration"] for x in map(json.loads, gzip.open(res / "metrics.jsonl.gz", "rt"))] == [605, 610]
    assert not (res / "chunk01" / "eval" / "samples_go1_arx5_still.npz").exists()
    assert (repo / ".device" / "eval" / "training_new" / "chunk01" / "samples_go1_arx5_still.npz").stat().st_size > 2**20
    assert (res / "chunk01" / "eval" / "eval.json").is_file() and "| chunk01 |" in (res / "progress.md").read_text()
    # the next chunk (a resumed run: its file repeats the landed rows) lands on the same grid without the env var
    r2 = land(chunk("c2", range(601, 626), 624), "chunk02")
    assert r2.returncode == 0, r2.stderr
    assert [x["iteration"] for x in map(json.loads, gzip.open(res / "metrics.jsonl.gz", "rt"))] == [605, 610, 615,
                                                                                                    620]
    assert (repo / ".device" / "training" / "lean.pt").read_bytes() == b"c2"
    gap = land(chunk("c3", range(640, 650), 649), "chunk03")
    assert gap.returncode != 0 and "a gap" in gap.stderr and not (res / "chunk03").exists()
    again = land(chunk("c4", range(1, 4), 3), "chunk09", LAND_NEW="1")
    assert again.returncode == 2 and "exists already" in again.stderr


def test_prebuild_pack_only_packs_an_existing_cache_without_workloads(tmp_path: Path, capsys) -> None:
    """--pack CACHE_DIR (a GPU machine's cache after a run) packs its cubins and metas, not its CUDA sources, under
    their relative paths; a missing folder, or one without cubins, is an error, not an empty archive."""
    import tarfile

    pb = script("prebuild_kernel_cache", DEVICE)
    mod = tmp_path / "cache" / "1.19.0" / "wp_mod_abc123"
    mod.mkdir(parents=True)
    for name, data in (("wp_mod_abc123.sm90.cubin", b"\x7fELF-a"), ("wp_mod_abc123.meta", b"{}"),
                       ("wp_mod_abc123.cu", b"// source")):
        (mod / name).write_bytes(data)
    out = tmp_path / "out" / "kcache.tar.xz"
    pb.main(["--pack", str(tmp_path / "cache"), "--out", str(out)])
    assert "1 cubins" in capsys.readouterr().out
    with tarfile.open(out) as tar:
        assert sorted(tar.getnames()) == ["1.19.0/wp_mod_abc123/wp_mod_abc123.meta",
                                          "1.19.0/wp_mod_abc123/wp_mod_abc123.sm90.cubin"]
        assert tar.extractfile("1.19.0/wp_mod_abc123/wp_mod_abc123.sm90.cubin").read() == b"\x7fELF-a"
    with pytest.raises(SystemExit, match="no such folder"):
        pb.main(["--pack", str(tmp_path / "nope"), "--out", str(out)])
    (mod / "wp_mod_abc123.sm90.cubin").unlink()
    with pytest.raises(SystemExit, match="no .cubin"):
        pb.main(["--pack", str(tmp_path / "cache"), "--out", str(tmp_path / "e.tar.xz")])


def test_device_tree_slim_survives_commit_all_and_restore_brings_back_only_missing(tmp_path: Path) -> None:
    """lab/device/device_tree.sh in a scratch git repository: slim removes the committed result archives (not other
    files), a `git commit -a` made while slim does not record them as deleted, restore brings back the missing ones
    from HEAD and leaves a present one's uncommitted content alone; slim refuses while an archive has uncommitted
    changes; size counts the tree plus the carried paths against 64 MiB."""
    import shutil

    repo = tmp_path / "repo"
    (repo / "benchmarks" / "results" / "run").mkdir(parents=True)
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "device_tree.sh", repo / "lab" / "device")
    arch = {"benchmarks/results/run/metrics.jsonl.gz": b"m" * 1000, "benchmarks/results/run/s.npz": b"n" * 500,
            "benchmarks/results/run/metrics.jsonl": b"{}\n", "benchmarks/results/run/policy.pt": b"p" * 300}
    keep = {"benchmarks/results/run/table.md": b"| a |\n", "README.md": b"readme\n",
            "checkpoints/training/lean.pt": b"s" * 200}  # the shipped training checkpoint: kept unless SLIM_SHIPPED=1
    for rel, data in {**arch, **keep}.items():
        (repo / rel).parent.mkdir(parents=True, exist_ok=True)
        (repo / rel).write_bytes(data)

    def sh(*args: str, check: bool = True) -> subprocess.CompletedProcess:
        r = subprocess.run(list(args), cwd=repo, capture_output=True, text=True, timeout=60)
        assert not check or r.returncode == 0, r.stderr
        return r

    git = ("git", "-c", "user.name=t", "-c", "user.email=t@t")
    sh("git", "init", "-q")
    sh("git", "add", "-A")
    sh(*git, "commit", "-qm", "init")
    tool = ("bash", "lab/device/device_tree.sh")
    assert "slimmed: 4" in sh(*tool, "slim").stdout
    assert not any((repo / rel).exists() for rel in arch) and all((repo / rel).exists() for rel in keep)
    (repo / "README.md").write_bytes(b"changed\n")
    sh(*git, "commit", "-qam", "doc only")
    assert sh("git", "show", "--name-status", "--format=", "HEAD").stdout.split() == ["M", "README.md"]
    assert sh("git", "ls-files").stdout.split().count("benchmarks/results/run/s.npz") == 1
    (repo / "benchmarks/results/run/s.npz").write_bytes(b"new rows")  # e.g. landed after a partial restore
    assert "restored: 3" in sh(*tool, "restore").stdout
    assert (repo / "benchmarks/results/run/metrics.jsonl.gz").read_bytes() == arch["benchmarks/results/run/metrics.jsonl.gz"]
    assert (repo / "benchmarks/results/run/s.npz").read_bytes() == b"new rows"
    assert sh("git", "status", "--short").stdout.split() == ["M", "benchmarks/results/run/s.npz"]
    refused = sh(*tool, "slim", check=False)
    assert refused.returncode == 1 and "uncommitted changes" in refused.stderr
    assert (repo / "benchmarks/results/run/s.npz").exists()
    big = tmp_path / "carry.bin"
    big.write_bytes(b"\0" * (65 * 2**20))
    over = sh(*tool, "size", str(big), check=False)
    assert over.returncode == 1 and "over 64 MiB" in over.stderr
    assert "of 64" in sh(*tool, "size").stdout
    (repo / "benchmarks/results/run/s.npz").write_bytes(arch["benchmarks/results/run/s.npz"])
    r = subprocess.run(["bash", "lab/device/device_tree.sh", "slim"], cwd=repo, capture_output=True, text=True,
                       timeout=60, env={**os.environ, "SLIM_SHIPPED": "1"})
    assert r.returncode == 0 and "slimmed: 5" in r.stdout and not (repo / "checkpoints/training/lean.pt").exists()
    assert "restored: 5" in sh(*tool, "restore").stdout and (repo / "checkpoints/training/lean.pt").read_bytes() == b"s" * 200


def test_install_wheels_reassembles_installs_and_checks_imports(tmp_path: Path) -> None:
    """lab/device/install_wheels.sh with a stand-in python3: the last bundle joins the parts the earlier calls copied,
    every wheel comes back byte for byte (parts in name order), pip installs them all under SITE with --no-index
    --no-deps, the extra wheels after them with --upgrade, and the import check names viser when the extra holds it;
    a failing import is exit 3 with one error line, a missing bundle exit 2."""
    import shutil

    repo = tmp_path / "repo"
    (repo / "lab" / "device").mkdir(parents=True)
    for f in ("install_wheels.sh", "gpu_env.sh"):
        shutil.copy(DEVICE / f, repo / "lab" / "device")
    for d in ("duetwarp", "kernels", "robots"):
        (repo / d).mkdir()
    rng = np.random.default_rng(1)
    a, b = rng.bytes(3000), rng.bytes(500)
    dw, last, extra = tmp_path / "dw", tmp_path / "t3", tmp_path / "viewer"
    for d in (dw, last, extra):
        d.mkdir()
    (dw / "a-1.0-py3-none-any.whl.part.00").write_bytes(a[:1000])  # copied by call 1
    (dw / "a-1.0-py3-none-any.whl.part.01").write_bytes(a[1000:2000])  # call 2
    (last / "a-1.0-py3-none-any.whl.part.02").write_bytes(a[2000:])
    (last / "b-2.0-py3-none-any.whl.part.00").write_bytes(b)
    (extra / "viser-1.1.1-py3-none-any.whl").write_bytes(b"v")
    fake = tmp_path / "bin"
    fake.mkdir()
    log = tmp_path / "calls.log"
    (fake / "python3").write_text(f'#!/usr/bin/env bash\necho "$*" >> {log}\n'
                                  'if [ "$1" = -c ]; then echo "installed: warp 9.9"; exit "${FAKE_IMPORT_RC:-0}"; fi\n')
    (fake / "python3").chmod(0o755)
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "DW": str(dw), "SITE": str(tmp_path / "site"),
           "WARP_CACHE_PATH": str(tmp_path / "wpcache")}
    cmd = ["bash", str(repo / "lab" / "device" / "install_wheels.sh"), str(last), str(extra)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert (dw / "a-1.0-py3-none-any.whl").read_bytes() == a and (dw / "b-2.0-py3-none-any.whl").read_bytes() == b
    calls = log.read_text().splitlines()
    assert calls[0].startswith(f"-m pip install -q --no-index --no-deps --no-compile --target {tmp_path / 'site'} ")
    assert calls[0].endswith(f"{dw}/a-1.0-py3-none-any.whl {dw}/b-2.0-py3-none-any.whl")
    assert "--upgrade" in calls[1] and calls[1].endswith(f"{extra}/viser-1.1.1-py3-none-any.whl")
    assert calls[2].startswith("-c import warp, newton, mujoco_warp, torch, duetwarp, viser;")
    assert "installed: warp 9.9" in r.stdout
    failed = subprocess.run(cmd[:3], capture_output=True, text=True, env={**env, "FAKE_IMPORT_RC": "1"}, timeout=60)
    err = [ln for ln in failed.stderr.splitlines() if ln.startswith("error")]
    assert failed.returncode == 3 and len(err) == 1 and "viser" not in err[0]
    missing = subprocess.run([*cmd[:2], str(tmp_path / "t9")], capture_output=True, text=True, env=env, timeout=60)
    assert missing.returncode == 2 and "no such folder" in missing.stderr


def test_ab_chunk_passes_per_arm_settings_and_ab_unpack_makes_chunk_folders(tmp_path: Path) -> None:
    """lab/device/ab_chunk.sh with a stand-in train_chunk.sh: each arm runs with its own TRAIN_FLAGS and, where given,
    its own INIT / INIT_LOCO / EVAL_FLAGS (the common ones otherwise) and GPU_SHARE 1 / arms; its lean checkpoint comes back as <arm>.lean.pt
    beside <arm>.tar.gz of the rest; a bad arm name is refused before anything runs. lab/device/ab_unpack.sh turns
    the files into DEST/<arm>/<chunk>/ with lean.pt, and refuses to unpack over an existing chunk folder."""
    import shutil
    import tarfile

    repo = tmp_path / "repo"
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "ab_chunk.sh", repo / "lab" / "device")
    (repo / "lab" / "device" / "train_chunk.sh").write_text(
        '#!/usr/bin/env bash\nprintf "%s|%s|%s|%s|%s" "$TRAIN_FLAGS" "${INIT:-}" "${INIT_LOCO:-}" "${EVAL_FLAGS:-}" '
        '"${GPU_SHARE:-}" '
        '> "$OUT/settings.txt"\nprintf "lean of %s" "$RUN" > "$OUT/lean.pt"\n')
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "OUT": str(out), "AB_ARMS": "main abl", "INIT": "none", "INIT_LOCO": "prior.pt",
           "EVAL_FLAGS": "--per-sample", "AB_FLAGS_abl": "--recipe original --recipe-without x",
           "AB_INIT_main": ".device/training/lean.pt", "AB_EVAL_FLAGS_abl": "--seed 1"}
    r = subprocess.run(["bash", str(repo / "lab" / "device" / "ab_chunk.sh")], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    settings = {}
    for arm in ("main", "abl"):
        with tarfile.open(out / f"{arm}.tar.gz") as tar:
            settings[arm] = tar.extractfile("./settings.txt").read().decode()
            assert "./lean.pt" not in tar.getnames()
        assert (out / f"{arm}.lean.pt").read_text() == f"lean of /tmp/ab_{arm}"
    assert settings["main"] == "|.device/training/lean.pt|prior.pt|--per-sample|0.5000"  # two arms: half the GPU each
    assert settings["abl"] == "--recipe original --recipe-without x|none|prior.pt|--seed 1|0.5000"
    bad = subprocess.run(["bash", str(repo / "lab" / "device" / "ab_chunk.sh")], capture_output=True, text=True,
                         env={**env, "AB_ARMS": "ok no-dash", "OUT": str(tmp_path / "nope")}, timeout=60)
    assert bad.returncode == 2 and "no-dash" in bad.stderr
    dest = tmp_path / "ab"
    unpack = ["bash", str(DEVICE / "ab_unpack.sh"), str(out), str(dest), "c1"]
    u = subprocess.run(unpack, capture_output=True, text=True, timeout=60)
    assert u.returncode == 0, u.stderr
    assert (dest / "abl" / "c1" / "lean.pt").read_text() == "lean of /tmp/ab_abl"
    assert (dest / "main" / "c1" / "settings.txt").is_file()
    again = subprocess.run(unpack, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "exists already" in again.stderr


def test_ab_chunk_cuts_files_above_the_return_limit_and_ab_unpack_joins_them(tmp_path: Path) -> None:
    """A returned file may have at most 16 MiB (the unified variant's lean checkpoint has ~27 MB): ab_chunk.sh cuts
    every output file above AB_PART_BYTES into <file>.part<k>of<n> and keeps a copy of the call's files in
    /tmp/ab_files for a follow-up call; ab_unpack.sh joins the parts back byte for byte (also with the parts in two
    folders' worth of files put together) and refuses, before unpacking anything, when a part is missing."""
    import shutil

    repo = tmp_path / "repo"
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "ab_chunk.sh", repo / "lab" / "device")
    big = bytes(range(256)) * 40 + b"tail"  # 10,244 bytes: 3 parts of <= 4,096
    (tmp_path / "big.bin").write_bytes(big)
    (repo / "lab" / "device" / "train_chunk.sh").write_text(
        '#!/usr/bin/env bash\necho "$RUN" > "$OUT/settings.txt"\n'
        f'if [ "$RUN" = /tmp/ab_unified ]; then cp {tmp_path / "big.bin"} "$OUT/lean.pt"; '
        'else printf "small lean" > "$OUT/lean.pt"; fi\n')
    out = tmp_path / "out"
    out.mkdir()
    env = {**os.environ, "OUT": str(out), "AB_ARMS": "unified small", "AB_PART_BYTES": "4096"}
    r = subprocess.run(["bash", str(repo / "lab" / "device" / "ab_chunk.sh")], capture_output=True, text=True,
                       env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["small.lean.pt", "small.tar.gz", "unified.lean.pt.part1of3", "unified.lean.pt.part2of3",
                     "unified.lean.pt.part3of3", "unified.tar.gz"], names
    assert all((out / n).stat().st_size <= 4096 for n in names)
    assert sorted(p.name for p in Path("/tmp/ab_files").iterdir()) == names
    # the parts of one call split over its own return and a follow-up fetch, put together in one folder
    raw = tmp_path / "raw"
    raw.mkdir()
    for n in names:
        shutil.copy(out / n, raw / n)
        (raw / n).chmod(0o444)  # files_at is read-only
    dest = tmp_path / "ab"
    u = subprocess.run(["bash", str(DEVICE / "ab_unpack.sh"), str(raw), str(dest), "c1"], capture_output=True,
                       text=True, timeout=60)
    assert u.returncode == 0, u.stderr
    assert (dest / "unified" / "c1" / "lean.pt").read_bytes() == big
    assert (dest / "small" / "c1" / "lean.pt").read_text() == "small lean"
    assert sorted(p.name for p in raw.iterdir()) == names  # FILES_AT itself is left as it was
    (raw / "unified.lean.pt.part2of3").chmod(0o644)
    (raw / "unified.lean.pt.part2of3").unlink()
    miss = subprocess.run(["bash", str(DEVICE / "ab_unpack.sh"), str(raw), str(tmp_path / "ab2"), "c1"],
                          capture_output=True, text=True, timeout=60)
    assert miss.returncode == 2 and "part 2 of 3 missing" in miss.stderr
    assert not (tmp_path / "ab2").exists()


def test_train_chunk_fill_sizes_the_chunk_to_the_call(tmp_path: Path) -> None:
    """lab/device/train_chunk.sh with stand-ins for train.py and the evaluation (a python3 on PATH that records its
    arguments): CHUNK_MINUTES=fill gives train.py --max-minutes (CALL_S - elapsed - EVAL_RESERVE_S - 60 s) / 60, a
    number of minutes passes through, and a chunk under a minute (a call too short for it) or a word other than fill
    is one error line with rc 2 before train.py runs. The evaluation gets EVAL_SAMPLES (default 20000) samples;
    EVAL_SAMPLES=0 trains without one (eval.log says so), and a non-number is one error line before train.py runs;
    the evaluation's timeout is what the call leaves, capped at EVAL_MAX_S (240 s unless given)."""
    import shutil
    import time

    repo = tmp_path / "repo"
    (repo / "lab" / "device").mkdir(parents=True)
    shutil.copy(DEVICE / "train_chunk.sh", repo / "lab" / "device")
    (repo / "lab" / "device" / "gpu_env.sh").write_text("")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3").write_text(
        '#!/usr/bin/env bash\n'
        'if [ "$1" = train.py ]; then echo "$@" > "$CALLS"; mkdir -p "$RUN/checkpoints";\n'
        '  echo lean > "$RUN/checkpoints/lean.pt"; echo "{}" > "$RUN/metrics.jsonl";\n'
        'elif [ "$1" = evaluate.py ]; then echo "$@" > "$CALLS.eval";\n'
        'elif [ "$1" = - ]; then cat > /dev/null; fi\n')
    (bin_dir / "python3").chmod(0o755)

    def run(**settings: str) -> tuple[subprocess.CompletedProcess, str]:
        calls, out = tmp_path / "calls.txt", tmp_path / "out"
        calls.unlink(missing_ok=True)
        (tmp_path / "calls.txt.eval").unlink(missing_ok=True)
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OUT": str(out), "CALLS": str(calls),
               "RUN": str(tmp_path / "run"), "INIT": "none", "CALL_T0": str(int(time.time())), **settings}
        r = subprocess.run(["bash", str(repo / "lab" / "device" / "train_chunk.sh")], capture_output=True,
                           text=True, env=env, timeout=60)
        return r, calls.read_text() if calls.is_file() else ""

    def max_minutes(argv: str) -> float:
        words = argv.split()
        return float(words[words.index("--max-minutes") + 1])

    r, argv = run(CHUNK_MINUTES="fill", CALL_S="590", EVAL_RESERVE_S="120")
    assert r.returncode == 0, r.stderr
    assert max_minutes(argv) in (6.8, 6.9)  # (590 - 120 - 60) / 60 = 6.83, a second of elapsed time either way
    r, argv = run(CHUNK_MINUTES="fill", CALL_S="400")  # the default reserve, 150 s: (400 - 150 - 60) / 60
    assert r.returncode == 0 and max_minutes(argv) in (3.1, 3.2)
    r, argv = run(CHUNK_MINUTES="4.5")
    assert r.returncode == 0 and max_minutes(argv) == 4.5
    evaluated = tmp_path / "calls.txt.eval"
    assert "--samples 20000 " in evaluated.read_text()
    r, argv = run(CHUNK_MINUTES="4.5", EVAL_SAMPLES="0")
    assert r.returncode == 0 and max_minutes(argv) == 4.5 and not evaluated.exists()
    assert (tmp_path / "out" / "eval.log").read_text() == "evaluation skipped: EVAL_SAMPLES=0\n"
    assert (tmp_path / "out" / "lean.pt").read_text() == "lean\n"
    r, argv = run(CHUNK_MINUTES="4.5", EVAL_SAMPLES="4096")
    assert r.returncode == 0 and "--samples 4096 " in evaluated.read_text()
    log = tmp_path / "out" / "train.log"
    r, argv = run(CHUNK_MINUTES="4.5", CALL_S="2000")  # the evaluation's time: what the call leaves, at most 240 s
    assert r.returncode == 0 and "evaluation timeout 240 s" in log.read_text()
    r, argv = run(CHUNK_MINUTES="4.5", CALL_S="2000", EVAL_MAX_S="300")
    assert r.returncode == 0 and "evaluation timeout 300 s" in log.read_text()
    for name in ("EVAL_SAMPLES", "EVAL_MAX_S"):
        r, argv = run(CHUNK_MINUTES="4.5", **{name: "lots"})
        errs = [ln for ln in r.stderr.splitlines() if ln.startswith("error")]
        assert r.returncode == 2 and len(errs) == 1 and name in errs[0] and argv == "", name
    for bad in ({"CHUNK_MINUTES": "fill", "CALL_S": "250"}, {"CHUNK_MINUTES": "six"}, {"CHUNK_MINUTES": "0.5"}):
        r, argv = run(**bad)
        errs = [ln for ln in r.stderr.splitlines() if ln.startswith("error")]
        assert r.returncode == 2 and len(errs) == 1 and "CHUNK_MINUTES" in errs[0] and argv == "", bad


def test_viewer_check_drives_the_viewer_over_its_websocket(tmp_path: Path, capsys, monkeypatch) -> None:
    """lab/device/viewer_check.py on the CPU (1 s per target): the three drags arrive over the websocket as the
    command, the EE gets below D_BOUND after each, the paced loop holds real time (50 steps/s) while the free one runs
    faster, the client decoded frames; the JSON says so and the exit code is 0. Drags at a gizmo name the viewer does
    not have change nothing: failures name every target, passed is false, exit code 1."""
    pytest.importorskip("viser", reason="needs the viewer extra (pip install -e '.[viewer]')")
    vc = script("viewer_check", DEVICE)
    out = tmp_path / "viewer_check.json"
    rc, errors, _ = run_main(vc.main, ["--device", "cpu", "--hold", "1", "--free", "0.5", "--out", str(out)], capsys)
    res = json.loads(out.read_text())
    assert rc == 0 and not errors and res["passed"] and res["failures"] == [], res["failures"]
    assert res["device"] == "cpu" and res["D_bound"] == vc.D_BOUND == 0.04 and len(res["targets"]) == 3
    for t in res["targets"]:
        assert t["arrived_over_websocket"] and t["D_peak"] > vc.D_BOUND
        assert 0 < t["reached_s"] <= 1.0
    assert res["D_end"] < vc.D_BOUND and res["falls"] == 0
    assert 45 <= res["realtime"]["steps_per_s"] <= 51 and res["free_run"]["steps_per_s"] > 60
    assert res["client"]["frames"] > 50 and res["client"]["messages_by_type"]["SetPositionMessage"] > 50
    monkeypatch.setattr(vc, "GIZMO_NAME", "/duet/no_such_gizmo")
    monkeypatch.setattr(vc, "ARRIVE_S", 0.2)
    rc, errors, _ = run_main(vc.main, ["--device", "cpu", "--hold", "0.3", "--free", "0", "--out", str(out)], capsys)
    res = json.loads(out.read_text())
    assert rc == 1 and not errors and not res["passed"]
    assert [f for f in res["failures"] if "did not become the command" in f] == [
        f"target {k}: the drag did not become the command" for k in (1, 2, 3)]


def test_training_progress_takes_a_lines_earlier_chunks_first(tmp_path: Path, capsys) -> None:
    """A run whose landing.json names "earlier" chunks (another run's, and that run's side runs: the main line since
    2026-12-25) lists them first, in landing.json's order and named label/chunk, then its own; the trend lines span
    both; a named chunk without its files, or an entry without label / folder / chunks, is one error line, rc 2."""
    tp = script("training_progress", DEVICE)

    def chunk(d: Path, steps_m: float) -> None:
        (d / "eval").mkdir(parents=True)
        (d / "progress.json").write_text(json.dumps({"iteration": int(steps_m * 10), "stage": 2,
                                                     "env_steps": steps_m * 1e6, "train_seconds": steps_m,
                                                     "device": "cpu"}))
        modes = {m: {"zeta": [1.0 - 1e-3 * steps_m, 0.0], "D": [0.2, 0.0]} for m in ("still", "move")}
        (d / "eval" / "eval.json").write_text(json.dumps({"results": {"default": {"modes": modes}}}))

    old, new = tmp_path / "old_run", tmp_path / "new_run"
    chunk(old / "chunk01", 10)
    chunk(old / "chunk02", 20)
    chunk(old / "chunk03", 30)  # the old line's own continuation: not this line's
    chunk(old / "side_runs" / "b_chunk03", 31)
    chunk(new / "chunk04", 40)
    (new / "landing.json").write_text(json.dumps({"metrics_every": 10, "earlier": [
        {"label": "old", "folder": "../old_run", "chunks": ["chunk01", "chunk02"]},
        {"label": "b", "folder": "../old_run/side_runs", "chunks": ["b_chunk03"]}]}))
    rows = tp.read_chunks(new)
    assert [r["chunk"] for r in rows] == ["old/chunk01", "old/chunk02", "b/b_chunk03", "chunk04"]
    assert [r["env_steps"] / 1e6 for r in rows] == [10, 20, 31, 40]
    assert tp.trend(rows, "zeta_still", 100.0, 0.5)["slope_per_100m"] == pytest.approx(-0.1)
    assert tp.default_spans(rows)[0] == ("old/chunk02", "chunk04")
    assert [r["chunk"] for r in tp.read_chunks(old)] == ["chunk01", "chunk02", "chunk03"]  # no landing.json
    for bad in ({"label": "old", "folder": "../old_run", "chunks": ["chunk09"]}, {"folder": "../old_run"}):
        (new / "landing.json").write_text(json.dumps({"earlier": [bad]}))
        rc, errs, _ = run_main(tp.main, [str(new)], capsys)
        assert rc == 2 and len(errs) == 1 and errs[0].startswith("error: ")
