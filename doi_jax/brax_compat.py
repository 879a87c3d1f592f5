"""Compatibility of brax 0.14.2's training code with current JAX.

brax.training still calls `jax.device_put_replicated`, which JAX deprecated (0.10 raises on
access) and removed (0.11). `install()` defines an equivalent before brax.training is imported.
"""

from __future__ import annotations

import jax
import numpy as np


def _device_put_replicated(x, devices):
  """`x` stacked once per device on a new leading axis, each device holding its slice (pmap layout)."""
  devices = list(devices)
  # The axis is named as brax's pmap names it ("i"): an array placed under another name makes the first pmapped
  # call compile a second time.
  sharding = jax.sharding.NamedSharding(jax.sharding.Mesh(np.asarray(devices), ("i",)),
                                        jax.sharding.PartitionSpec("i"))

  def put(a):
    a = np.asarray(a)
    return jax.device_put(np.broadcast_to(a[None], (len(devices),) + a.shape), sharding)

  return jax.tree.map(put, x)


def install() -> None:
  """Defines `jax.device_put_replicated` where it is missing or deprecated away."""
  if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = _device_put_replicated
