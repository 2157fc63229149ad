"""The library's structure from its own imports: rooms (duetwarp's subpackages and top-level modules, kernels/),
the arrows between rooms (module-level imports, counted per importing module), the floors they stack into, and
the largest files. Prints markdown; used to show the house before and after a reorganisation.

    python lab/analysis/structure.py [--repo DIR] [--largest 10]
"""

from __future__ import annotations

import argparse
import ast
from collections import defaultdict
from pathlib import Path


def room_of(module: str) -> str:
    """Room of a duetwarp module name: its subpackage (duetwarp.ppo, duetwarp.kernels, ...) or the module itself."""
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) >= 2 else module


def modules(repo: Path) -> dict[str, Path]:
    """duetwarp module name -> file, kernels/ mapped to duetwarp.kernels."""
    out: dict[str, Path] = {}
    for base, prefix in ((repo / "duetwarp", ("duetwarp",)), (repo / "kernels", ("duetwarp", "kernels"))):
        for f in sorted(base.rglob("*.py")):
            rel = f.relative_to(base).with_suffix("").parts
            if prefix == ("duetwarp",) and rel[0] in ("kernels", "robots"):  # the symlinks to the top-level folders
                continue
            parts = prefix + (rel[:-1] if rel[-1] == "__init__" else rel)
            out[".".join(parts)] = f
    return out


def module_imports(path: Path, name: str, known: set[str], *, external: bool = False) -> set[str]:
    """duetwarp modules (of known) a file imports when it is imported: module-level statements, guarded ones
    (if / try) included, relative imports resolved, ``from pkg import mod`` counted as pkg.mod where that is a
    module; external: also the other modules it names (warp, newton.solvers, ...)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        for n in ([node] if isinstance(node, (ast.Import, ast.ImportFrom)) else
                  [m for m in ast.walk(node) if isinstance(m, (ast.Import, ast.ImportFrom))]
                  if isinstance(node, (ast.If, ast.Try)) else []):
            if isinstance(n, ast.Import):
                named = [a.name for a in n.names]
                cands = named
            else:
                mod = n.module or ""
                if n.level:
                    mod = ".".join(package.split(".")[: len(package.split(".")) - n.level + 1] + ([mod] if mod else []))
                named = [mod]
                cands = [mod] + [f"{mod}.{a.name}" for a in n.names]
            out.update(c for c in cands if c in known)
            if external:
                out.update(c for c in named if c and not c.startswith("duetwarp"))
    return out


def structure(repo: Path) -> dict:
    """Rooms with lines and files, arrows between rooms, floors (longest path down) and every module's lines."""
    mods = modules(repo)
    lines = {m: len(p.read_text().splitlines()) for m, p in mods.items()}
    arrows: dict[tuple[str, str], int] = defaultdict(int)
    for m, p in mods.items():
        for dep in module_imports(p, m, set(mods)):
            a, b = room_of(m), room_of(dep)
            if a != b and b != "duetwarp":
                arrows[(a, b)] += 1
    rooms: dict[str, dict] = defaultdict(lambda: {"files": 0, "lines": 0})
    for m, n in lines.items():
        if m == "duetwarp":
            continue
        rooms[room_of(m)]["files"] += 1
        rooms[room_of(m)]["lines"] += n
    down: dict[str, set[str]] = defaultdict(set)
    for a, b in arrows:
        down[a].add(b)
    floor: dict[str, int] = {}

    def depth(r: str, stack: tuple[str, ...] = ()) -> int:
        if r in floor:
            return floor[r]
        if r in stack:  # a circle: counted once
            return 0
        floor[r] = 1 + max((depth(d, stack + (r,)) for d in down[r]), default=0)
        return floor[r]

    for r in rooms:
        depth(r)
    return {"rooms": dict(rooms), "arrows": dict(arrows), "floors": floor, "lines": lines}


def markdown(s: dict, largest: int) -> str:
    """The structure as markdown tables."""
    out = [f"rooms {len(s['rooms'])}, arrows between rooms {len(s['arrows'])} "
           f"({sum(s['arrows'].values())} module imports), floors {max(s['floors'].values())}", "",
           "| floor | room | files | lines | imports rooms |", "|---|---|---|---|---|"]
    for r in sorted(s["rooms"], key=lambda r: (-s["floors"][r], r)):
        deps = sorted(b for a, b in s["arrows"] if a == r)
        out.append(f"| {s['floors'][r]} | `{r}` | {s['rooms'][r]['files']} | {s['rooms'][r]['lines']} | "
                   + ", ".join(f"`{d.removeprefix('duetwarp.')}`" for d in deps) + " |")
    out += ["", "| largest modules | lines |", "|---|---|"]
    for m, n in sorted(s["lines"].items(), key=lambda kv: -kv[1])[:largest]:
        out.append(f"| `{m}` | {n} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """CLI entry."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[2])
    ap.add_argument("--largest", type=int, default=10)
    args = ap.parse_args(argv)
    print(markdown(structure(args.repo), args.largest))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
