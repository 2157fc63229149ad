"""Host RNG states of a training process (torch CPU and CUDA, numpy, Python), saved in every checkpoint so that
``--resume`` continues exactly."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch


def host_rng_states() -> dict[str, Any]:
    """Host RNG states of torch (CPU and CUDA), numpy and Python."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None}


def restore_host_rng(rng: dict[str, Any]) -> None:
    """Host RNG states saved by host_rng_states (CUDA ones only where CUDA is present)."""
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    if rng.get("cuda") is not None and torch.cuda.is_available():
        n = min(len(rng["cuda"]), torch.cuda.device_count())
        for i in range(n):
            torch.cuda.set_rng_state(rng["cuda"][i], i)
