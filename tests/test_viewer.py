"""The live browser viewer in process (duetwarp/playback/viewer.py, no browser): the server is bound to 127.0.0.1 only
by default, the gizmo / sliders / hotkeys / buttons change the command the env holds, scripted trajectories and
reset, the EE follows a new target, and a rollout exports as self-contained HTML. Browser events are simulated by
calling the callbacks viser registered (as its client messages do); tests/browser/ drives a real page."""

from __future__ import annotations

import math
import socket
import types
from pathlib import Path

import numpy as np
import pytest

viser = pytest.importorskip("viser", reason="needs the viewer extra (pip install -e '.[viewer]'): viser not installed")

from duetwarp.playback.teleop import command_to_local, local_to_command  # noqa: E402
from duetwarp.playback.viewer import DEFAULT_HOST, LiveViewer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "checkpoints" / "go1_arx5_roboduet.pt"
pytestmark = pytest.mark.skipif(not CHECKPOINT.is_file(), reason="shipped checkpoint missing")


def non_loopback_ipv4() -> str | None:
    """An IPv4 address of this machine that is not loopback (the default route's source, else any local one)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.255.255.255", 1))  # no packet is sent for a UDP connect
            ip = s.getsockname()[0]
            if not ip.startswith("127."):
                return ip
    except OSError:
        pass
    try:
        lines = Path("/proc/net/fib_trie").read_text().splitlines()
    except OSError:
        return None
    for prev, line in zip(lines, lines[1:]):
        if "/32 host LOCAL" in line:
            ip = prev.split()[-1]
            if not ip.startswith("127."):
                return ip
    return None


def connects(host: str, port: int) -> bool:
    """Whether a TCP connection to host:port is accepted (refused / unreachable -> False)."""
    try:
        with socket.create_connection((host, port), timeout=2.0):
            return True
    except OSError:
        return False


@pytest.fixture(scope="module")
def lv():
    """One LiveViewer (shipped policy, default host, device left to the viewer) on a free port, for the whole module.
    Built while Warp reports a CUDA device, so the default must pick the CPU by choice (VIEWER_AUTO_DEVICE), not
    because no GPU is there."""
    import warp as wp

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(wp, "get_cuda_device_count", lambda: 1)
        v = LiveViewer(CHECKPOINT, port=0, realtime=False)
    yield v
    v.close()


def test_viewer_runs_on_the_cpu_unless_told(lv):
    """One env is latency-bound: the viewer's own default is the CPU even where CUDA is available."""
    assert str(lv.env.device) == "cpu"


def _client_event(handle, **kw):
    """A stand-in for the event viser builds from a client message (client_id set: it came from a browser)."""
    return types.SimpleNamespace(client_id=1, client=None, target=handle, **kw)


def _steps(lv: LiveViewer, n: int) -> None:
    """n policy steps."""
    for _ in range(n):
        lv.step_once()


def test_binds_loopback_only(lv: LiveViewer) -> None:
    """Default host 127.0.0.1: reachable on loopback, refused on the machine's other address (an explicit
    0.0.0.0 server is reachable there, so the probe can tell the two apart)."""
    assert lv.host == DEFAULT_HOST == "127.0.0.1"
    assert lv.url == f"http://127.0.0.1:{lv.port}"
    assert connects("127.0.0.1", lv.port)
    ip = non_loopback_ipv4()
    if ip is None:
        pytest.skip("this machine has no non-loopback IPv4 address to probe")
    assert not connects(ip, lv.port), f"the viewer answers on {ip}:{lv.port} though it should listen on 127.0.0.1 only"
    open_server = viser.ViserServer(host="0.0.0.0", port=0, verbose=False)
    try:
        assert connects(ip, open_server.get_port())
    finally:
        open_server.stop()


def test_gizmo_drag_sets_the_command(lv: LiveViewer) -> None:
    """Dragging the gizmo to a pose in the command frame makes that pose the env's EE target (l, p, y, rpy)."""
    lv.request_reset()
    _steps(lv, 1)
    want = np.array([0.55, 0.25, -0.3, 0.1, 0.4, -0.2])
    pos, wxyz = command_to_local(want)
    g = lv.gizmo
    g.position, g.wxyz = pos, wxyz
    for phase in ("start", "update", "end"):
        for cb in g._impl_aux.update_cb:
            cb(_client_event(g, phase=phase))
    np.testing.assert_allclose(lv.teleop.snapshot()[0], want, atol=1e-9)
    assert lv.teleop.snapshot()[3] == "gizmo"
    _steps(lv, 1)
    np.testing.assert_allclose(lv.env.ee_target.numpy()[0, :3], want[:3], atol=1e-5)
    np.testing.assert_allclose(lv.env.ee_target_rpy.numpy()[0], want[3:], atol=1e-5)
    # out of range: the command is limited (l <= 0.8 m) and the gizmo snaps back to it after the drag
    far = command_to_local([1.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    g.position, g.wxyz = far
    for phase in ("start", "end"):
        for cb in g._impl_aux.update_cb:
            cb(_client_event(g, phase=phase))
    assert lv.teleop.snapshot()[0][0] == pytest.approx(0.8)
    _steps(lv, 1)
    np.testing.assert_allclose(local_to_command(g.position, g.wxyz)[:3], [0.8, 0.0, 0.0], atol=1e-6)


def test_sliders_hotkeys_and_buttons(lv: LiveViewer) -> None:
    """A slider moved in the browser sets its component; a slider set from Python (sync) does not feed back;
    hotkeys step the command; Stop zeroes the velocity."""
    lv.request_reset()
    _steps(lv, 1)
    s = lv.sliders["vx"]
    s._impl.value = 0.4
    for cb in s._impl.update_cb:
        cb(_client_event(s))
    assert lv.teleop.snapshot()[1][0] == pytest.approx(0.4)
    version = lv.teleop.snapshot()[2]
    lv.sliders["vy"].value = 0.3  # programmatic (client_id None): not a user input
    assert lv.teleop.snapshot()[2] == version and lv.teleop.snapshot()[1][1] == 0.0
    keys = {c.label.split(":")[0]: c for c in lv.key_commands}
    for key in ("8", "8", "I", "U", "W"):
        for cb in keys[key]._impl.trigger_cb:
            cb(None)
    ee, vel, _, _ = lv.teleop.snapshot()
    np.testing.assert_allclose(vel[0], 0.6, atol=1e-12)
    np.testing.assert_allclose(ee - lv.teleop.home, [0.05, 0.1, 0, 0, 0.1, 0], atol=1e-12)
    _steps(lv, 2)
    np.testing.assert_allclose(lv.env.commands.numpy()[0, 0], 0.6, atol=1e-6)
    for cb in keys["0"]._impl.trigger_cb:
        cb(None)
    _steps(lv, 1)
    np.testing.assert_allclose(lv.env.commands.numpy()[0, :3], 0.0, atol=1e-7)
    # the sliders follow the command at the next read-out
    lv._last_readout = 0.0
    _steps(lv, 1)
    assert lv.sliders["l"].value == pytest.approx(ee[0], abs=1e-6) and lv.sliders["vx"].value == 0.0


def test_trajectory_then_reset(lv: LiveViewer) -> None:
    """Play trajectory: the env holds the trajectory's command at its time; Reset: home pose, zero velocity."""
    lv.request_reset()
    _steps(lv, 1)
    tr = lv.trajectories["walk_and_reach"]
    lv.request_trajectory("walk_and_reach")
    t0 = lv.sim_time
    _steps(lv, 120)
    t = lv.sim_time - t0 - lv.dt  # the command of the last step was set before it
    ee, vel = tr.at(t)
    np.testing.assert_allclose(lv.env.ee_target.numpy()[0, :3], ee[:3], atol=1e-5)
    np.testing.assert_allclose(lv.env.commands.numpy()[0, :3], vel, atol=1e-5)
    assert lv.teleop.snapshot()[3].startswith("trajectory walk_and_reach")
    with pytest.raises(KeyError, match="unknown trajectory"):
        lv.request_trajectory("nope")
    lv.request_reset()
    _steps(lv, 1)
    ee, vel, _, source = lv.teleop.snapshot()
    np.testing.assert_allclose(ee, lv.teleop.home) and np.testing.assert_allclose(vel, 0.0)
    assert source == "reset"
    _steps(lv, 5)  # the trajectory does not come back
    assert lv.teleop.snapshot()[3] == "reset"


def test_ee_follows_a_new_target_and_the_rate(lv: LiveViewer) -> None:
    """15 cm away from the resting EE, the policy brings D below 4 cm within 3 s; the read-outs say so; the loop
    runs faster than real time on one CPU env."""
    lv.request_reset()
    _steps(lv, 25)
    target = lv.teleop.home + np.array([0.10, -0.25, 0.2, 0.0, 0.0, 0.0])
    lv.teleop.set(ee=target, source="test")
    lv._last_readout = 0.0
    _steps(lv, 1)
    assert lv.last_readout["D"] > 0.1
    stats = lv.run(duration=3.0)
    lv._last_readout = 0.0
    _steps(lv, 1)
    assert lv.last_readout["D"] < 0.04, lv.last_readout
    assert stats.steps == 150 and stats.falls == 0
    assert stats.capacity > 50.0, stats.summary(lv.dt)  # real time is 50 steps/s
    assert "D = " in lv.readout.content and math.isfinite(lv.last_readout["zeta"])


def test_html_export(tmp_path: Path) -> None:
    """A 1 s rollout as one HTML file: viser's client with the recording inlined, no server needed."""
    import base64

    from duetwarp.playback.trajectories import load_trajectory
    from duetwarp.playback.viewer import export_html

    tr = load_trajectory(ROOT / "examples" / "trajectories" / "reach_high.json")
    res = export_html(CHECKPOINT, tr, tmp_path / "r.html", device="cpu", duration=1.0, fps=25)
    assert res.frames == 26 and res.duration == pytest.approx(1.0) and res.D_mean < 0.1
    html = res.path.read_text()
    assert html.startswith("<!doctype html>") and "window.__VISER_EMBED_DATA__=" in html
    data = html.split('window.__VISER_EMBED_DATA__="', 1)[1].split('"', 1)[0]
    blob = base64.b64decode(data)
    import zstandard

    inner = zstandard.ZstdDecompressor().decompress(blob[8:], max_output_size=int.from_bytes(blob[:8], "little"))
    import msgspec

    meta = msgspec.msgpack.decode(inner[8:8 + int.from_bytes(inner[:8], "little")])
    assert meta["durationSeconds"] == pytest.approx(26 * 0.04)
    names = {m[1].get("name") for m in meta["messages"] if isinstance(m[1], dict)}
    assert "/duet/target" in names and "/duet/ee" in names
