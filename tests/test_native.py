"""The guard against stale or foreign builds of the compiled (mypyc) hot-path modules, and their pickling.

The pure source is the reference: ``tests/test_log_hashes.py`` runs the
same scenarios, fault cases and wire codec once with ``WGBENCH_PURE=1`` and
once compiled, each in its own process, and both must give the recorded
logs byte for byte (and the compiled run must have run every built module
compiled).  Where the compiled build is not usable (not built, the build
failed, stale) that comparison skips and says why; ``make test`` builds it first.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness import native


def _fake_build(tmp_path: Path) -> tuple[Path, Path, tuple[str, ...]]:
    """A source tree with one module and a "build" of it (an empty file in the extension's place)."""
    root = tmp_path / "src"
    (root / "pkg").mkdir(parents=True)
    (root / "pkg" / "mod.py").write_text("X = 1\n")
    out = tmp_path / "native"
    ext = native.extension_path("pkg.mod", out)
    ext.parent.mkdir(parents=True)
    ext.write_bytes(b"")
    manifest = {
        "ext_suffix": native.ext_suffix(),
        "group": "g",
        "modules": {"pkg.mod": hashlib.sha256(b"X = 1\n").hexdigest()},
    }
    (out / native.MANIFEST).write_text(json.dumps(manifest))
    return root, out, ("pkg.mod",)


def test_a_build_that_matches_its_source_is_usable(tmp_path: Path) -> None:
    root, out, modules = _fake_build(tmp_path)
    assert native.check(out, root, modules) == (True, "compiled with mypyc")


def test_an_edited_source_makes_the_build_unusable(tmp_path: Path) -> None:
    root, out, modules = _fake_build(tmp_path)
    (root / "pkg" / "mod.py").write_text("X = 2\n")
    usable, why = native.check(out, root, modules)
    assert not usable
    assert "stale" in why and "mod.py" in why


def test_another_interpreter_module_list_or_missing_extension_is_refused(tmp_path: Path) -> None:
    root, out, modules = _fake_build(tmp_path)
    assert native.check(out, root, ("pkg.mod", "pkg.other"))[0] is False
    native.extension_path("pkg.mod", out).unlink()
    usable, why = native.check(out, root, modules)
    assert not usable and why.startswith("incomplete build (no extension for pkg.mod)")
    manifest = json.loads((out / native.MANIFEST).read_text())
    manifest["ext_suffix"] = ".cpython-20-other.so"
    (out / native.MANIFEST).write_text(json.dumps(manifest))
    usable, why = native.check(out, root, modules)
    assert not usable and "another interpreter" in why


def test_no_build_or_a_failed_build_is_reported(tmp_path: Path) -> None:
    out = tmp_path / "native"
    assert native.check(out, tmp_path, ("pkg.mod",)) == (False, "not built; `make setup` builds them")
    out.mkdir()
    (out / "build-error.txt").write_text("Traceback ...\nCompileError: gcc failed\n")
    usable, why = native.check(out, tmp_path, ("pkg.mod",))
    assert not usable and "the build failed (CompileError: gcc failed)" in why


def test_status_names_what_this_process_runs() -> None:
    line = native.status()
    if native.compiled_modules():
        assert line.startswith("compiled (mypyc): ") and "emulator.electric" in line
    else:
        assert line.startswith("pure Python (")


def test_the_manifest_lists_the_modules_to_check(tmp_path: Path) -> None:
    root, out, _ = _fake_build(tmp_path)
    assert native.built_modules(out) == ("pkg.mod",)
    assert native.check(out, root) == (True, "compiled with mypyc")
    (root / "pkg" / "mod.py").write_text("X = 2\n")
    assert native.check(out, root)[0] is False


def _fresh(code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != native.PURE_ENV}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip()


def test_importing_the_bench_does_not_activate_the_build() -> None:
    out = _fresh("import harness.sim, ecu.app; from harness import native; print(native.compiled_modules())")
    assert out == "[]"


def test_activate_refuses_after_a_pure_import_and_says_why() -> None:
    if not native.check()[0]:
        pytest.skip("compiled modules not usable")
    code = "import dbc.codec; from harness import native; print(native.activate()); print(native.status())"
    ok, line = _fresh(code).splitlines()
    assert ok == "False"
    assert line == "pure Python (dbc.e2e was imported before the compiled modules were enabled)"  # codec imports e2e


def test_units_and_calibrations_go_to_worker_processes_compiled_or_pure() -> None:
    """``verify --jobs``/sweeps pickle units and calibrations: compiled frozen dataclasses must survive it."""
    code = (
        "from harness import native; native.activate()\n"
        "import pickle\n"
        "from ecu.app import EcuConfig\n"
        "from emulator.unit import draw_unit\n"
        "from harness.experiments.verify import verify\n"
        "u, c = draw_unit(3), EcuConfig()\n"
        "assert pickle.loads(pickle.dumps(u)) == u and pickle.loads(pickle.dumps(c)) == c\n"
        "pop = verify(None, 2, jobs=2)\n"
        "print(len(pop.units), bool(native.compiled_modules()))\n"
    )
    n, compiled = _fresh(code).split()
    assert n == "2"
    assert compiled == str(native.check()[0])


def test_a_hand_written_c_module_is_checked_like_the_compiled_ones(tmp_path: Path) -> None:
    root, out, modules = _fake_build(tmp_path)
    (root / "pkg" / "fast.c").write_text("/* C */\n")
    ext = native.extension_path("pkg.fast", out)
    ext.write_bytes(b"")
    manifest = json.loads((out / native.MANIFEST).read_text())
    manifest["c_modules"] = {"pkg.fast": hashlib.sha256(b"/* C */\n").hexdigest()}
    (out / native.MANIFEST).write_text(json.dumps(manifest))
    assert native.check(out, root, modules, ("pkg.fast",)) == (True, "compiled with mypyc")
    # the build script's list of C modules changed: rebuilt
    ok, why = native.check(out, root, modules, ())
    assert not ok and "another module list" in why
    (root / "pkg" / "fast.c").write_text("/* C, edited */\n")
    ok, why = native.check(out, root, modules, ("pkg.fast",))
    assert not ok and "stale" in why and "fast.c" in why
    (root / "pkg" / "fast.c").write_text("/* C */\n")
    ext.unlink()
    ok, why = native.check(out, root, modules, ("pkg.fast",))
    assert not ok and "no extension for pkg.fast" in why


def test_the_build_script_lists_the_c_modules_it_builds() -> None:
    sys.path.insert(0, str(native.ROOT / "tools"))
    try:
        import build_native
    finally:
        sys.path.remove(str(native.ROOT / "tools"))
    assert build_native.C_MODULES == ("dbc._ctuple", "harness.buses._msgslots")
    assert all(native.c_source_path(m).is_file() for m in build_native.C_MODULES)
    if native.status().startswith("compiled"):  # this session runs the build: the manifest has them too
        assert set(native.read_c_modules()) == set(build_native.C_MODULES)
