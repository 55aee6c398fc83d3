"""Compiled (mypyc) builds of the pure hot-path modules, used only while they match their source.

``tools/build_native.py`` (run by ``make setup``) holds the list of hot-path
modules, compiles them with mypyc into ``build/native/`` and writes there a
manifest: the compiled modules with the SHA-256 of each one's source, the
mypyc group and the interpreter's extension suffix.  :func:`activate` reads
that manifest and installs an import finder that serves those extension
modules instead of the ``.py`` files -- all of them or none: if any source
differs from what was compiled, or the interpreter does not match, or
``WGBENCH_PURE=1`` is set, every module stays pure Python and
:func:`status` says why.  The Python source is the reference; the tests run
the same scenarios both ways and require identical logs.

Activation is explicit, never an import side effect.  The bench's entry
points call it first (``harness.cli.main``, ``tests/conftest.py``), and so
must a library user who wants the compiled path::

    from harness import native
    native.activate()          # before importing anything else of the bench
    from harness.sim import SimBench

Without the call everything runs pure Python, with the same results.  A
hot-path module imported (pure) before :func:`activate` makes it refuse,
since the two must not be mixed; :func:`status` then names that module.

It also keeps each bench process to one BLAS thread (:func:`single_threaded_blas`).

This module imports nothing of the bench, so the build script can load it
on its own and it can run before any bench module is imported.
"""

from __future__ import annotations

import copyreg
import dataclasses
import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
import sysconfig
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent
NATIVE_DIR = ROOT / "build" / "native"
MANIFEST = "manifest.json"
PURE_ENV = "WGBENCH_PURE"


def source_path(module: str, root: Path = ROOT) -> Path:
    """The ``.py`` file of ``module`` under ``root``."""
    return root.joinpath(*module.split(".")).with_suffix(".py")


def source_hash(path: Path) -> str:
    """SHA-256 of a source file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def ext_suffix() -> str:
    """This interpreter's extension-module suffix (e.g. ``.cpython-311-x86_64-linux-gnu.so``)."""
    return str(sysconfig.get_config_var("EXT_SUFFIX"))


def extension_path(module: str, native_dir: Path) -> Path:
    """Where the build puts the extension module of ``module``."""
    return native_dir.joinpath(*module.split(".")).with_name(module.rsplit(".", 1)[-1] + ext_suffix())


def c_source_path(module: str, root: Path = ROOT) -> Path:
    """The ``.c`` file of the hand-written extension module ``module`` under ``root``."""
    return root.joinpath(*module.split(".")).with_suffix(".c")


def read_c_modules(native_dir: Path = NATIVE_DIR) -> dict[str, str]:
    """The build's hand-written C extension modules (module -> source hash); empty when none."""
    try:
        manifest = json.loads((native_dir / MANIFEST).read_text())
        return {str(k): str(v) for k, v in dict(manifest.get("c_modules", {})).items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def read_manifest(native_dir: Path = NATIVE_DIR) -> tuple[dict[str, str], str, str]:
    """The build's (module -> source hash, mypyc group, extension suffix); raises OSError/ValueError."""
    manifest = json.loads((native_dir / MANIFEST).read_text())
    try:
        built = {str(k): str(v) for k, v in dict(manifest["modules"]).items()}
        return built, str(manifest["group"]), str(manifest["ext_suffix"])
    except (KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"no {err}") from err


def built_modules(native_dir: Path = NATIVE_DIR) -> tuple[str, ...]:
    """The modules the manifest in ``native_dir`` lists (empty when there is none)."""
    try:
        return tuple(read_manifest(native_dir)[0])
    except (OSError, ValueError):
        return ()


def check(
    native_dir: Path = NATIVE_DIR,
    root: Path = ROOT,
    modules: Sequence[str] | None = None,
    c_modules: Sequence[str] | None = None,
) -> tuple[bool, str]:
    """Whether the build in ``native_dir`` may be used; (usable, why not / what it is).

    ``modules`` and ``c_modules`` (the build script's lists) must then be
    exactly what was built; by default the manifest's own lists are checked.
    """
    manifest_path = native_dir / MANIFEST
    if not manifest_path.is_file():
        reason = "not built"
        error = native_dir / "build-error.txt"
        if error.is_file():
            lines = error.read_text(errors="replace").strip().splitlines()
            reason = f"the build failed ({lines[-1] if lines else 'no message'})"
        return False, f"{reason}; `make setup` builds them"
    try:
        built, _group, suffix = read_manifest(native_dir)
    except (OSError, ValueError) as err:
        return False, f"unreadable {manifest_path.name} ({err}); `make setup` rebuilds them"
    if suffix != ext_suffix():
        return False, f"built for another interpreter ({suffix}); `make setup` rebuilds them"
    built_c = read_c_modules(native_dir)
    other_py = modules is not None and set(built) != set(modules)
    if other_py or (c_modules is not None and set(built_c) != set(c_modules)):
        return False, "built for another module list; `make setup` rebuilds them"
    for module, digest in built_c.items():
        src = c_source_path(module, root)
        if not src.is_file() or source_hash(src) != digest:
            return False, f"stale: {src.relative_to(root)} changed since the build; `make setup` rebuilds them"
        if not extension_path(module, native_dir).is_file():
            return False, f"incomplete build (no extension for {module}); `make setup` rebuilds them"
    for module in built:
        src = source_path(module, root)
        if not src.is_file() or source_hash(src) != built[module]:
            return False, f"stale: {src.relative_to(root)} changed since the build; `make setup` rebuilds them"
        if not extension_path(module, native_dir).is_file():
            return False, f"incomplete build (no extension for {module}); `make setup` rebuilds them"
    return True, "compiled with mypyc"


class _NativeFinder(importlib.abc.MetaPathFinder):
    """Serves the checked extension modules (and their shared library) by full name."""

    def __init__(self, paths: dict[str, Path]) -> None:
        self.paths = paths

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        file = self.paths.get(fullname)
        if file is None:
            return None
        spec = importlib.util.spec_from_file_location(fullname, file)
        if spec is not None and spec.loader is not None:
            spec.loader = _PicklingLoader(spec.loader)
        return spec


def _rebuild(cls: type, kwargs: dict[str, object]) -> object:
    """Unpickle a compiled dataclass through its constructor."""
    return cls(**kwargs)


def _reduce_dataclass(obj: object) -> tuple[object, tuple[type, dict[str, object]]]:
    kwargs = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}  # type: ignore[arg-type]
    return _rebuild, (type(obj), kwargs)


class _PicklingLoader(importlib.abc.Loader):
    """Loads a compiled module, then makes its dataclasses picklable.

    A compiled frozen dataclass cannot be unpickled the default way (the
    pickle protocol assigns its fields one by one, which a frozen class
    refuses); rebuilt through its constructor, it goes to worker processes
    like the pure one does.
    """

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.loader.exec_module(module)
        # a compiled module can initialise the others it imports without this loader: look at all of them
        for name in _state.get("modules", ()):  # type: ignore[attr-defined]
            loaded = sys.modules.get(name)
            for value in list(vars(loaded).values()) if loaded is not None else ():
                if isinstance(value, type) and value.__module__ == name and dataclasses.is_dataclass(value):
                    copyreg.pickle(value, _reduce_dataclass)  # type: ignore[arg-type]


_state: dict[str, object] = {}


def activate(native_dir: Path = NATIVE_DIR) -> bool:
    """Use the compiled modules if they match their source; idempotent.  True when in use.

    Call it before importing any other module of the bench.
    """
    if "active" in _state:
        return bool(_state["active"])
    modules = built_modules(native_dir)
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        ok, why = False, f"{PURE_ENV} is set"
    else:
        ok, why = check(native_dir)
    already = [m for m in modules if m in sys.modules]
    if ok and already:  # imported as pure Python before this call: mixing the two is not allowed
        ok, why = False, f"{already[0]} was imported before the compiled modules were enabled"
    if ok:
        group = read_manifest(native_dir)[1]
        paths = {m: extension_path(m, native_dir) for m in (*modules, *read_c_modules(native_dir))}
        paths[f"{group}__mypyc"] = native_dir / f"{group}__mypyc{ext_suffix()}"
        finder = _NativeFinder(paths)
        _state["modules"] = modules
        sys.meta_path.insert(0, finder)
        try:  # the shared library holds all the compiled code: it must load, or none of it is used
            importlib.import_module(f"{group}__mypyc")
        except ImportError as err:
            sys.meta_path.remove(finder)
            ok, why = False, f"the build does not load ({err}); `make setup` rebuilds them"
    _state["active"], _state["why"] = ok, why
    _state["modules"] = modules if ok else ()
    return ok


def status() -> str:
    """One line: whether the hot-path modules run compiled or pure Python, and why."""
    if "active" not in _state:
        return "pure Python (harness.native.activate() was not called)"
    if _state["active"]:
        modules: tuple[str, ...] = _state["modules"]  # type: ignore[assignment]
        return f"compiled (mypyc): {', '.join(modules)}"
    return f"pure Python ({_state['why']})"


def compiled_modules() -> list[str]:
    """The modules of the build that are loaded from an extension module right now."""
    out = []
    for name in built_modules():
        module = sys.modules.get(name)
        file = getattr(module, "__file__", None) or ""
        if file.endswith(ext_suffix()):
            out.append(name)
    return out


# --- one BLAS thread per bench process -----------------------------------------------------------------
#
# The bench's matrices are small (the controller design's 2x2 to 4x4, the
# identification's simulations): there OpenBLAS's thread pool only costs.
# Measured on this 2-core machine (scipy 1.17, its OpenBLAS with 2 threads):
# ``scipy.linalg.expm`` of a 3x3 matrix 7.8 ms of CPU per call with the
# pool, 20 us with one thread; ``wgbench identify --log`` 10.9 s against
# 2.7 s, ``wgbench run fig14`` 2.1 s against 1.3 s.  Each bench process
# also shares its cores with the others (nodes, sweep workers, test workers),
# which a spinning pool would take from them.
#
# :func:`single_threaded_blas` is called first by the entry points (``wgbench``,
# a sweep's worker, this repository's tests; not by the pytest plugin, which
# leaves a user's own test session as it is): before numpy is loaded it sets the
# thread-count variables OpenBLAS, OpenMP and MKL read at load (inherited by
# every child process), unless the user set them; once numpy is loaded it
# limits the loaded libraries with threadpoolctl instead.  A user's own
# setting wins: to give BLAS more threads, set ``OPENBLAS_NUM_THREADS``.

BLAS_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_blas_limits: list[object] = []  # threadpoolctl's limiter, kept for the life of the process


def single_threaded_blas() -> None:
    """One BLAS thread in this process and its children, unless the environment says otherwise."""
    if any(var in os.environ for var in BLAS_VARIABLES):
        return  # the user's (or a parent bench process's) choice
    for var in BLAS_VARIABLES:
        os.environ[var] = "1"
    if "numpy" in sys.modules and not _blas_limits:  # loaded already: its BLAS read the variables before
        from threadpoolctl import threadpool_limits

        _blas_limits.append(threadpool_limits(limits=1, user_api="blas"))
