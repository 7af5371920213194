"""Start-up cost of SciPy >= 1.16 in the command-line tools and the nodes.

SciPy 1.16/1.17 tags its public functions with ``scipy._lib._array_api.xp_capabilities``, a
decorator that, at import time, parses each tagged function's numpydoc docstring
(``scipy._lib._docscrape.FunctionDoc``) to append a table of supported array backends to it.
``import scipy.signal`` (which imports scipy.stats, scipy.optimize and scipy.linalg too) parses
about 650 docstrings that way, a third to a half of its import CPU, paid by every node start and
every command that needs SciPy's signal or optimisation code (``vbi-ros detect`` itself needs
neither: :mod:`vbi_ros.dsp.iir`, :mod:`vbi_ros.dsp.fftconv`, :mod:`vbi_ros.dsp.spline`; the axle-hop fit of
a long road imports them lazily). Only docstrings change that way, never a result.

:func:`skip_docstring_notes` swaps the parser the decorator calls for :class:`_KeepDoc`, which
leaves the docstring as it is: the decorator still registers every function's capabilities
(SciPy's tests read that table). The swap happens when ``scipy._lib._array_api`` is first imported
(an import hook), so a command that never needs SciPy does not import it. It is applied by the entry points (the CLI and the nodes), never
on ``import vbi_ros``: a library must not change another library behind its users' back. It does
nothing when SciPy is missing or has no such decorator, when its release is not one the stand-in
was checked against (``TESTED_SCIPY``: a later decorator may ask more of the parser), when a SciPy
submodule is already imported (too late to matter), or when ``VBI_ROS_SCIPY_DOC_NOTES=1`` (keeps
SciPy's notes).
"""
from __future__ import annotations

import importlib.abc
import importlib.metadata
import importlib.util
import os
import sys
from typing import Any


class _KeepDoc:
    """Stands in for numpydoc's ``FunctionDoc`` inside ``xp_capabilities``: the decorator calls
    ``doc['Notes'].append(note)`` and then takes ``str(doc)`` minus its first (signature) line as
    the new docstring; this gives back the function's own docstring, unparsed."""

    def __init__(self, func: Any) -> None:
        self._doc = getattr(func, "__doc__", None) or ""

    def __getitem__(self, section: str) -> list[str]:
        return []

    def __str__(self) -> str:
        return "\n" + self._doc


_MODULE = "scipy._lib._array_api"
TESTED_SCIPY = ((1, 16), (1, 17))   # releases whose xp_capabilities calls the parser as _KeepDoc expects


def tested_release(version: str) -> bool:
    """``version`` (e.g. "1.17.1") is a SciPy release the stand-in was checked against."""
    try:
        major, minor = (int(p) for p in version.split(".")[:2])
    except ValueError:
        return False
    return (major, minor) in TESTED_SCIPY


def _installed_scipy() -> str:
    try:
        return importlib.metadata.version("scipy")
    except importlib.metadata.PackageNotFoundError:
        return ""


class _PatchOnImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when ``scipy._lib._array_api`` is first imported it wraps that
    module's loader so the stand-in is in place before any SciPy function is decorated, and
    SciPy is never imported by a command that does not need it."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _MODULE:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader = spec.loader
        run = loader.exec_module

        def exec_module(module):
            run(module)
            _patch(module)
        loader.exec_module = exec_module      # type: ignore[method-assign]
        return spec


def _patch(module: Any) -> bool:
    if not hasattr(module, "xp_capabilities") or not hasattr(module, "FunctionDoc"):
        return False               # a SciPy without the decorator: nothing to do
    module.FunctionDoc = _KeepDoc
    return True


def skip_docstring_notes() -> bool:
    """Make SciPy's import-time docstring rewrite a no-op from now on; True when it will be."""
    if os.environ.get("VBI_ROS_SCIPY_DOC_NOTES") == "1" or not tested_release(_installed_scipy()):
        return False
    if any(name.startswith(("scipy.signal", "scipy.stats", "scipy.linalg", "scipy.optimize"))
           for name in sys.modules):
        return False               # too late to matter
    if _MODULE in sys.modules:
        return _patch(sys.modules[_MODULE])
    if not any(isinstance(f, _PatchOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnImport())
    return True
