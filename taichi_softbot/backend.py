"""The Taichi runtime: one per process, chosen by arch (cpu, cuda, vulkan, metal) and precision."""
from __future__ import annotations

import contextlib
import os
import sys
from collections import OrderedDict

from .errors import SimulationError

ARCHS = ("cpu", "cuda", "vulkan", "metal", "gpu")

_state: dict = {"key": None, "generation": 0}


def init(arch: str = "cpu", precision: str = "f64", threads: int | None = None) -> int:
    """Start (or restart, if the settings changed) Taichi; returns a generation number that
    changes on every restart, so that engines know their fields were freed."""
    import taichi as ti

    if arch not in ARCHS:
        raise SimulationError(f"unknown arch '{arch}'; known: {', '.join(ARCHS)}")
    if precision not in ("f32", "f64"):
        raise SimulationError(f"unknown precision '{precision}'; known: f32, f64")
    threads = threads or int(os.environ.get("TAICHI_SOFTBOT_THREADS", "0")) or None
    if threads is not None and not 1 <= int(threads) <= 1024:
        raise SimulationError(f"threads must be between 1 and 1024, got {threads}")
    fast = fast_math()
    key = (arch, precision, threads, fast)
    if _state["key"] == key:
        return _state["generation"]
    kwargs = dict(arch=getattr(ti, arch), default_fp=getattr(ti, precision),
                  default_ip=ti.i32, offline_cache=True, fast_math=fast)
    if threads and arch == "cpu":
        kwargs["cpu_max_num_threads"] = threads
    if _state["key"] is not None:
        ti.reset()
    with contextlib.redirect_stdout(sys.stderr):  # ti.init prints "Starting on arch" to stdout
        ti.init(**kwargs)
    if arch != "cpu" and ti.lang.impl.current_cfg().arch == ti.cpu:
        raise SimulationError(f"arch '{arch}' is not available on this machine")
    _state["key"] = key
    _state["generation"] += 1
    return _state["generation"]


def fast_math() -> bool:
    """Whether kernels are compiled with fast math (the default). TAICHI_SOFTBOT_FAST_MATH=0
    turns it off: forward runs cost more, and CPU gradients become the same bits in every
    process (with fast math their last bits follow the memory alignment of each process's
    fields; docs/gradients.md, "Determinism"). Worker processes inherit the variable."""
    raw = os.environ.get("TAICHI_SOFTBOT_FAST_MATH", "1").strip().lower()
    if raw not in ("0", "1", "true", "false", "yes", "no", "on", "off"):
        raise SimulationError(f"TAICHI_SOFTBOT_FAST_MATH must be 0 or 1, got {raw!r}")
    return raw in ("1", "true", "yes", "on")


def current() -> tuple | None:
    return _state["key"]


def generation() -> int:
    return _state["generation"]


class RuntimeCache:
    """Objects that hold Taichi fields (engines, adjoint runners), kept for reuse under a key:
    the `size` most recently used of the current runtime. Those of an earlier runtime (their
    fields freed by a restart) are dropped on the next build."""

    def __init__(self, size: int):
        self.size = int(size)
        self._items: OrderedDict = OrderedDict()

    def get(self, key, build):
        """The object for `key` in the current runtime, `build()` on first use."""
        k = (_state["generation"], key)
        if k in self._items:
            self._items.move_to_end(k)
            return self._items[k]
        for old in [o for o in self._items if o[0] != k[0]]:
            del self._items[old]
        while len(self._items) >= self.size:
            self._items.popitem(last=False)          # the least recently used, and its fields
        obj = self._items[k] = build()
        return obj

    def __len__(self) -> int:
        return len(self._items)
