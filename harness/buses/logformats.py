"""python-can's MF4 log format without its start-up cost: asammdf is imported when an ``.mf4`` is used.

``import can`` imports every log format python-can has, and its MF4 module
imports asammdf at once when it is installed, which imports pandas: about
0.35 s of every command's start-up here, for a format most commands never
touch.  :func:`defer_mf4` (the ``wgbench`` entry point calls it first)
installs an import hook for ``can.io.mf4`` only: when python-can imports
it, it runs with asammdf hidden, so it takes its "asammdf is not installed"
branch.  :func:`mf4_ready`, called before a log file is opened
(:mod:`harness.analysis.recording`, ``wgbench identify --log``), completes
it if the path is an ``.mf4`` and asammdf is installed: the module is
executed again with asammdf importable, and python-can's MF4 reader and
writer (the classes ``can.Logger`` and ``can.LogReader`` hold, whose code
reads the module's globals) work as if nothing had been deferred.

Without the hook, or in a process that imported python-can before it,
nothing changes: python-can imported asammdf itself.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

_MODULE = "can.io.mf4"
_DEPENDENCY = "asammdf"
_state = {"deferred": False}


class _DeferredLoader(importlib.abc.Loader):
    """Executes ``can.io.mf4`` with asammdf hidden (it sees it as not installed)."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        hide = _DEPENDENCY not in sys.modules
        if hide:
            sys.modules[_DEPENDENCY] = None  # type: ignore[assignment]  # None: "import asammdf" raises ImportError
        try:
            self.loader.exec_module(module)
        finally:
            if hide and sys.modules.get(_DEPENDENCY, False) is None:
                del sys.modules[_DEPENDENCY]
        _state["deferred"] = hide


class _DeferMf4(importlib.abc.MetaPathFinder):
    """Finds ``can.io.mf4`` as the path finder does and hands it :class:`_DeferredLoader`; once."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != _MODULE:
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _DeferredLoader(spec.loader)
        return spec


def defer_mf4() -> None:
    """Have python-can's MF4 module import asammdf only when an ``.mf4`` is used (:func:`mf4_ready`).

    A no-op if python-can's MF4 module is imported already, or asammdf is.
    """
    if _MODULE in sys.modules or _DEPENDENCY in sys.modules:
        return
    if not any(isinstance(finder, _DeferMf4) for finder in sys.meta_path):
        sys.meta_path.insert(0, _DeferMf4())


def deferred() -> bool:
    """Whether python-can's MF4 module runs without asammdf because of :func:`defer_mf4` (until :func:`mf4_ready`)."""
    return _state["deferred"]


def mf4_ready(path: Path | str | None = None) -> None:
    """Before ``can.Logger``/``can.LogReader`` opens ``path``: if it is an ``.mf4`` (or no path is given)
    and python-can's MF4 module was imported deferred, import asammdf into it, if installed."""
    if path is not None and Path(path).suffix.lower() != ".mf4":
        return
    if not _state["deferred"]:
        return
    _state["deferred"] = False
    if importlib.util.find_spec(_DEPENDENCY) is None:
        return  # not installed: python-can refuses .mf4 naming it, as without the hook
    importlib.reload(sys.modules[_MODULE])
