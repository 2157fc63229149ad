"""duetwarp: RoboDuet (cooperative loco + arm PPO) on NVIDIA Warp + Newton (MuJoCo-Warp) + PyTorch."""

from __future__ import annotations

import os as _os

__version__ = "0.1.0"

# In a source checkout run without installation (e.g. `python train.py` from the repo root), the
# top-level `kernels/` and `robots/` folders are not yet mapped to `duetwarp.kernels` /
# `duetwarp.robots` (pyproject's package-dir does that on install); extend the package path so they are.
_root = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if _os.path.isfile(_os.path.join(_root, "kernels", "env_kernels.py")) and _root not in __path__:
    __path__.append(_root)
