"""Import a module that imports ``name`` without loading ``name`` until it is used.

rosbags' rosbag2 package imports its sqlite3 storage, which imports apsw (an SQLite extension
module, ~0.1 s of CPU to load) at import time and uses it only when a sqlite3 bag is opened or
written. The bag writer (``vbi-ros simulate``, ``record``) writes MCAP only, so it imports rosbags
inside :func:`deferred`: while the block runs, ``sys.modules[name]`` is a stand-in module, so the
importing modules bind the stand-in; on its first attribute access the stand-in imports the real
module and takes over its namespace (every later access is a plain lookup). After the block the
stand-in leaves ``sys.modules``, so any other ``import name`` gets the real module.
(``importlib.util.LazyLoader`` cannot do this: it needs a loader with ``exec_module``, which an
extension module's is not.)
"""
from __future__ import annotations

import contextlib
import importlib
import sys
import types
from collections.abc import Iterator

__all__ = ["deferred"]


class _Deferred(types.ModuleType):
    """A module that imports its real namesake on first use."""

    def __getattr__(self, attr: str):
        if attr.startswith("__") and attr.endswith("__"):
            raise AttributeError(attr)      # import machinery probing dunders: not a use
        if sys.modules.get(self.__name__) is self:
            del sys.modules[self.__name__]
        real = importlib.import_module(self.__name__)
        self.__dict__.update(real.__dict__)
        return getattr(real, attr)


@contextlib.contextmanager
def deferred(name: str) -> Iterator[None]:
    """Within the block, ``import name`` binds a stand-in that loads ``name`` on first use
    (nothing changes when ``name`` is already imported)."""
    if name in sys.modules:
        yield
        return
    stub = _Deferred(name)
    sys.modules[name] = stub
    try:
        yield
    finally:
        if sys.modules.get(name) is stub:
            del sys.modules[name]
