"""JAX set-up shared by the package: float64 by default and the persistent compilation cache.

Importing :mod:`quadctl` calls :func:`configure` once. Set ``QUADCTL_FLOAT32=1`` to keep JAX's float32 default
(not validated for the paper's tolerances), and ``QUADCTL_CACHE_DIR`` to move the compilation cache
(default ``~/.cache/quadctl/jax``; an empty value disables it).

On a CPU, XLA sees one device by default and a batch runs on one core. Unless ``XLA_FLAGS`` already sets
``--xla_force_host_platform_device_count``, quadctl asks for ``QUADCTL_HOST_DEVICES`` host devices (default: the
number of cores) so :mod:`quadctl.batch` can shard a batch over all of them. This must happen before JAX starts
its backend, i.e. import quadctl before running any JAX computation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import jax

_CONFIGURED = False


def configure() -> None:
    """Enable float64 and the persistent compilation cache (idempotent)."""
    global _CONFIGURED
    if _CONFIGURED:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = int(os.environ.get("QUADCTL_HOST_DEVICES", os.cpu_count() or 1))
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={max(1, n)}".strip()
    if os.environ.get("QUADCTL_FLOAT32", "") != "1":
        jax.config.update("jax_enable_x64", True)
    cache = os.environ.get("QUADCTL_CACHE_DIR", str(Path.home() / ".cache" / "quadctl" / "jax"))
    if cache:
        try:
            Path(cache).mkdir(parents=True, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        except OSError:  # read-only home: run without the cache
            pass
    _CONFIGURED = True


def static(default: Any = None, **kwargs: Any) -> Any:
    """A dataclass field that JAX treats as static (hashable metadata, not a traced leaf)."""
    if default is None and "default_factory" not in kwargs:
        return field(metadata={"static": True}, **kwargs)
    return field(default=default, metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type) -> type:
    """Freeze ``cls`` as a dataclass and register it as a JAX pytree.

    Fields made with :func:`static` are metadata (compile-time constants); all others are leaves, so the object
    can cross ``jit``, ``vmap`` (batch axes leading), ``lax.scan`` and ``grad``.
    """
    cls = dataclass(frozen=True)(cls)
    data = [f.name for f in fields(cls) if not f.metadata.get("static", False)]
    meta = [f.name for f in fields(cls) if f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
