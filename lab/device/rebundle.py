"""Re-cut the wheel bundles of ../shared/device/prepare-wheels.sh (.device/b1..b4) into bundles small enough to travel
beside this repository's tree in one device call (a call carries at most 64 MiB, tree included; the tree holds the
committed checkpoints, ~21 MiB on 2026-12-16).

    python lab/device/rebundle.py --src .device --dst .device/c --max-mib 36

writes .device/c1, .device/c2, ... of at most --max-mib each. Each wheel is cut into parts named
``<wheel>.part.NN`` (NN counts on across the bundles), so the device side reassembles exactly as before:
``for w in $(ls *.part.* | sed 's/\\.part\\.[0-9]*$//' | sort -u); do cat "$w".part.* > "$w"; done``.
Prints the carry list of each call.

``--lzma`` first rewrites every wheel's zip members with LZMA instead of deflate (same files, same RECORD hashes;
pip's zipfile reads LZMA members): warp's wheel shrinks from 142 to 101 MiB, so the bundles need fewer calls.

``--device-slim`` also leaves out what no device call imports (DEVICE_SLIM_WHEELS, DEVICE_SLIM_MEMBERS: usd-core, which
only `duetwarp/playback/record.py` needs and Newton imports under try/except; MuJoCo's experimental studio; the examples
and tests of warp and newton), dropping their lines from each wheel's RECORD too: 150.9 -> 114.6 MiB on 2026-12-16,
three calls instead of four.
"""

from __future__ import annotations

import argparse
import io
import re
import shutil
import sys
import zipfile
from pathlib import Path

PART = re.compile(r"^(?P<wheel>.+\.whl)\.part\.(?P<n>\d+)$")
"""Name of one part of a wheel in a bundle folder."""


DEVICE_SLIM_WHEELS = ("usd_core-",)
"""Name prefixes of the wheels --device-slim leaves out (usd-core: USD export in duetwarp/playback/record.py only)."""
DEVICE_SLIM_MEMBERS = ("mujoco/experimental/", "warp/examples/", "warp/tests/", "newton/examples/", "newton/tests/")
"""Member path prefixes --device-slim leaves out of the kept wheels (nothing train.py / evaluate.py imports)."""


def wheels(src: Path) -> dict[str, bytes]:
    """Every wheel of the bundle folders src/b*, reassembled from its parts in part order."""
    parts: dict[str, list[tuple[int, Path]]] = {}
    for f in sorted(src.glob("b*/*")):
        m = PART.match(f.name)
        if m:
            parts.setdefault(m["wheel"], []).append((int(m["n"]), f))
    if not parts:
        raise SystemExit(f"error: no <wheel>.part.NN files under {src}/b*")
    return {w: b"".join(p.read_bytes() for _, p in sorted(ps)) for w, ps in sorted(parts.items())}


def recompress_lzma(wheel: bytes, *, drop: tuple[str, ...] = ()) -> bytes:
    """The same wheel (members, order, names, dates, permissions, contents) with every member LZMA-compressed, less
    the members whose path starts with one of drop (and their lines in the RECORD)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(wheel)) as zi, zipfile.ZipFile(out, "w", compression=zipfile.ZIP_LZMA) as zo:
        for info in zi.infolist():
            if info.filename.startswith(drop):
                continue
            data = zi.read(info)
            if drop and info.filename.endswith(".dist-info/RECORD"):
                lines = data.decode().splitlines(keepends=True)
                data = "".join(ln for ln in lines if not ln.startswith(drop)).encode()
            member = zipfile.ZipInfo(info.filename, date_time=info.date_time)
            member.external_attr = info.external_attr
            member.compress_type = zipfile.ZIP_LZMA
            zo.writestr(member, data)
    return out.getvalue()


def rebundle(src: Path, dst_prefix: str, max_bytes: int, *, lzma: bool = False, slim: bool = False) -> list[Path]:
    """Cut the wheels of src/b* (LZMA-recompressed first if lzma; less DEVICE_SLIM_* if slim, which implies lzma)
    into folders dst_prefix1, dst_prefix2, ... of at most max_bytes each."""
    folders: list[Path] = []
    room = 0
    for old in Path(dst_prefix).parent.glob(Path(dst_prefix).name + "[0-9]*"):
        shutil.rmtree(old)
    for wheel, data in wheels(src).items():
        if slim and wheel.startswith(DEVICE_SLIM_WHEELS):
            continue
        if lzma or slim:
            data = recompress_lzma(data, drop=DEVICE_SLIM_MEMBERS if slim else ())
        off, n = 0, 0
        while off < len(data):
            if room == 0:
                folders.append(Path(f"{dst_prefix}{len(folders) + 1}"))
                folders[-1].mkdir(parents=True)
                room = max_bytes
            chunk = data[off:off + room]
            (folders[-1] / f"{wheel}.part.{n:02d}").write_bytes(chunk)
            off += len(chunk)
            room -= len(chunk)
            n += 1
    return folders


def main(argv: list[str] | None = None) -> int:
    """Command line of rebundle()."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", default=".device", help="folder holding prepare-wheels.sh's b1..b4")
    ap.add_argument("--dst", default=".device/c", help="prefix of the new bundle folders")
    ap.add_argument("--max-mib", type=float, default=36.0, help="largest bundle [MiB] (64 minus the tree, with room)")
    ap.add_argument("--lzma", action="store_true", help="recompress each wheel's members with LZMA (smaller)")
    ap.add_argument("--device-slim", action="store_true",
                    help="--lzma, less the wheels and members no device call imports (DEVICE_SLIM_*)")
    a = ap.parse_args(argv)
    if a.max_mib <= 0:
        print("error: --max-mib must be > 0", file=sys.stderr)
        return 2
    for f in rebundle(Path(a.src), a.dst, int(a.max_mib * 2**20), lzma=a.lzma, slim=a.device_slim):
        size = sum(p.stat().st_size for p in f.iterdir()) / 2**20
        print(f"{f}: {size:.1f} MiB, carry [\"{f}\"]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
