"""Compile the hot-path modules (:data:`MODULES`) with mypyc into ``build/native/``.

Run by ``make setup``; cheap when nothing changed (the manifest's source
hashes still match).  A failed build is not an error: it leaves no
extension behind, writes ``build/native/build-error.txt`` and the bench runs
in pure Python (``wgbench perf`` says so).  ``--strict`` makes a failure
exit non-zero instead.

The manifest written last (``build/native/manifest.json``) lists the
compiled modules with the SHA-256 of each source; the loader,
``harness/native.py``, takes the module list from it and serves the
extensions only while every hash still matches.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent

# pure, clock-free modules of the 1 kHz / 10 kHz paths; one mypyc group
MODULES: tuple[str, ...] = (
    "dbc.e2e",
    "dbc.fastmath",
    "dbc.fastpack",
    "dbc.codec",
    "dbc.rxstats",
    "dbc.step",
    "emulator.valve",
    "emulator.electric",
    "emulator.vacuum",
    "emulator.sensor",
    "emulator.engine",
    "emulator.faults",
    "emulator.step",
    "ecu.plantsim",
    "ecu.observer",
    "ecu.softlanding",
    "ecu.stiction",
    "ecu.electric",
    "ecu.pulsation",
    "ecu.autofind",
    "ecu.lambda_pi",
    "ecu.direction_aware",
    "ecu.diagnostics",
    "ecu.security",
    "ecu.monitors",
    "ecu.config",
    "ecu.app",
    "ecu.step",
    "harness.runtime.stats",
    "harness.buses.frames",
    "harness.runtime.rx",
    "harness.runtime.port",
    "harness.runtime.drive",
    "harness.nodes.vehicle",
    "harness.buses.udpwire",
)
# hand-written C extension modules (each NAME from NAME.c), built beside them; a module that uses one
# imports it only when compiled (dbc.fastmath.NATIVE), and its interpreted code is the reference
C_MODULES: tuple[str, ...] = ("dbc._ctuple", "harness.buses._msgslots")
GROUP = "wgbench_native"  # mypyc's shared library: wgbench_native__mypyc


def _load_native() -> ModuleType:
    # the loader on its own, by path: it imports nothing of the bench, and neither does this script
    spec = importlib.util.spec_from_file_location("_wgbench_native", ROOT / "harness" / "native.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def build(native: ModuleType, out: Path, jobs: int) -> None:
    """mypyc-compile :data:`MODULES` into ``out`` and write the manifest last."""
    from mypyc.build import mypycify  # mypy is a dev dependency
    from setuptools import Distribution, Extension

    sources = [str(native.source_path(m).relative_to(ROOT)) for m in MODULES]
    hashes = {m: native.source_hash(native.source_path(m)) for m in MODULES}
    c_hashes = {m: native.source_hash(native.c_source_path(m)) for m in C_MODULES}
    with tempfile.TemporaryDirectory(prefix="wgbench-mypyc-") as tmp:
        os.chdir(ROOT)  # mypyc names the modules from their paths
        extensions = mypycify(sources, opt_level="3", group_name=GROUP, target_dir=str(Path(tmp) / "c"))
        for ext in extensions:
            # no fused multiply-add: the compiled float arithmetic must round exactly as CPython's
            ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
        for module in C_MODULES:
            src = str(native.c_source_path(module).relative_to(ROOT))
            extensions.append(Extension(module, [src], extra_compile_args=["-O2", "-Wall", "-Werror"]))
        # a bare Distribution: setup() would read pyproject.toml, which is not this build's business
        dist = Distribution({"name": "wgbench-native", "ext_modules": extensions})
        dist.script_args = ["-q", "build_ext", "--build-lib", str(out), "--build-temp", str(Path(tmp) / "o")]
        dist.script_args += ["-j", str(jobs)]
        dist.parse_command_line()
        dist.run_commands()
    manifest = {
        "ext_suffix": native.ext_suffix(),
        "python": sys.version,
        "group": GROUP,
        "modules": hashes,
        "c_modules": c_hashes,
        "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (out / native.MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="rebuild even if the build matches the sources")
    parser.add_argument("--strict", action="store_true", help="exit 1 when the build fails")
    parser.add_argument("-j", "--jobs", type=int, default=2, help="parallel compile jobs")
    args = parser.parse_args(argv)
    native = _load_native()
    out: Path = native.NATIVE_DIR
    usable, why = native.check(out, modules=MODULES, c_modules=C_MODULES)
    if usable and not args.force:
        print(f"compiled modules up to date in {out.relative_to(ROOT)}")
        return 0
    print(f"compiling {len(MODULES)} modules with mypyc ({why if not usable else 'forced'}) ...", flush=True)
    shutil.rmtree(out, ignore_errors=True)  # nothing stale may survive a failed build
    out.mkdir(parents=True)
    start = time.perf_counter()
    try:
        build(native, out, args.jobs)
    except (Exception, SystemExit) as err:  # setuptools reports compiler failures as SystemExit
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        (out / "build-error.txt").write_text(traceback.format_exc() + f"\n{type(err).__name__}: {err}\n")
        print(f"mypyc build failed ({type(err).__name__}: {err}); the bench runs in pure Python", file=sys.stderr)
        print(f"details: {(out / 'build-error.txt').relative_to(ROOT)}", file=sys.stderr)
        return 1 if args.strict else 0
    usable, why = native.check(out, modules=MODULES, c_modules=C_MODULES)
    if not usable:  # a source changed during the build
        print(f"built, but not usable: {why}", file=sys.stderr)
        return 1 if args.strict else 0
    print(f"compiled in {time.perf_counter() - start:.0f} s into {out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
