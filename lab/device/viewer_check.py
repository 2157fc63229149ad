"""The browser viewer's server on a device, headless: ``play.py --viewer viser``'s LiveViewer with a websocket client
in place of the browser, its EE target dragged over the wire, the rate and the tracking error written as JSON.

    python lab/device/viewer_check.py --device cuda:0 --out "$OUT/viewer_check.json"  # GPU call (gpu_session.sh viewer)
    python lab/device/viewer_check.py --device cpu --out /tmp/viewer_check.json       # here

The viewer (shipped policy unless --checkpoint, 1 env on --device, real time) listens on 127.0.0.1 on a free port.
A client thread connects to its websocket as viser's page does (subprotocol ``viser-v<version>``), decodes every
frame the server sends (zstd-compressed msgpack: the robot's scene updates, the read-outs) and counts them, and
drags the EE-target gizmo as the page does: ``TransformControlsDragStart`` / ``Update`` / ``End`` messages with the
gizmo's pose in the command frame. It drags to TARGET_OFFSETS (from the home pose: the target of
tests/test_viewer.py, then those of tests/browser/check_viewer_browser.py's Python-API and keyboard tests), one every
--hold seconds (4 s of simulated time); each must bring D = |EE point - target| below D_BOUND (the browser test's
0.04 m) within the hold and FOLLOW_S (its 6 s), and D at the end of the real-time part must be below it too. Then
--free seconds without the real-time pacing measure the loop's capacity with the client still connected.

Output (--out, written atomically, and one summary line): device (its name), versions, per target the commanded
pose, the largest D after the drag, the seconds to D < D_BOUND and D at the end of its hold; the real-time part's
steps/s, busy ms per step and capacity; the free-running steps/s; what the client received (frames, bytes,
messages by type); falls; ``passed``. Exit code 0 when passed, 1 when not, 2 on bad input (one ``error:`` line; also
without the viewer extra).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
"""Repository root."""
sys.path.insert(0, str(REPO))  # source checkout without install

D_BOUND = 0.04
"""D [m] the EE must get below after each drag (tests/browser/check_viewer_browser.py's bound)."""
FOLLOW_S = 6.0
"""Seconds of simulated time allowed for that (the browser test's)."""
TARGET_OFFSETS: tuple[tuple[float, ...], ...] = (
    (0.10, -0.25, 0.20, 0.0, 0.0, 0.0),
    (0.08, -0.30, -0.35, 0.0, 0.20, 0.0),
    (0.15, -0.30, 0.0, 0.0, 0.0, 0.0),
)
"""EE targets relative to the home pose (l [m], p, y, roll, pitch, yaw [rad]), dragged in this order."""
GIZMO_NAME = "/duet/command_frame/target"
"""Scene name of the viewer's EE-target gizmo (duetwarp/playback/viewer.py)."""
SAMPLE_S = 0.05
"""Wall-clock period [s] at which the check reads D while a target is held."""
ARRIVE_S = 5.0
"""Wall-clock seconds a drag's command may take to arrive over the websocket."""


class ViserClient:
    """A websocket client of a viser server in a thread: receives and decodes every frame, sends client messages."""

    def __init__(self, port: int) -> None:
        """Connect to ws://127.0.0.1:port with the installed viser's subprotocol and start reading."""
        import viser
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
                          open_timeout=30)
        self.frames = 0
        self.bytes = 0
        self.types: dict[str, int] = {}
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        """Receive frames until closed: [8 B msgpack size][8 B compressed size][zstd msgpack][binary buffers]."""
        import msgspec
        import zstandard

        unzip = zstandard.ZstdDecompressor()
        while not self._stop.is_set():
            try:
                raw = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception as exc:  # noqa: BLE001  (closed: by us at the end, or by the server: reported)
                if not self._stop.is_set():
                    self.error = f"{type(exc).__name__}: {exc}"
                return
            size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
            inner = msgspec.msgpack.decode(unzip.decompress(raw[16:16 + packed], max_output_size=size))
            self.frames += 1
            self.bytes += len(raw)
            for message in inner["messages"]:
                self.types[message["type"]] = self.types.get(message["type"], 0) + 1

    def send(self, message: Any) -> None:
        """Send one viser client -> server message (msgpack of its serializable dict, as the page sends it)."""
        import msgspec

        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def drag(self, name: str, position: np.ndarray, wxyz: np.ndarray, owner: str) -> None:
        """Drag gizmo `name` to position [m] / wxyz in its parent frame: drag start, one update, drag end."""
        from viser import _messages as M

        self.send(M.TransformControlsDragStartMessage(name=name, owner=owner))
        self.send(M.TransformControlsUpdateMessage(name=name, wxyz=tuple(float(v) for v in wxyz),
                                                   position=tuple(float(v) for v in position), owner=owner))
        self.send(M.TransformControlsDragEndMessage(name=name, owner=owner))

    def close(self) -> dict[str, Any]:
        """Stop reading, close the connection; what was received."""
        self._stop.set()
        self._thread.join(5)
        self.ws.close()
        return {"frames": self.frames, "bytes": self.bytes, "messages": sum(self.types.values()),
                "messages_by_type": dict(sorted(self.types.items(), key=lambda kv: -kv[1])), "error": self.error}


def _wait_until(predicate: Any, timeout: float) -> bool:
    """Poll predicate every 10 ms for up to timeout [s]; whether it came true."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def run_check(checkpoint: str | Path, device: str, *, hold: float = 4.0, free: float = 3.0,
              realtime: bool = True) -> dict[str, Any]:
    """The check (module doc) on device; the result dict that --out holds."""
    import torch
    import viser
    import warp as wp

    from duetwarp.playback.teleop import command_to_local
    from duetwarp.playback.viewer import LiveViewer

    t_build = time.perf_counter()
    lv = LiveViewer(checkpoint, device=device, port=0, realtime=realtime)
    build_s = time.perf_counter() - t_build
    client = None
    try:
        client = ViserClient(lv.port)
        connected = _wait_until(lambda: client.frames > 0, 30.0)
        stop = threading.Event()
        box: dict[str, Any] = {}

        def loop() -> None:
            """The viewer's own loop (real time), as play.py --viewer runs it."""
            try:
                box["stats"] = lv.run(stop=stop)
            except BaseException as exc:  # surfaced below
                box["error"] = exc

        worker = threading.Thread(target=loop, daemon=True)
        worker.start()
        owner = lv.server.scene._owner_id  # the server scope's owner (the page echoes it in every gizmo message)
        targets = []
        for offset in TARGET_OFFSETS:
            want = lv.teleop.home + np.asarray(offset, np.float64)
            pos, wxyz = command_to_local(want)
            client.drag(GIZMO_NAME, pos, wxyz, owner)
            # the drag start already sets the command (to the gizmo's pose before the drag): wait for the update's
            arrived = _wait_until(lambda: lv.teleop.snapshot()[3] == "gizmo"
                                  and np.allclose(lv.teleop.snapshot()[0], want, atol=1e-4), ARRIVE_S)
            ee = lv.teleop.snapshot()[0]
            t0, peak, reached, d = lv.sim_time, 0.0, None, math.nan
            while lv.sim_time - t0 < hold and "error" not in box:
                lv._last_readout = 0.0  # read-outs at the next step, not at READOUT_HZ
                time.sleep(SAMPLE_S)
                d = float(lv.last_readout.get("D", math.nan))
                peak = max(peak, d) if math.isfinite(d) else peak
                if reached is None and d < D_BOUND and peak >= D_BOUND:
                    reached = lv.sim_time - t0
            targets.append({"command": [round(float(v), 6) for v in ee], "arrived_over_websocket": arrived,
                            "D_peak": round(peak, 5),
                            "reached_s": None if reached is None else round(reached, 3), "D_end": round(d, 5)})
        stop.set()
        worker.join(30)
        if "error" in box:
            raise box["error"]
        rt = box["stats"]
        lv.realtime = False
        fr = lv.run(stop=_timer(free))
        readout = dict(lv.last_readout)
        received = client.close()
        client = None
    finally:
        if client is not None:
            client.close()
        lv.close()
    D_end = targets[-1]["D_end"]
    failures = [] if connected else ["the client received no frame within 30 s"]
    if received["error"] is not None:
        failures.append(f"the connection broke: {received['error']}")
    for k, t in enumerate(targets, start=1):
        if not t["arrived_over_websocket"]:
            failures.append(f"target {k}: the drag did not become the command")
        elif t["reached_s"] is None or t["reached_s"] > min(hold, FOLLOW_S):
            failures.append(f"target {k}: D stayed above {D_BOUND} m (peak {t['D_peak']} m)")
    if not D_end < D_BOUND:
        failures.append(f"D at the end {D_end} m >= {D_BOUND} m")
    if rt.falls:
        failures.append(f"{rt.falls} falls")
    dev = wp.get_device(lv.env.device)
    return {
        "device": str(lv.env.device), "device_name": dev.name, "checkpoint": str(checkpoint),
        "versions": {"viser": viser.__version__, "warp": wp.config.version, "torch": torch.__version__,
                     "newton": _version("newton")},
        "build_s": round(build_s, 2), "D_bound": D_BOUND, "follow_s": FOLLOW_S, "hold_s": hold,
        "targets": targets, "D_end": D_end,
        "realtime": {"steps": rt.steps, "wall_s": round(rt.wall_time, 3), "steps_per_s": round(rt.rate, 2),
                     "real_time_factor": round(rt.rate * lv.dt, 3),
                     "busy_ms_per_step": round(1e3 * rt.busy_time / max(rt.steps, 1), 3),
                     "capacity_steps_per_s": round(rt.capacity, 1)},
        "free_run": {"steps": fr.steps, "wall_s": round(fr.wall_time, 3),
                     "steps_per_s": round(fr.rate, 1) if fr.steps else None},
        "falls": rt.falls + fr.falls, "client": received, "last_readout": readout,
        "failures": failures, "passed": not failures,
    }


def _timer(seconds: float) -> threading.Event:
    """An event that is set `seconds` [s] of wall time from now."""
    ev = threading.Event()
    threading.Timer(max(0.0, seconds), ev.set).start()
    return ev


def _version(dist: str) -> str | None:
    """Installed version of a distribution, None if unknown."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def main(argv: list[str] | None = None) -> int:
    """CLI entry: 0 passed, 1 failed, 2 bad input (one error line)."""
    from duetwarp.cli import Parser, add_verbose, check_output_file, configure_output, print_error

    p = Parser(prog="viewer_check.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda:0", help="device of the viewer's env and policy: cpu, cuda, cuda:N")
    p.add_argument("--checkpoint", default=str(REPO / "checkpoints" / "go1_arx5_roboduet.pt"),
                   help="policy checkpoint (default: the shipped one)")
    p.add_argument("--hold", type=float, default=4.0, help="seconds of simulated time each target is held (the EE must "
                   "reach it within this and FOLLOW_S)")
    p.add_argument("--free", type=float, default=3.0, help="wall-clock seconds of the free-running (unpaced) part")
    p.add_argument("--out", default=None, help="JSON file of the result (written atomically)")
    add_verbose(p)
    args = p.parse_args(argv)
    configure_output(args.verbose)
    try:
        from duetwarp.playback.viewer import require_viser

        require_viser()
        if not (0 < args.hold < math.inf):
            raise ValueError(f"--hold must be > 0 s and finite, got {args.hold}")
        if not (0 <= args.free < math.inf):
            raise ValueError(f"--free must be >= 0 s and finite, got {args.free}")
        if not Path(args.checkpoint).is_file():
            raise ValueError(f"checkpoint not found: {args.checkpoint}")
        out = check_output_file(args.out, "--out", (".json",)) if args.out else None
        from duetwarp.simulation.physics import resolve_device

        device = resolve_device(args.device)
    except (RuntimeError, ValueError) as exc:
        return print_error(exc)
    res = run_check(args.checkpoint, device, hold=args.hold, free=args.free)
    text = json.dumps(res, indent=1)
    if out is not None:
        from duetwarp.evaluation.report import write_text_atomic

        write_text_atomic(out, text + "\n")
    rt, fr = res["realtime"], res["free_run"]
    reached = ", ".join("-" if t["reached_s"] is None else f"{t['reached_s']:.2f}" for t in res["targets"])
    verdict = "PASSED" if res["passed"] else "FAILED (" + "; ".join(res["failures"]) + ")"
    print(f"viewer check on {res['device']} ({res['device_name']}): {verdict}; "
          f"real time {rt['steps_per_s']} steps/s (busy {rt['busy_ms_per_step']} ms/step, capacity "
          f"{rt['capacity_steps_per_s']} steps/s), free-running {fr['steps_per_s']} steps/s; D < {D_BOUND} m after "
          f"[{reached}] s, D at the end {res['D_end']:.4f} m; client got {res['client']['frames']} frames "
          f"({res['client']['bytes'] / 2**20:.1f} MiB)", flush=True)
    return 0 if res["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
