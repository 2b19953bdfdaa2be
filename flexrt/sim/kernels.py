"""The generated kernel modules on disk and their compiled ``run`` functions (:mod:`flexrt.sim.compiled`).

A generated source is written once to the user's cache directory (``~/.cache/flexrt/kernels``, or
``FLEXRT_KERNEL_CACHE``; a temporary folder when that is not writable) under a name from its hash, and imported
from there, so that numba's on-disk cache (``cache=True``) finds its machine code in the next process.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

_KERNELS: dict[str, Any] = {}  # compiled runners by source


def _cache_dir() -> Path:
    env = os.environ.get("FLEXRT_KERNEL_CACHE")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "flexrt" / "kernels"
    try:
        base.mkdir(parents=True, exist_ok=True)
        probe = base / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return base
    except OSError:
        tmp = Path(tempfile.gettempdir()) / f"flexrt-kernels-{os.getuid()}"
        tmp.mkdir(parents=True, exist_ok=True)
        return tmp


def runner(source: str) -> Any:
    """The compiled ``run`` of a generated source (compiled once per process; machine code cached on disk)."""
    fn = _KERNELS.get(source)
    if fn is None:
        digest = hashlib.sha256(source.encode()).hexdigest()[:20]
        path = _cache_dir() / f"flexrt_kernel_{digest}.py"
        if not path.exists() or path.read_text() != source:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(source)
            tmp.replace(path)  # atomic: parallel workers never import a half-written module
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[path.stem] = module  # numba's cache finds the module of its functions by name
        spec.loader.exec_module(module)
        fn = _KERNELS[source] = module.run
    return fn
