"""Checkpoints of a run's state: one file, written atomically, in a safe format (msgpack, no pickle).

A checkpoint holds any pytree of arrays (for :func:`evojax_rl.evolve` the ``GenerationCarry``: solver state,
observation and reward statistics, generation counter) together with JSON metadata: a format version, the
generation, a fingerprint of the run's configuration, the pytree's structure and library versions. Keys are
not stored: every random draw derives from the seed and the generation index, so a run resumed from a
checkpoint continues with exactly the numbers of an uninterrupted one.

Writing goes to a temporary file in the same directory, is flushed and fsynced, then renamed over the target
(``os.replace`` is atomic on POSIX and Windows): an interruption at any moment leaves either the old
checkpoint or the new one, never a torn file. Loading checks the format version, the configuration
fingerprint and every leaf's shape and dtype, and raises :class:`CheckpointError` with the reason;
it never writes.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from typing import Any, Sequence

import jax
import numpy as np

FORMAT_VERSION = 1
MAGIC = "evojax_rl-checkpoint"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, truncated, of another format or another run."""


def config_fingerprint(config: Any) -> str:
    """A stable hash of a JSON-serialisable configuration (key order does not matter)."""
    text = json.dumps(config, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _versions() -> dict[str, str]:
    import importlib.metadata as metadata
    found = {}
    for name in ("evojax_rl", "jax", "jaxlib", "brax"):
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def _describe(tree: Any) -> tuple[str, list[list]]:
    """(structure, [[shape, dtype], ...]); works on arrays and on ``jax.eval_shape`` templates alike."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return str(treedef), [[list(np.shape(leaf)), str(getattr(leaf, "dtype", None) or np.asarray(leaf).dtype)]
                          for leaf in leaves]


def save(path: str | os.PathLike, tree: Any, *, generation: int, config: Any = None,
         extra: dict | None = None) -> None:
    """Writes ``tree`` and its metadata to ``path`` atomically.

    Args:
      path: the checkpoint file (its directory must exist).
      tree: a pytree of arrays.
      generation: the number of generations the state has completed.
      config: the run's configuration (JSON-serialisable); its fingerprint is stored and checked on load.
      extra: more JSON-serialisable metadata to keep (e.g. wall time so far).
    """
    from flax import serialization

    path = os.fspath(path)
    structure, leaves_meta = _describe(tree)
    meta = {"magic": MAGIC, "format_version": FORMAT_VERSION, "generation": int(generation),
            "config_fingerprint": config_fingerprint(config), "structure": structure,
            "leaves": leaves_meta, "versions": _versions(), "extra": extra or {}}
    leaves = [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(tree)]
    payload = serialization.msgpack_serialize({"meta": json.dumps(meta), "leaves": {
        str(i): leaf for i, leaf in enumerate(leaves)}})
    write_atomically(path, payload)


def write_atomically(path: str | os.PathLike, data: bytes | str) -> None:
    """Writes ``data`` to ``path`` so that an interruption leaves the old file or the new one, never a torn one:
    a temporary file in the same directory, flushed and fsynced, then renamed over ``path``."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(prefix=".tmp-", dir=directory)
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data.encode() if isinstance(data, str) else data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata of a checkpoint file, after checking that the file is whole and of this format."""
    return _read(path)[0]


def _read(path):
    from flax import serialization

    path = os.fspath(path)
    if not os.path.exists(path):
        raise CheckpointError(f"no checkpoint at {path}")
    with open(path, "rb") as file:
        payload = file.read()
    try:
        content = serialization.msgpack_restore(payload)
        meta = json.loads(content["meta"])
        leaves = content["leaves"]
    except Exception as error:  # msgpack raises several types for torn or foreign files
        raise CheckpointError(f"checkpoint {path} is corrupt or truncated ({type(error).__name__}: {error})") \
            from None
    if meta.get("magic") != MAGIC:
        raise CheckpointError(f"{path} is not an evojax_rl checkpoint")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {path} has format version {meta.get('format_version')}, this "
                              f"evojax_rl reads version {FORMAT_VERSION}")
    if len(leaves) != len(meta["leaves"]):
        raise CheckpointError(f"checkpoint {path} is corrupt: {len(leaves)} arrays, metadata lists "
                              f"{len(meta['leaves'])}")
    return meta, [leaves[str(i)] for i in range(len(leaves))]


def load(path: str | os.PathLike, template: Any, *, config: Any = None, also_accept: Sequence[Any] = (),
         any_config: bool = False) -> tuple[Any, dict]:
    """Reads a checkpoint into the structure of ``template``; returns ``(tree, metadata)``.

    Raises :class:`CheckpointError` if the file is missing, corrupt or truncated, of another format version,
    written by a run with another configuration (fingerprint of ``config``, or of one of ``also_accept``: the
    forms older code gave the same configuration), or of another structure, shape or dtype than ``template``
    (e.g. another solver or population size). ``any_config=True`` skips the configuration check only (to start
    a variant from another run's state; the structure is still checked).
    """
    meta, leaves = _read(path)
    accepted = {config_fingerprint(form) for form in (config, *also_accept)}
    if not any_config and meta["config_fingerprint"] not in accepted:
        raise CheckpointError(f"checkpoint {os.fspath(path)} was written by a run with another configuration "
                              f"(fingerprint {meta['config_fingerprint']}, this run "
                              f"{config_fingerprint(config)}); resume with the same config")
    structure, expected = _describe(template)
    if structure != meta["structure"] or expected != meta["leaves"]:
        raise CheckpointError(f"checkpoint {os.fspath(path)} does not match this run's state: stored "
                              f"{len(meta['leaves'])} arrays {meta['leaves'][:3]}..., expected {len(expected)} "
                              f"{expected[:3]}...")
    for index, (leaf, (shape, dtype)) in enumerate(zip(leaves, expected)):
        if list(np.shape(leaf)) != shape or str(np.asarray(leaf).dtype) != dtype:
            raise CheckpointError(f"checkpoint {os.fspath(path)} is corrupt: array {index} has shape "
                                  f"{np.shape(leaf)} {np.asarray(leaf).dtype}, expected {shape} {dtype}")
    treedef = jax.tree_util.tree_structure(template)
    tree = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(leaf) for leaf in leaves])
    return tree, meta
