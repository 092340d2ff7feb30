"""Traced programs kept on disk (``jax.export``), so that a warm run skips tracing and lowering.

JAX's persistent compilation cache skips XLA compilation on a warm run, but every run still traces
the Python function and lowers it to StableHLO before it can look the compiled program up. This
module serialises the *traced* program (:func:`jax.export.export`) next to the compilation cache,
keyed by a name, the caller's key (e.g. a hash of the run's configuration), the arguments' pytree
structure, shapes and dtypes, the JAX version and a digest of the jaxhybrid sources. A warm run
deserialises it and compiles the small wrapper around it, which the persistent cache then serves.

Typed PRNG keys are passed as their raw key data inside the exported program (``jax.random.key_data``
/ ``wrap_key_data``), since exported signatures hold plain arrays.

A damaged or foreign file is ignored (re-exported and rewritten atomically), never an error; the
files are read with an unpickler that resolves only jax and jaxhybrid classes.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import pickle
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

_log = logging.getLogger("jaxhybrid.app.export_cache")
SUFFIX = ".jaxexport"


PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # jaxhybrid/, every subpackage


def source_files() -> list[Path]:
    """Every ``.py`` file of the installed jaxhybrid package, in a fixed order."""
    return sorted(PACKAGE_ROOT.rglob("*.py"))


@lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 of :func:`source_files` (a change to any jaxhybrid source misses the cache)."""
    root = PACKAGE_ROOT
    h = hashlib.sha256()
    for p in source_files():
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


class _TreeUnpickler(pickle.Unpickler):
    """Reads the program files only: a dict of bytes and a pytree structure. Classes are resolved
    only from jax/jaxlib (``PyTreeDef``, the registry) and jaxhybrid (the result NamedTuples), so a
    foreign file in the cache folder cannot run code on load; anything else is a damaged file."""

    _JAX = {("jaxlib._jax.pytree", "PyTreeDef"), ("jax._src.tree_util", "default_registry")}

    def find_class(self, module, name):
        # a dotted name ("os.system" inside a jax module) would reach any attribute: refused; of jaxhybrid,
        # only the NamedTuple result types (a pytree node), of jax only the tree definition and its registry
        if "." not in name and (module, name) in self._JAX:
            return super().find_class(module, name)
        if "." not in name and module.split(".")[0] == "jaxhybrid":
            obj = super().find_class(module, name)
            if isinstance(obj, type) and issubclass(obj, tuple) and hasattr(obj, "_fields"):
                return obj
        raise pickle.UnpicklingError(f"refusing {module}.{name} in an exported-program file")


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _signature(name: str, key: str, in_tree, leaves) -> str:
    parts = [name, key, str(in_tree), jax.__version__, source_digest()]
    for x in leaves:
        x = jax.numpy.asarray(x) if not hasattr(x, "dtype") else x
        parts.append(f"{tuple(x.shape)}:{x.dtype}")
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:24]


def compile_exported(fn: Callable, args: tuple, *, name: str, key: str, folder: str | os.PathLike | None
                     ) -> tuple[Callable, bool]:
    """``fn`` compiled for ``args``, through a serialised traced program in ``folder``.

    Args:
        fn: a pure function of the pytree ``args``.
        args: example arguments (their shapes, dtypes and structure are the signature).
        name: a readable name (part of the file name).
        key: what else decides the program: everything ``fn`` closes over (e.g. a configuration hash).
        folder: where the programs live; ``None`` compiles directly (no export).

    Returns:
        ``(compiled, hit)``: a callable taking arguments like ``args`` (same pytree) and returning
        ``fn``'s output pytree, and whether the traced program came from disk.
    """
    if folder is None:
        return jax.jit(fn).lower(*args).compile(), False
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    is_key = [_is_key(x) for x in leaves]
    impls = [jax.random.key_impl(x) if k else None for x, k in zip(leaves, is_key)]
    raw = [jax.random.key_data(x) if k else x for x, k in zip(leaves, is_key)]
    path = Path(folder) / f"{name}-{_signature(name, key, in_tree, leaves)}{SUFFIX}"
    exported, out_tree, hit = None, None, False
    if path.exists():
        try:
            blob = _TreeUnpickler(io.BytesIO(path.read_bytes())).load()
            exported, out_tree = jax.export.deserialize(bytearray(blob["exported"])), blob["out_tree"]
            hit = True
        except Exception as exc:  # a damaged or foreign file: export again
            _log.warning("ignoring the exported program %s (%s); tracing again", path, exc)
            exported = None
    if exported is None:
        box: dict[str, Any] = {}

        def flat(*raw_leaves):
            full = [jax.random.wrap_key_data(x, impl=impl) if k else x for x, k, impl in zip(raw_leaves, is_key, impls)]
            out = fn(*jax.tree_util.tree_unflatten(in_tree, full))
            out_leaves, box["out_tree"] = jax.tree_util.tree_flatten(out)
            return out_leaves

        specs = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in raw]
        exported = jax.export.export(jax.jit(flat))(*specs)
        out_tree = box["out_tree"]
        try:
            from jaxhybrid._files import atomic_write

            path.parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(path) as tmp:
                Path(tmp).write_bytes(pickle.dumps({"exported": bytes(exported.serialize()), "out_tree": out_tree}))
        except Exception as exc:  # the cache is an optimisation: a read-only folder is not an error
            _log.warning("could not keep the exported program in %s (%s)", path, exc)
    compiled = jax.jit(exported.call).lower(*raw).compile()

    def call(*call_args):
        call_leaves = jax.tree_util.tree_leaves(call_args)
        call_raw = [jax.random.key_data(x) if k else x for x, k in zip(call_leaves, is_key)]
        return jax.tree_util.tree_unflatten(out_tree, compiled(*call_raw))

    return call, hit
