"""duetwarp: RoboDuet (cooperative loco + arm PPO) on NVIDIA Warp + Newton (MuJoCo-Warp) + PyTorch.

``duetwarp.kernels`` and ``duetwarp.robots`` are the top-level ``kernels/`` and ``robots/`` folders: in a checkout
through the symlinks ``duetwarp/kernels -> ../kernels`` and ``duetwarp/robots -> ../robots`` (so a source run, an
editable install and an editor's "go to definition" all find them), in a wheel as copies.
"""

from __future__ import annotations

import os as _os

__version__ = "0.1.0"

_here = _os.path.dirname(_os.path.abspath(__file__))
for _name in ("kernels", "robots"):
    if not _os.path.isdir(_os.path.join(_here, _name)):
        raise ImportError(f"duetwarp/{_name} is not the folder ../{_name}: this checkout was made without symlinks "
                          "(git config core.symlinks true, then git checkout -- duetwarp), or install with pip install .")
