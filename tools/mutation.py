"""Mutation testing with mutmut, one module at a time, each against the tests that concern it.

``make mutation`` runs every module of :data:`TARGETS`; ``make mutation
MODULES="harness/analysis/metrics.py dbc/e2e.py"`` (or ``python
tools/mutation.py MODULE ...``) only those.  For each module a scratch copy
of the tree is made under ``build/mutation/``, with a ``setup.cfg`` that
tells mutmut to mutate that one file and to select among that module's
tests (mutmut then runs, for each mutant, only the tests that reach the
mutated function).  The bench runs pure Python there (``WGBENCH_PURE=1``),
so that the compiled hot path cannot stand in for a mutated source.

Printed per module: mutants killed (a test failed or timed out), survived,
not covered by the selected tests, the score killed / (all but skipped)
and the surviving mutants' names (``mutmut show NAME`` in the scratch copy
shows the change).  The total score closes the report; the exit status is
0 whatever the score (a report, not a gate).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRATCH = ROOT / "build" / "mutation"
PACKAGES = ("dbc", "ecu", "emulator", "harness")
ALSO_COPY = ("params", "tools", "docs", "README.md")
SKIP = {".git", ".venv", "build", "out", "mutants", ".pytest_cache", ".mypy_cache", ".ruff_cache", ".hypothesis"}

# module -> the tests that concern it (unit-level and short bench runs; no multi-process, no slow marks)
TARGETS: dict[str, tuple[str, ...]] = {
    "harness/analysis/metrics.py": ("tests/test_metrics.py",),
    "dbc/e2e.py": ("tests/test_dbc.py", "tests/test_diagnostics_units.py"),
    "dbc/codec.py": ("tests/test_dbc.py", "tests/test_frames.py"),
    "dbc/fastpack.py": ("tests/test_dbc.py", "tests/test_frames.py"),
    "dbc/rxstats.py": ("tests/test_dbc.py", "tests/test_robustness.py"),
    "dbc/values.py": ("tests/test_values.py", "tests/test_dbc.py"),
    "ecu/model.py": ("tests/test_ecu_model.py", "tests/test_ident.py"),
    "ecu/lqr.py": ("tests/test_ecu_model.py",),
    "ecu/observer.py": ("tests/test_ecu_model.py",),
    "ecu/electric.py": ("tests/test_ecu_model.py", "tests/test_sim_bench.py"),
    "ecu/lambda_pi.py": ("tests/test_vacuum_control.py",),
    "ecu/direction_aware.py": ("tests/test_vacuum_control.py",),
    "ecu/pulsation.py": ("tests/test_features_units.py",),
    "ecu/softlanding.py": ("tests/test_features_units.py",),
    "ecu/autofind.py": ("tests/test_features_units.py",),
    "ecu/diagnostics.py": ("tests/test_diagnostics_units.py",),
    "ecu/monitors.py": ("tests/test_diagnostics_units.py",),
    "ecu/isotp.py": ("tests/test_uds_isotp.py",),
    "ecu/uds.py": ("tests/test_uds_sim.py",),
    "emulator/electric.py": ("tests/test_emulator_electric.py",),
    "emulator/vacuum.py": ("tests/test_vacuum_emulator.py",),
    "emulator/sensor.py": ("tests/test_emulator_electric.py",),
    "emulator/faults.py": ("tests/test_faults.py",),
    "emulator/unit.py": ("tests/test_emulator_electric.py", "tests/test_features_autofind.py"),
}


@dataclass
class Score:
    """The mutants of one module by outcome."""

    module: str
    counts: dict[str, int]
    survivors: list[str]
    wall_s: float

    @property
    def tested(self) -> int:
        return sum(self.counts.values()) - self.counts.get("skipped", 0)

    @property
    def killed(self) -> int:
        return self.counts.get("killed", 0) + self.counts.get("timeout", 0)

    @property
    def score_pct(self) -> float:
        return 100.0 * self.killed / self.tested if self.tested else 0.0


def _copy_tree(dest: Path) -> None:
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for item in ROOT.iterdir():
        if item.name in SKIP:
            continue
        if item.is_dir():
            shutil.copytree(item, dest / item.name, ignore=shutil.ignore_patterns(*SKIP, "__pycache__"))
        else:
            shutil.copy2(item, dest / item.name)


def _setup_cfg(module: str, tests: tuple[str, ...]) -> str:
    lines = [
        "[mutmut]",
        "source_paths =",
        *(f"    {p}" for p in PACKAGES),
        "only_mutate =",
        f"    {module}",
        "also_copy =",
        *(f"    {p}" for p in ALSO_COPY),
        "pytest_add_cli_args_test_selection =",
        *(f"    {t}" for t in tests),
        "pytest_add_cli_args =",
        "    -p",
        "    no:cacheprovider",
        "    -m",
        "    not slow",
        "use_git_change_detection = false",
    ]
    return "\n".join(lines) + "\n"


def run_module(module: str, mutmut: list[str], max_children: int) -> Score:
    """Mutate ``module`` in a scratch copy and run its tests against every mutant."""
    tests = TARGETS[module]
    work = SCRATCH / module.replace("/", "-").removesuffix(".py")
    _copy_tree(work)
    cfg = (work / "pyproject.toml").read_text()
    if "[tool.mutmut]" in cfg:
        raise SystemExit("pyproject.toml has a [tool.mutmut] section: it would override the per-module set-up")
    (work / "setup.cfg").write_text(_setup_cfg(module, tests))
    env = {**os.environ, "WGBENCH_PURE": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    t0 = time.monotonic()
    run = subprocess.run(
        [*mutmut, "run", "--max-children", str(max_children)],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.monotonic() - t0
    (work / "mutmut-run.log").write_text(run.stdout + run.stderr)
    if run.returncode != 0:
        tail = "\n".join((run.stdout + run.stderr).strip().splitlines()[-15:])
        raise SystemExit(f"mutmut run failed for {module} (log: {work / 'mutmut-run.log'}):\n{tail}")
    res = subprocess.run(
        [*mutmut, "results", "--all", "true"], cwd=work, env=env, capture_output=True, text=True, check=True
    )
    counts: dict[str, int] = {}
    survivors = []
    for line in res.stdout.splitlines():
        m = re.match(r"\s*(\S+): (.+)$", line)
        if not m:
            continue
        status = m.group(2).strip()
        counts[status] = counts.get(status, 0) + 1
        if status == "survived":
            survivors.append(m.group(1))
    return Score(module, counts, survivors, wall)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    modules = args or list(TARGETS)
    unknown = [m for m in modules if m not in TARGETS]
    if unknown:
        print(f"not a mutation target: {', '.join(unknown)}; targets: {', '.join(TARGETS)}", file=sys.stderr)
        return 2
    mutmut = [sys.executable, "-m", "mutmut"]
    max_children = int(os.environ.get("MUTATION_JOBS", "2"))
    scores = []
    for module in modules:
        print(f"{module}: mutating, tests {' '.join(TARGETS[module])}", flush=True)
        s = run_module(module, mutmut, max_children)
        scores.append(s)
        detail = ", ".join(f"{n} {k}" for k, n in sorted(s.counts.items()))
        print(f"  {s.killed}/{s.tested} killed, score {s.score_pct:.1f} % ({detail}; {s.wall_s:.0f} s)", flush=True)
        for name in s.survivors:
            print(f"  survived: {name}")
    killed, tested = sum(s.killed for s in scores), sum(s.tested for s in scores)
    total = 100.0 * killed / tested if tested else 0.0
    print(f"mutation score: {total:.1f} % ({killed} of {tested} mutants killed over {len(scores)} modules)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
