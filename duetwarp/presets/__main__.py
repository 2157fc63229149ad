"""``python -m duetwarp.presets [NAME]``: list the shipped presets (name, version, doc), or print one's settings as
a new run resolves them (the recipe's switches applied)."""

from __future__ import annotations

import json
import sys


def main(argv: list[str] | None = None) -> int:
    """List the presets, or show the named one; an unknown name is one error line and exit code 2."""
    import argparse
    import dataclasses

    from duetwarp.cli import Parser, print_error
    from duetwarp.presets import PresetError, load_preset, preset_names, resolve_preset

    ap = Parser(prog="python -m duetwarp.presets", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("name", nargs="?", help="a preset to show: its file's settings and the resolved TrainConfig")
    a = ap.parse_args(argv)
    try:
        if a.name is None:
            for name in preset_names():
                p = load_preset(name)
                print(f"{name} (version {p.version}): {p.doc}")
            return 0
        p = load_preset(a.name)
        cfg = resolve_preset(a.name)
    except PresetError as exc:
        return print_error(exc)
    print(json.dumps({"preset": p.name, "preset_version": p.version, "doc": p.doc, "settings": p.settings,
                      "resolved": dataclasses.asdict(cfg)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
