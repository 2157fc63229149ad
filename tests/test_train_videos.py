"""Training videos (train.py --video-every, duetwarp/learning/videos.py): the due rule, the files decode to the
expected frame count, training is bit-identical with and without them, a missing viewer extra is one line before
the env is built, and a failed video leaves no file behind and does not stop training."""

from __future__ import annotations

import builtins
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from duetwarp.config import TrainConfig
from duetwarp.learning import runner as runner_module
from duetwarp.learning.runner import Runner, load_checkpoint
from duetwarp.learning.videos import video_due, video_path
from duetwarp.playback.video import VideoError

NEEDS_EXTRA = "needs the viewer extra (pip install -e '.[viewer]'): imageio / imageio-ffmpeg not installed"
SECONDS = 0.4
"""Length of the test videos [s]: 10 frames at 25 fps."""


def _cfg(run_dir: Path, **kw: Any) -> TrainConfig:
    """A tiny CPU run: 4 envs, 4 steps, 32-unit layers, 4 stage-1 + 2 stage-2 iterations, a save every 2."""
    base = dict(num_envs=4, device="cpu", run_dir=str(run_dir), tensorboard=False, seed=3, randomize=False,
                stage1_iterations=4, stage2_iterations=2, steps_per_env=4, hidden=[32, 32], mini_batches=2,
                epochs=1, save_interval=2, video_seconds=SECONDS, video_size="64x48")
    base.update(kw)
    return TrainConfig.from_settings(**base)


def _needs_imageio() -> None:
    """Skip unless the viewer extra's video writer is installed."""
    pytest.importorskip("imageio", reason=NEEDS_EXTRA)
    pytest.importorskip("imageio_ffmpeg", reason=NEEDS_EXTRA)


def _same(a: Any, b: Any, where: str = "") -> None:
    """Assert two checkpoint entries are equal bit for bit (tensors, arrays, nested dicts / lists / tuples)."""
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, where


def _metrics(run_dir: Path) -> list[dict[str, Any]]:
    """metrics.jsonl rows without the wall-clock timings."""
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if not k.endswith("_s")} for r in rows]


def test_due_rule_is_the_first_save_at_or_after_each_multiple() -> None:
    """Saves every 2 iterations, videos every 3: at 4 (crossed 3) and 6; off at 0; a resume counts from its start."""
    saves = [2, 4, 6, 8, 10, 12]
    prev, due = 0, []
    for it in saves:
        if video_due(it, prev, 3):
            due.append(it)
        prev = it
    assert due == [4, 6, 10, 12]
    assert not any(video_due(it, it - 1, 0) for it in range(1, 50))
    assert video_due(1, 0, 1) and not video_due(5, 4, 10) and video_due(10, 9, 10) and not video_due(10, 10, 10)
    assert video_path("runs/x", 1200) == Path("runs/x/videos/iter_001200.mp4")


def test_settings_are_checked_with_one_line() -> None:
    """Bad --video-every / --video-seconds / --video-size are one-line ValueErrors naming the flag."""
    for kw, flag in ((dict(video_every=-1), "--video-every"), (dict(video_seconds=0.0), "--video-seconds"),
                     (dict(video_seconds=float("nan")), "--video-seconds"),
                     (dict(video_seconds=0.01), "--video-seconds"), (dict(video_size="65x48"), "--video-size"),
                     (dict(video_size="big"), "--video-size")):
        with pytest.raises(ValueError, match=flag) as info:
            _cfg(Path("unused"), **kw).validate()
        assert "\n" not in str(info.value)


def test_training_is_identical_with_and_without_videos(tmp_path: Path) -> None:
    """The same tiny run with --video-every 3 and without: every metric and the final checkpoint (policies,
    optimizers, env state, host RNG states) equal bit for bit; the videos are iter_000004 (stage 1) and iter_000006
    (stage 2), each decoding to 0.4 s x 25 fps = 10 frames of the asked size, with no temp file left."""
    _needs_imageio()
    import imageio.v2 as iio

    from duetwarp.playback.video import count_frames

    plain, filmed = tmp_path / "plain", tmp_path / "filmed"
    last_plain = Runner(_cfg(plain), quiet=True).learn()
    last_filmed = Runner(_cfg(filmed, video_every=3), quiet=True).learn()
    assert _metrics(plain) == _metrics(filmed) and len(_metrics(plain)) == 6
    a, b = load_checkpoint(last_plain), load_checkpoint(last_filmed)
    for key in ("policies", "env_state", "rng", "iteration", "stage", "env_steps"):
        _same(a[key], b[key], key)
    assert not (plain / "videos").exists()
    files = sorted(p.name for p in (filmed / "videos").iterdir())
    assert files == ["iter_000004.mp4", "iter_000006.mp4"], files
    for name in files:
        path = filmed / "videos" / name
        assert count_frames(path) == round(SECONDS * 25) == 10
        frame = iio.get_reader(str(path), format="FFMPEG").get_data(0)
        assert frame.shape == (48, 64, 3) and frame.std() > 5  # a picture, not a blank frame


def test_missing_viewer_extra_is_one_line_before_the_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture) -> None:
    """Without imageio: Runner raises VideoError with the install command before it builds any env, and train.py
    answers with one 'error:' line and exit code 2; --video-every 0 trains without the extra."""
    from cli_harness import run_main, script

    real_import = builtins.__import__

    def no_imageio(name: str, *args: Any, **kwargs: Any) -> Any:
        """__import__ without imageio / imageio_ffmpeg (the viewer extra not installed)."""
        if name.split(".")[0] in ("imageio", "imageio_ffmpeg"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    def no_env(*args: Any, **kwargs: Any) -> None:
        """The env must not be built before the check."""
        raise AssertionError("DuetEnv built before the viewer-extra check")

    monkeypatch.setattr(builtins, "__import__", no_imageio)
    monkeypatch.setattr(runner_module, "DuetEnv", no_env)
    with pytest.raises(VideoError, match=r"pip install -e '\.\[viewer\]'") as info:
        Runner(_cfg(tmp_path / "run", video_every=2), quiet=True)
    assert "\n" not in str(info.value)
    code, _, err = run_main(script("train").main, ["--device", "cpu", "--num-envs", "4", "--steps-per-env", "4",
                                               "--stage1-iterations", "1", "--stage2-iterations", "0",
                                               "--no-tensorboard", "--video-every", "1", "--run-dir",
                                               str(tmp_path / "cli")], capsys)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and lines == ["error: videos need the viewer extra: pip install -e '.[viewer]'"], err
    with pytest.raises(AssertionError, match="DuetEnv built"):  # the same run without videos gets to the env
        Runner(_cfg(tmp_path / "run2"), quiet=True)


def test_a_failed_video_leaves_no_file_and_training_goes_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture) -> None:
    """A rollout that breaks mid-video: one warning line, no iter_*.mp4 and no temp file, the checkpoint written and
    training finished; a stale temp file of a killed run is removed at the next video."""
    _needs_imageio()
    from duetwarp.playback import video as V

    calls = {"n": 0}
    real = V.CapturingPolicy.__call__

    def breaks_once(self: Any, views: Any) -> None:
        """The real capture, failing at the 5th call of the first video."""
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("renderer lost")
        real(self, views)

    monkeypatch.setattr(V.CapturingPolicy, "__call__", breaks_once)
    run = tmp_path / "run"
    runner = Runner(_cfg(run, video_every=2, stage1_iterations=2, stage2_iterations=2), quiet=True)
    (run / "videos").mkdir(parents=True)  # after the new-run check: as a killed invocation of this run leaves it
    (run / "videos" / ".iter_000002.tmp99999.mp4").write_bytes(b"half a video")
    last = runner.learn()
    err = capsys.readouterr().err
    warning = "warning: training video of iteration 2 failed (RuntimeError: renderer lost); training goes on"
    assert err.count(warning) == 1, err
    assert load_checkpoint(last)["iteration"] == 4
    assert sorted(p.name for p in (run / "videos").iterdir()) == ["iter_000004.mp4"]  # stale and failed temp gone
