"""Checkpoints of a run: one atomic ``.npz`` with arrays, the configuration's hash and the finished stages.

A checkpoint is written after every chunk of policy-search updates and after every finished stage
(:mod:`jaxhybrid.paper.experiment`). A run started again in the same folder with the same
configuration resumes from it; a checkpoint of another configuration (hash mismatch) or a damaged
file is refused with :class:`CheckpointError` naming the file, never loaded silently.

File layout: every array under its own name (``search/theta``, ``gradient/trace/cost``, ...) and
``__meta__``, a JSON string: ``{"format": 1, "config_hash": ..., "config": ..., "stages": {...}}``.
``allow_pickle=False`` both ways.

Examples:
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> from jaxhybrid.app import checkpoint
    >>> h = checkpoint.config_hash({"seed": 0})
    >>> path = Path(tempfile.mkdtemp()) / "checkpoint.npz"
    >>> _ = checkpoint.save(path, h, {"search/theta": np.zeros(3)}, {"search": {"chunk": 1}})
    >>> ck = checkpoint.load(path, h)
    >>> ck.stages["search"]["chunk"], ck.arrays["search/theta"].shape
    (1, (3,))
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxhybrid._files import atomic_write
from jaxhybrid.demos.readers import npz_arrays
from jaxhybrid.errors import InvalidInputError, JaxHybridError

FORMAT = 1
META = "__meta__"


class CheckpointError(JaxHybridError):
    """A checkpoint that must not be resumed from (another configuration, damaged, unknown format)."""


class Checkpoint(NamedTuple):
    """A loaded checkpoint.

    Attributes:
        arrays: name -> NumPy array, as saved.
        stages: stage name -> its JSON record (e.g. ``{"chunk": 3, "done": False}``).
        config: the configuration the checkpoint was written for (a plain dict).
        path: the file it came from.
    """

    arrays: dict
    stages: dict
    config: dict
    path: Path


def config_hash(cfg: dict) -> str:
    """A stable 16-hex-digit hash of a JSON-able configuration (key order does not matter)."""
    text = json.dumps(cfg, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def save(path, cfg_hash: str, arrays: dict, stages: dict, config: dict | None = None) -> Path:
    """Write the checkpoint atomically (a temporary file beside ``path``, fsync, rename).

    Args:
        path: the ``.npz`` file.
        cfg_hash: :func:`config_hash` of the run's configuration.
        arrays: name -> array (NumPy or JAX; typed PRNG keys must be passed as ``jax.random.key_data``).
        stages: stage name -> JSON-able record of its progress.
        config: the configuration itself, kept for a person reading a refused checkpoint.
    """
    path = Path(path)
    meta = {"format": FORMAT, "config_hash": cfg_hash, "stages": stages, "config": config or {}}
    data = {k: np.asarray(v) for k, v in arrays.items()}
    if META in data:
        raise ValueError(f"{META} is a reserved name")
    data[META] = np.asarray(json.dumps(meta, default=str))
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **data)
    return path


def load(path, cfg_hash: str | None) -> Checkpoint | None:
    """The checkpoint at ``path``, or ``None`` when there is no file.

    Args:
        path: the ``.npz`` file.
        cfg_hash: the hash the checkpoint must carry; ``None`` skips the check (reading only).

    Raises:
        CheckpointError: the file is damaged or not a checkpoint, or was written for another
            configuration (its hash differs); the message names the file.
    """
    path = Path(path)
    if not path.exists():
        return None
    advice = "refusing to resume from it. Delete it to start over, or use a fresh run folder."
    try:
        arrays = {k: np.array(v) for k, v in npz_arrays(path, "a jaxhybrid checkpoint (an npz archive)").items()}
    except InvalidInputError as exc:  # missing, empty, a folder, truncated, not a zip, a pickled member: in words
        raise CheckpointError(f"checkpoint {str(exc).split(': ', 1)[1]}; {advice}") from None
    try:
        if META not in arrays:
            raise KeyError(f"no {META!r} record; the file has: {', '.join(sorted(arrays)) or 'nothing'}")
        meta = json.loads(str(arrays.pop(META)))
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"unknown checkpoint format {meta.get('format') if isinstance(meta, dict) else meta!r}")
        stages, stored = meta["stages"], meta["config_hash"]
        if not isinstance(stages, dict) or not isinstance(stored, str):
            raise TypeError(f"'stages' must be a mapping and 'config_hash' a string, got {type(stages).__name__} and "
                            f"{type(stored).__name__}")
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path} is damaged or not a jaxhybrid checkpoint ({type(exc).__name__}: "
                              f"{exc}); {advice}") from None
    if cfg_hash is not None and stored != cfg_hash:
        raise CheckpointError(f"checkpoint {path} was written for another configuration (hash {stored}, this run's "
                              f"is {cfg_hash}); refusing to resume from it. Run with that configuration (kept in "
                              "the file and in .hydra/ beside it), or use a fresh run folder.")
    return Checkpoint(arrays=arrays, stages=stages, config=meta.get("config", {}), path=path)


def put_tree(arrays: dict, prefix: str, tree) -> None:
    """Store a NamedTuple of arrays (nested NamedTuples allowed) under ``prefix/<field>``."""
    for name in tree._fields:
        value = getattr(tree, name)
        if hasattr(value, "_fields"):
            put_tree(arrays, f"{prefix}/{name}", value)
        else:
            arrays[f"{prefix}/{name}"] = np.asarray(value)


def get_tree(arrays: dict, prefix: str, cls):
    """The NamedTuple ``cls`` stored by :func:`put_tree` under ``prefix`` (flat NamedTuples)."""
    try:
        return cls(**{name: arrays[f"{prefix}/{name}"] for name in cls._fields})
    except KeyError as exc:
        raise CheckpointError(f"checkpoint lacks {exc.args[0]!r}; refusing to resume from it") from None
