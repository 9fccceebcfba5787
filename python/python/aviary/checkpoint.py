"""Loading aviary checkpoints into numpy.

A checkpoint is a directory with ``config.json`` (format version, architecture and its
config, training step, metadata, and the size and SHA-256 of every file) and
``model.safetensors`` (the weights, named by module path, in PyTorch's layouts). Loading
verifies the checksums with the same Rust code the server uses.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aviary import _aviary


@dataclass
class Checkpoint:
    """One loaded checkpoint."""

    #: The checkpoint directory.
    path: Path
    #: ``config.json``, parsed.
    config: dict[str, Any]
    #: The weights by name (``stem.weight``, ``block1.bn1.running_mean``, ...).
    tensors: dict[str, np.ndarray] = field(repr=False)

    @property
    def architecture(self) -> str:
        """``resnet8``, ``unet``, ``pvn2-stage1``, ``pvn2-control``, ..."""
        return self.config["model"]["architecture"]

    @property
    def step(self) -> int:
        """Optimizer steps taken when it was saved."""
        return int(self.config["step"])

    @property
    def metadata(self) -> dict[str, Any]:
        """Free-form training metadata (losses, dataset, seed, ...)."""
        return self.config.get("metadata") or {}


def _is_checkpoint(d: Path) -> bool:
    return (d / "config.json").is_file() and (d / "model.safetensors").is_file()


def _newest(dirs: list[Path]) -> Path:
    def step(d: Path) -> int:
        try:
            return int(json.loads((d / "config.json").read_text())["step"])
        except (OSError, ValueError, KeyError, TypeError):
            return -1

    return max(dirs, key=lambda d: (step(d), d.name))


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Loads a checkpoint directory, or the newest checkpoint under a stage directory
    (``run/student`` holds ``step-N`` checkpoints). A training run's directory with several
    stages is refused, naming them, so the wrong network is never loaded silently."""
    p = Path(path)
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such checkpoint directory")
    if not _is_checkpoint(p):
        inside = sorted(d for d in p.iterdir() if d.is_dir() and _is_checkpoint(d))
        if inside:
            p = _newest(inside)
        else:
            stages = sorted(
                d.name
                for d in p.iterdir()
                if d.is_dir() and (_is_checkpoint(d) or any(map(_is_checkpoint, d.iterdir())))
            )
            if stages:
                raise ValueError(
                    f"{p}: holds the checkpoints of several stages; load one of "
                    + ", ".join(str(p / s) for s in stages)
                )
            raise FileNotFoundError(f"{p}: no checkpoint (config.json + model.safetensors)")
    config_json, tensors = _aviary.read_checkpoint(str(p))
    return Checkpoint(path=p, config=json.loads(config_json), tensors=dict(tensors))
