"""Registry of alignment methods, the way rosbags registers its storage plugins: a method is a
callable ``(reference, window, config, cache) -> Alignment`` under a name that
``AlignConfig.method`` / ``DetectorConfig.align_method`` selects. Built in: ``auto``,
``transient``, ``fingerprint`` (:mod:`.hybrid`) and ``paper`` (:mod:`.paper`); tests register
fakes with :func:`register_method`."""
from __future__ import annotations

from typing import Callable

from vbi_ros.alignment.cache import ReferenceCache
from vbi_ros.alignment.hybrid import hybrid_align
from vbi_ros.alignment.paper import paper_xcorr_align
from vbi_ros.alignment.types import AlignConfig, Alignment
from vbi_ros.dsp.window import DistanceWindow

__all__ = ["AlignMethod", "get_method", "method_names", "register_method", "unregister_method"]

AlignMethod = Callable[[object, DistanceWindow, AlignConfig, "ReferenceCache | None"], Alignment]

_METHODS: dict[str, AlignMethod] = {}
_BUILTIN = ("auto", "transient", "fingerprint", "paper")


def register_method(name: str, method: AlignMethod, *, replace: bool = False) -> None:
    """Make ``method`` selectable as ``name``; a built-in or taken name needs ``replace=True``
    (built-ins never)."""
    if not name or not isinstance(name, str):
        raise ValueError(f"alignment method name must be a non-empty string, got {name!r}")
    if name in _BUILTIN and name in _METHODS:
        raise ValueError(f"alignment method {name!r} is built in")
    if name in _METHODS and not replace:
        raise ValueError(f"alignment method {name!r} is already registered")
    _METHODS[name] = method


def unregister_method(name: str) -> None:
    """Remove a registered (non built-in) method."""
    if name in _BUILTIN:
        raise ValueError(f"alignment method {name!r} is built in")
    _METHODS.pop(name, None)


def get_method(name: str) -> AlignMethod | None:
    """The method registered as ``name`` (None: unknown)."""
    return _METHODS.get(name)


def method_names() -> tuple[str, ...]:
    """Registered method names, built-ins first."""
    return tuple(_METHODS)


def _paper(reference, window: DistanceWindow, config: AlignConfig, cache=None) -> Alignment:
    return paper_xcorr_align(reference, window, config)


for _name in ("auto", "transient", "fingerprint"):
    _METHODS[_name] = hybrid_align
_METHODS["paper"] = _paper
