"""The browser viewer in a real browser: headless Chromium (Debian's ``chromium`` package) driven by Playwright.

Not part of the default ``pytest`` run (the file name does not match ``test_*.py``); run it with::

    apt-get install -y chromium && pip install -e '.[viewer,browser]'
    python -m pytest -q tests/browser/check_viewer_browser.py

(``DUETWARP_CHROMIUM`` overrides the browser binary, default ``/usr/bin/chromium``.) The viewer runs in this process
(shipped policy, CPU, one env, real time) in a background thread; the page is driven with its own keyboard
(viser hotkeys) and through viser's Python API, and read back from its read-out panel.
"""

from __future__ import annotations

import io
import math
import os
import re
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason="needs the viewer extra: pip install -e '.[viewer]'")
sync_api = pytest.importorskip("playwright.sync_api", reason="needs playwright: pip install -e '.[browser]'")

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINT = ROOT / "checkpoints" / "go1_arx5_roboduet.pt"
CHROMIUM = os.environ.get("DUETWARP_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--no-sandbox"]
"""Software WebGL (no GPU on CI machines)."""
VIEWPORT = {"width": 1280, "height": 800}
D_BOUND = 0.04
"""D [m] the EE must get below after the target moves (the shipped policy reaches ~1-2 cm here)."""
FOLLOW_S = 6.0
"""Wall-clock seconds allowed for that."""

if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
    pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install -y chromium, or set DUETWARP_CHROMIUM)",
                allow_module_level=True)
if not CHECKPOINT.is_file():
    pytest.skip("shipped checkpoint missing", allow_module_level=True)


_LIVE: dict = {}
"""The module's running viewer: its stop event and thread (stop_live_viewer ends it early)."""


def stop_live_viewer() -> None:
    """Stop the module's LiveViewer thread, if one runs, and wait for it. Warp's CPU backend runs kernels from one
    thread at a time (NVIDIA/warp#224: a static thread index), so a test that steps another CPU env must not overlap
    the viewer's loop: two concurrent CPU graph launches crash the process."""
    if _LIVE:
        _LIVE["stop"].set()
        _LIVE["thread"].join(30)
        assert not _LIVE["thread"].is_alive(), "the viewer's loop did not stop"


@pytest.fixture(scope="module")
def running_viewer():
    """LiveViewer built and run (real time) in a background thread; yields it, stops it at the end."""
    from duetwarp.playback.viewer import LiveViewer

    box: dict = {}
    ready, stop = threading.Event(), threading.Event()

    def work() -> None:
        try:
            box["lv"] = LiveViewer(CHECKPOINT, device="cpu", port=0)
        except BaseException as exc:  # surfaced in the test thread
            box["error"] = exc
            ready.set()
            return
        ready.set()
        box["stats"] = box["lv"].run(stop=stop)

    th = threading.Thread(target=work, daemon=True)
    th.start()
    _LIVE.update(stop=stop, thread=th)
    assert ready.wait(120), "viewer did not start"
    if "error" in box:
        raise box["error"]
    yield box["lv"]
    stop_live_viewer()
    box["lv"].close()
    _LIVE.clear()


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (software WebGL) for the module."""
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, running_viewer):
    """A page on the viewer, with the GUI built and the first read-out shown."""
    pg = browser.new_page(viewport=VIEWPORT)
    pg.goto(running_viewer.url)
    pg.wait_for_selector("text=D = ", timeout=60_000)
    pg.wait_for_selector("canvas", timeout=60_000)
    yield pg
    pg.close()


def read_D(page) -> float:
    """The D read-out [m] shown on the page."""
    m = re.search(r"D = ([0-9.]+) m", page.inner_text("body"))
    assert m, "no D read-out on the page"
    return float(m.group(1))


def read_command(page) -> list[float]:
    """The EE command [l, p, y, roll, pitch, yaw] shown on the page."""
    m = re.search(r"command: l = ([-+0-9.]+) m, p = ([-+0-9.]+), y = ([-+0-9.]+), roll = ([-+0-9.]+), "
                  r"pitch = ([-+0-9.]+), yaw = ([-+0-9.]+) rad", page.inner_text("body"))
    assert m, "no command read-out on the page"
    return [float(v) for v in m.groups()]


def test_keyboard_moves_target_and_ee_follows(running_viewer, page) -> None:
    """Keys pressed in the page (I x3: l +0.15 m, O x3: p -0.3 rad) move the target; the page then shows D falling
    below D_BOUND within FOLLOW_S s."""
    lv = running_viewer
    time.sleep(1.0)
    before = read_command(page)
    page.mouse.click(300, 400)  # focus the canvas, not a text field
    for key in ("i", "i", "i", "o", "o", "o"):
        page.keyboard.press(key)
    deadline = time.time() + 3.0

    def moved(cmd: list[float]) -> bool:  # all six presses shown (they reach the page one read-out at a time)
        return abs(cmd[0] - before[0] - 0.15) <= 1e-3 and abs(cmd[1] - before[1] + 0.3) <= 1e-2

    while time.time() < deadline and not moved(read_command(page)):
        time.sleep(0.1)
    after = read_command(page)
    assert (after[0] == pytest.approx(before[0] + 0.15, abs=2e-3)
            and after[1] == pytest.approx(before[1] - 0.3, abs=2e-2))
    np.testing.assert_allclose(lv.env.ee_target.numpy()[0, :2], after[:2], atol=1e-2)
    t0, seen_far, reached = time.time(), 0.0, None
    while time.time() - t0 < FOLLOW_S:
        d = read_D(page)
        seen_far = max(seen_far, d)
        if d < D_BOUND and time.time() - t0 > 0.5:
            reached = time.time() - t0
            break
        time.sleep(0.1)
    assert reached is not None, f"D stayed above {D_BOUND} m for {FOLLOW_S} s (last {read_D(page)} m)"
    print(f"EE reached D < {D_BOUND} m {reached:.1f} s after the key presses (largest D seen {seen_far:.3f} m)")


def test_python_api_target_and_screenshot(running_viewer, page, tmp_path: Path) -> None:
    """The target set through the Python API (the gizmo's own pose, as a drag ends) shows on the page and the EE
    follows; a screenshot shows the robot: robot-coloured pixels where its trunk projects, a non-blank picture."""
    from PIL import Image

    from duetwarp.tables.obs_layout import BASE_COL
    from duetwarp.playback.viewer import command_to_local

    lv = running_viewer
    want = lv.teleop.home + np.array([0.08, -0.3, -0.35, 0.0, 0.2, 0.0])
    lv.teleop.set(ee=want, source="python api")
    deadline = time.time() + 3.0
    while time.time() < deadline and abs(read_command(page)[2] - want[2]) > 0.006:
        time.sleep(0.1)
    np.testing.assert_allclose(read_command(page), want, atol=6e-3)
    time.sleep(0.5)
    pos = np.asarray(lv.gizmo.position)
    np.testing.assert_allclose(pos, command_to_local(want)[0], atol=1e-6)  # the gizmo moved to the command
    t0 = time.time()
    while read_D(page) >= D_BOUND and time.time() - t0 < FOLLOW_S:
        time.sleep(0.1)
    assert read_D(page) < D_BOUND

    # screenshot: aim the browser's camera at the trunk, then check its pixels
    client = next(iter(lv.server.get_clients().values()))
    base = lv.env.base_state.numpy()[0].astype(np.float64)
    trunk = base[[BASE_COL["x"], BASE_COL["y"], BASE_COL["z"]]]
    client.camera.position = trunk + np.array([0.6, 1.6, 0.6])
    client.camera.look_at = trunk
    client.camera.up_direction = (0.0, 0.0, 1.0)
    time.sleep(1.5)
    png = page.screenshot()
    (tmp_path / "viewer.png").write_bytes(png)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h, w = img.shape[:2]
    assert (w, h) == (VIEWPORT["width"], VIEWPORT["height"])
    assert len(np.unique(img.reshape(-1, 3) // 8, axis=0)) > 200, "the screenshot is (nearly) blank"
    # project the trunk with the client's camera (viser: OpenCV-style camera, +Z forward, +Y down, vertical fov)
    from scipy.spatial.transform import Rotation

    cam = client.camera
    q = np.asarray(cam.wxyz, np.float64)
    R = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    pc = R.T @ (trunk - np.asarray(cam.position, np.float64))
    f = 0.5 * h / math.tan(0.5 * float(cam.fov))
    u, v = w / 2 + f * pc[0] / pc[2], h / 2 + f * pc[1] / pc[2]
    assert pc[2] > 0 and 0 <= u < w and 0 <= v < h
    patch = img[int(v) - 6:int(v) + 7, int(u) - 6:int(u) + 7].reshape(-1, 3)
    # robot colours: the trunk and legs are dark blue-grey (MJCF rgba 0.25-0.35, 0.25-0.35, 0.30-0.40), shaded
    robot = (patch.max(1) < 150) & (patch.max(1) - patch.min(1) < 45) & (patch[:, 2] >= patch[:, 0] - 8)
    assert robot.mean() > 0.8, f"trunk pixels at ({u:.0f}, {v:.0f}) are not robot-coloured: {patch[:5].tolist()}"
    corner = img[:80, :80].reshape(-1, 3)  # far background, top left
    assert ((corner.max(1) < 150) & (corner.max(1) - corner.min(1) < 45)).mean() < 0.1


def test_html_export_opens_without_a_server(browser, tmp_path: Path) -> None:
    """A 1 s rollout exported as HTML opens from file:// (no server running for it): the player draws a scene."""
    from PIL import Image

    from duetwarp.playback.trajectories import load_trajectory
    from duetwarp.playback.viewer import export_html

    stop_live_viewer()  # its env and this export's must not run Warp CPU kernels at the same time
    tr = load_trajectory(ROOT / "examples" / "trajectories" / "reach_high.json")
    res = export_html(CHECKPOINT, tr, tmp_path / "r.html", device="cpu", duration=1.0)
    pg = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(res.path.as_uri())
    pg.wait_for_selector("canvas", timeout=60_000)

    def robot_share(png: bytes) -> tuple[float, float]:
        """Shares of grey (robot-coloured) pixels where the export's default camera puts the robot, and in an
        equal floor patch bottom left (grid lines only). The robot's grey brightens and darkens with the light as
        the trajectory plays, so grey is anything darker than the white floor (max < 200) and unsaturated."""
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        grey = (img.max(2) < 200) & (img.max(2) - img.min(2) < 45)
        return float(grey[180:530, 560:880].mean()), float(grey[400:750, 0:320].mean())

    for _ in range(15):  # the first frames of a cold page may still be loading (software WebGL)
        time.sleep(2.0)
        png = pg.screenshot()
        robot, floor = robot_share(png)
        if robot > 0.08 and floor < 0.03:
            break
    (tmp_path / "html.png").write_bytes(png)
    pg.close()
    assert not errors, errors
    assert robot > 0.08 and floor < 0.03, f"no robot in the HTML player: grey share {robot:.3f} where the robot " \
                                          f"stands, {floor:.3f} on the floor"
