"""Batched calls spread over the local devices along their batch axis (``jax.sharding``).

A study of B environments plans all B beliefs in one ``vmap`` call. With D local devices
the batch is padded to a multiple of D (the last element repeated), placed with a
:class:`jax.sharding.NamedSharding` that splits axis 0 over a one-axis
:class:`jax.sharding.Mesh` (axis name :data:`BATCH_AXIS`) and the unbatched arguments
replicated, and :func:`jax.shard_map` runs the vmapped function on each device's share
(no device loop here; the padding is cut off the outputs). Each device runs its own
program: the vmapped while loops of the solvers stop per device instead of waiting, step
by step, on an all-reduce of every device's loop condition, as XLA's automatic
partitioning of one vmapped program would. With B/D elements per device each runs the
per-element program of a single-device call at batch B/D; XLA may still round the
partitioned module differently in the last bits, and the planner's iterative solvers
can carry such differences into different local minima (see the slow sharding test).

On one device this is ``jax.jit(jax.vmap(f))``. Over several hosts, each process
(``jax.distributed``) takes its own share of the environments (:func:`process_share`) and
shards it over its local devices; nothing crosses hosts inside a call.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["BATCH_AXIS", "BatchMesh", "batch_mesh", "pad_batch", "process_share", "sharded_vmap"]

BATCH_AXIS = "batch"


class BatchMesh(NamedTuple):
    """A one-axis mesh over the devices that share a batch, with its two placements."""
    mesh: Mesh
    split: NamedSharding       # axis 0 over the devices
    replicated: NamedSharding  # a copy on every device

    @property
    def size(self) -> int:
        return self.mesh.devices.size


def batch_mesh(devices: Sequence[Any] | None = None) -> BatchMesh:
    """The mesh over ``devices`` (default: this process's local devices).

    Raises:
      ValueError: for an empty device list.
    """
    devices = list(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices must name at least one device")
    mesh = Mesh(np.asarray(devices), (BATCH_AXIS,))
    return BatchMesh(mesh, NamedSharding(mesh, PartitionSpec(BATCH_AXIS)), NamedSharding(mesh, PartitionSpec()))


def pad_batch(tree, multiple: int):
    """``(padded, n)``: every leaf's axis 0 (length n) padded to the next multiple of
    ``multiple`` by repeating its last element (real values, so padded lanes compute
    nothing undefined)."""
    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        return tree, 0
    n = int(np.shape(leaves[0])[0])
    extra = -n % multiple

    def pad(x):
        if extra == 0:
            return x
        x = jax.numpy.asarray(x)
        return jax.numpy.concatenate([x, jax.numpy.repeat(x[-1:], extra, axis=0)])

    return jax.tree_util.tree_map(pad, tree), n


def sharded_vmap(fn: Callable, in_axes: Sequence[int | None], mesh: BatchMesh | None = None) -> Callable:
    """``jax.jit(jax.vmap(fn, in_axes))`` with the batch split over ``mesh`` (module docstring).

    Args:
      fn: the per-element function.
      in_axes: per positional argument, 0 (batched along axis 0) or None (shared); a
        None argument value is passed through.
      mesh: the devices (default :func:`batch_mesh` of the local devices, made at the
        first call).

    Returns:
      ``call(*args)`` with outputs batched along axis 0, of the callers' batch length.

    Raises:
      ValueError: if ``in_axes`` has an axis other than 0 or None or batches nothing; at a
        call, for another number of arguments than ``in_axes`` has, and on several
        devices for batched arguments without one common, non-zero leading length.
    """
    in_axes = tuple(in_axes)
    if any(a not in (0, None) for a in in_axes) or all(a is None for a in in_axes):
        raise ValueError(f"in_axes must be 0 or None per argument with at least one 0, got {in_axes}")
    vmapped = jax.vmap(fn, in_axes=in_axes)
    batched = jax.jit(vmapped)
    held = {"mesh": mesh, "split": None}

    def split_call(m: BatchMesh):
        if held["split"] is None:
            specs = tuple(PartitionSpec(BATCH_AXIS) if a == 0 else PartitionSpec() for a in in_axes)
            held["split"] = jax.jit(jax.shard_map(vmapped, mesh=m.mesh, in_specs=specs,
                                                  out_specs=PartitionSpec(BATCH_AXIS), check_vma=False))
        return held["split"]

    def call(*args):
        if len(args) != len(in_axes):
            raise ValueError(f"in_axes has {len(in_axes)} entries for {len(args)} arguments")
        m = held["mesh"] = held["mesh"] or batch_mesh()
        if m.size == 1:
            return batched(*args)
        split = [a for a, ax in zip(args, in_axes) if ax == 0]
        sizes = {int(np.shape(x)[0]) for x in jax.tree_util.tree_leaves(split)}
        if len(sizes) != 1 or 0 in sizes:
            raise ValueError(f"batched arguments must share one non-zero leading axis, got lengths {sorted(sizes)}")
        padded, n = pad_batch(split, m.size)
        padded = iter(jax.device_put(padded, m.split))
        placed = [next(padded) if ax == 0 else (None if a is None else jax.device_put(a, m.replicated))
                  for a, ax in zip(args, in_axes)]
        out = split_call(m)(*placed)
        return jax.tree_util.tree_map(lambda x: x[:n], out)

    return call


def process_share(first: int, end: int, index: int | None = None, count: int | None = None) -> tuple[int, int]:
    """This process's contiguous share ``[a, b)`` of the items ``first..end-1`` among
    ``count`` processes (default ``jax.process_index()`` of ``jax.process_count()``; one
    process gets the whole range).

    Raises:
      ValueError: if ``end < first`` or the index is outside ``0..count-1``.
    """
    index = jax.process_index() if index is None else int(index)
    count = jax.process_count() if count is None else int(count)
    if end < first:
        raise ValueError(f"end ({end}) must not be below first ({first})")
    if count < 1 or not 0 <= index < count:
        raise ValueError(f"index must lie in 0..count-1, got index {index} of count {count}")
    bounds = np.linspace(first, end, count + 1).round().astype(int)
    return int(bounds[index]), int(bounds[index + 1])
