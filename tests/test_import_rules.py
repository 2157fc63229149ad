"""The house's import rule: the tables, the PPO, the checkpoint format, the configs and deployment's export and
ship never import the simulator (Warp, Newton, MuJoCo-Warp, duetwarp.simulation's env and physics, the kernels), at
import time or when they run; nothing in the library imports the lab, the benchmarks or the entry-point scripts."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from cli_harness import script

REPO = Path(__file__).resolve().parents[1]
SIMULATOR = ("warp", "newton", "mujoco_warp", "duetwarp.simulation.env", "duetwarp.simulation.physics",
             "duetwarp.kernels")
"""Modules the light rooms must not reach."""
LIGHT = ("duetwarp.tables", "duetwarp.ppo", "duetwarp.checkpoint", "duetwarp.config", "duetwarp.recipes",
         "duetwarp.presets", "duetwarp.cli", "duetwarp.simulation.env_config", "duetwarp.learning.policy_io",
         "duetwarp.deployment.export", "duetwarp.deployment.ship", "duetwarp.evaluation.report")
"""Modules (or whole packages) that must stay free of the simulator."""


STRUCTURE = script("structure", REPO / "lab" / "analysis")
"""lab/analysis/structure.py: the one reader of the library's import graph (modules, module-level imports)."""
MODULES: dict[str, Path] = STRUCTURE.modules(REPO)
"""Every duetwarp module (kernels/ as duetwarp.kernels) -> its file."""


def import_closure(name: str) -> dict[str, str]:
    """{module: the module that first imported it} of everything a duetwarp module imports at import time,
    transitively (parents of a dotted module included, as Python imports them; a function's own imports run later
    and are checked by the runtime test)."""
    seen: dict[str, str] = {name: ""}
    todo = [name]
    while todo:
        cur = todo.pop()
        path = MODULES.get(cur)
        if path is None:
            continue
        for mod in STRUCTURE.module_imports(path, cur, set(MODULES), external=True):
            parts = mod.split(".")
            for i in range(1, len(parts) + 1):
                m = ".".join(parts[:i])
                if m not in seen:
                    seen[m] = cur
                    todo.append(m)
    return seen


def _light_modules() -> list[str]:
    """Every module of LIGHT (packages expanded to their modules)."""
    out = sorted(m for m in MODULES if any(m == n or m.startswith(n + ".") for n in LIGHT))
    assert all(any(m == n or m.startswith(n + ".") for m in out) for n in LIGHT), LIGHT
    return out


@pytest.mark.parametrize("module", _light_modules())
def test_light_rooms_do_not_import_the_simulator(module: str) -> None:
    """Import-time closure of every light module: no Warp, Newton, MuJoCo-Warp, env, physics or kernels."""
    closure = import_closure(module)
    bad = {m: by for m, by in closure.items() if any(m == s or m.startswith(s + ".") for s in SIMULATOR)}
    assert not bad, f"{module} imports the simulator: " + ", ".join(f"{m} (via {by})" for m, by in sorted(bad.items()))


def test_the_rule_sees_an_import_of_the_simulator() -> None:
    """The closure does find the simulator where it is imported (the env, through physics)."""
    closure = import_closure("duetwarp.simulation.env")
    assert "warp" in closure and "newton" in closure and "duetwarp.kernels.env_kernels" in closure


def test_export_runs_without_the_simulator(tmp_path: Path) -> None:
    """Exporting's whole path at run time — read the shipped checkpoint, rebuild its env config, build the
    deployable module and run it — in a fresh interpreter that never loads Warp or Newton."""
    code = (
        "import sys, torch\n"
        "from duetwarp.deployment.export import load_deploy_policy, sidecar\n"
        "from duetwarp.tables.robot_spec import get_robot\n"
        "from duetwarp.tables.obs_layout import LOCO_OBS_DIM, ARM_OBS_DIM\n"
        f"policy, ck = load_deploy_policy({str(REPO / 'checkpoints' / 'go1_arx5_roboduet.pt')!r})\n"
        "out = policy(torch.zeros(2, LOCO_OBS_DIM), torch.zeros(2, ARM_OBS_DIM))\n"
        "sidecar(ck, get_robot(ck['robot']), 'x')\n"
        "bad = [m for m in ('warp', 'newton', 'mujoco_warp') if m in sys.modules]\n"
        "print('LOADED', bad, out[0].shape[1])\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "LOADED [] 12" in res.stdout, res.stdout + res.stderr[-1000:]


def test_the_library_does_not_import_the_lab() -> None:
    """No duetwarp module imports lab/, benchmarks/ or the entry-point scripts."""
    offenders = []
    for f in sorted((REPO / "duetwarp").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            offenders += [f"{f.relative_to(REPO)}: {n}" for n in names
                          if n.split(".")[0] in ("lab", "benchmarks", "train", "evaluate", "play")]
    assert not offenders, offenders
