"""A sweep's rows as tables (Parquet, CSV), its summary, and its plots.

One row per case, in case order: ``index``, ``seed``, the factors, every
figure (``step1.overshoot_pct``, ``detected_s``, ...), a ``.pass`` column per
spec row, ``passed``, ``run_s`` (wall time of the case, the only column that
differs between two runs of the same spec) and ``log`` (failing cases).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from dbc.errors import BenchError

RERUN = "wgbench sweep {spec} --case {index} --plot {out}/case-{index}.png"


def frame(rows: list[dict[str, Any]]) -> Any:
    """The rows as a pandas DataFrame (columns in the order they first appear)."""
    import pandas as pd

    return pd.DataFrame(rows)


def write_tables(rows: list[dict[str, Any]], out: Path) -> tuple[Path, Path]:
    """``OUT/sweep.parquet`` (pyarrow) and ``OUT/sweep.csv``."""
    df = frame(rows)
    parquet, csv = out / "sweep.parquet", out / "sweep.csv"
    df.to_parquet(parquet, engine="pyarrow", index=False)
    df.to_csv(csv, index=False)
    return parquet, csv


def factor_names(rows: list[dict[str, Any]]) -> list[str]:
    """The factor columns: what comes between ``seed`` and the first figure."""
    from harness.experiments.sweep import PLAIN
    from harness.experiments.sweepcase import UNIT_SECTIONS, UNIT_TOP

    names = []
    for key in rows[0] if rows else ():
        if key in (*PLAIN, "population", *UNIT_TOP) or key.partition(".")[0] in UNIT_SECTIONS:
            names.append(key)
    return names


def _failed_checks(row: dict[str, Any]) -> list[str]:
    return [k[: -len(".pass")] for k, v in row.items() if k.endswith(".pass") and v is False]


def summary(rows: list[dict[str, Any]], spec: str, out: Path, worst: int = 5) -> str:
    """Pass rate, per factor level, and the worst cases with the command that re-runs each."""
    n = len(rows)
    passed = sum(bool(r["passed"]) for r in rows)
    lines = [f"cases passed: {passed}/{n} ({100.0 * passed / max(n, 1):.1f} %)"]
    for name in factor_names(rows):
        levels: dict[Any, list[bool]] = {}
        for r in rows:
            levels.setdefault(r.get(name), []).append(bool(r["passed"]))
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in levels)
        if len(levels) > 12 and numeric:  # a continuous factor: by quarter of its range
            values = sorted(float(v) for v in levels)
            lo, hi = values[0], values[-1]
            bins: dict[str, list[bool]] = {}
            for v, oks in levels.items():
                q = min(int(4 * (float(v) - lo) / (hi - lo)), 3) if hi > lo else 0
                bins.setdefault(f"{lo + q * (hi - lo) / 4:.4g}..{lo + (q + 1) * (hi - lo) / 4:.4g}", []).extend(oks)
            shown = dict(sorted(bins.items(), key=lambda kv: float(kv[0].split("..")[0])))
        else:
            shown = {str(k): v for k, v in levels.items()}
        text = ", ".join(f"{k} {100.0 * sum(v) / len(v):.0f} %" for k, v in shown.items())
        lines.append(f"  {name}: {text}")
    failing = [r for r in rows if not r["passed"]]
    failing.sort(key=lambda r: (-len(_failed_checks(r)), r["index"]))
    for r in failing[:worst]:
        factors = " ".join(f"{k}={r[k]:.4g}" if isinstance(r[k], float) else f"{k}={r[k]}" for k in factor_names(rows))
        lines.append(f"failed: case {r['index']} ({factors}): {', '.join(_failed_checks(r)) or '-'}")
        lines.append(f"  re-run: {RERUN.format(spec=spec, index=r['index'], out=out)}")
    return "\n".join(lines)


def plot_heatmap(rows: list[dict[str, Any]], a: str, b: str, path: Path) -> Path:
    """Pass rate over factors ``a`` (x) and ``b`` (y) as a heat map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    xs = sorted({r[a] for r in rows}, key=str)
    ys = sorted({r[b] for r in rows}, key=str)
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            oks = [bool(r["passed"]) for r in rows if r[a] == x and r[b] == y]
            if oks:
                grid[j, i] = 100.0 * sum(oks) / len(oks)
    fig, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(xs) + 2), max(3.0, 0.4 * len(ys) + 1.5)))
    im = ax.imshow(grid, origin="lower", aspect="auto", vmin=0.0, vmax=100.0, cmap="RdYlGn")
    ax.set_xticks(range(len(xs)), [str(x) for x in xs], rotation=45, ha="right")
    ax.set_yticks(range(len(ys)), [str(y) for y in ys])
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    fig.colorbar(im, ax=ax, label="cases passed, %")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_distributions(rows: list[dict[str, Any]], path: Path) -> Path:
    """A histogram of each figure column (not the pass columns, factors or run time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    skip = {"index", "seed", "passed", "run_s", "log", *factor_names(rows)}
    cols = [k for k in rows[0] if k not in skip and not k.endswith(".pass")] if rows else []
    cols = [c for c in cols if any(isinstance(r.get(c), int | float) and not isinstance(r.get(c), bool) for r in rows)]
    n = max(1, len(cols))
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 2.6 * nrow), squeeze=False)
    for ax, col in zip(axes.flat, cols, strict=False):
        values = [float(r[col]) for r in rows if isinstance(r.get(col), int | float) and math.isfinite(float(r[col]))]
        ax.hist(values, bins=20)
        ax.set_title(col, fontsize=9)
    for ax in list(axes.flat)[len(cols) :]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def same_table(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> bool:
    """Row for row equal, but for the wall time of each case and where its log was written."""

    def strip(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{k: v for k, v in r.items() if k not in ("run_s", "log")} for r in rows]

    return strip(a) == strip(b)


def timed_run(argv: list[str]) -> None:
    """One run of the sweep benchmark, in a new process (``argv``: spec, folder, workers[, part, parts]):
    the spec into the folder, its wall time printed as ``WALL <s>`` (the run only: cases, and a local
    cluster's start and close).  With ``part`` and ``parts``: only the cases ``part::parts``, here, one
    after the other (no Dask; the benchmark's host ceiling runs ``parts`` of them at once)."""
    spec_path, folder, workers = argv[0], argv[1], int(argv[2])
    from harness import native

    native.single_threaded_blas()
    native.activate()
    from harness.experiments import sweep

    spec = sweep.load_spec(spec_path)
    shutil.rmtree(folder, ignore_errors=True)
    if len(argv) < 5:
        t0 = time.perf_counter()
        sweep.run(spec, Path(folder), workers=workers)
        print(f"WALL {time.perf_counter() - t0:.6f}", flush=True)
        return
    part, parts = int(argv[3]), int(argv[4])
    todo = sweep.cases(spec)[part::parts]
    out = Path(folder)
    out.mkdir(parents=True)
    with (out / "cases.jsonl").open("w") as sink:
        sink.write(json.dumps({"spec": spec.digest, "cases": len(todo), "part": part, "parts": parts}) + "\n")

        def done(row: dict[str, Any]) -> None:
            sink.write(json.dumps(row) + "\n")

        t0 = time.perf_counter()
        sweep.run_local(todo, out, done)
        wall = time.perf_counter() - t0
    print(f"WALL {wall:.6f}", flush=True)


def _walls(runs: list[tuple[str, subprocess.Popen[str]]]) -> list[float]:
    """Each run's ``WALL`` figure, once all have ended; BenchError naming the first that failed."""
    walls = []
    for what, proc in runs:
        stdout, stderr = proc.communicate()
        lines = [x for x in stdout.splitlines() if x.startswith("WALL ")]
        if proc.returncode != 0 or not lines:
            tail = (stderr.strip().splitlines() or ["no output"])[-1]
            raise BenchError(f"the {what} failed: {tail}")
        walls.append(float(lines[-1].split()[1]))
    return walls


def _start(args: list[str]) -> subprocess.Popen[str]:
    code = "import sys; from harness.experiments.sweeptable import timed_run; timed_run(sys.argv[1:])"
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def journal_rows(folder: Path) -> list[dict[str, Any]]:
    """The rows of the journal ``FOLDER/cases.jsonl``, in case order."""
    rows = [json.loads(line) for line in (folder / "cases.jsonl").read_text().splitlines()[1:]]
    return sorted(rows, key=lambda r: int(r["index"]))


def benchmark(spec_path: Path, out: Path, workers: int, repeat: int = 3) -> dict[str, Any]:
    """The sweep benchmark: the spec on 1 worker (no Dask) and on ``workers`` (a local Dask cluster),
    ``repeat`` times each, alternating, every run in a new process (each starts cold, as a user's
    ``wgbench sweep`` does); the best and median wall times, the speed-up of the bests, and whether
    every run gave the same table.

    And the host's ceiling: ``workers`` plain processes started at once, no Dask, each running
    every ``workers``-th case (its wall time the last one's).  What it loses against ``workers``
    times the 1-worker speed is what the host's cores lose running side by side; what the Dask run
    loses against it is Dask's (its import, its cluster, its scheduling)."""
    import statistics

    walls: dict[Any, list[float]] = {1: [], workers: [], "split": []}
    tables: list[list[dict[str, Any]]] = []
    for _ in range(repeat):
        for n in (1, workers):
            folder = out / f"workers-{n}"
            walls[n] += _walls([(f"{n}-worker run", _start([str(spec_path), str(folder), str(n)]))])
            tables.append(journal_rows(folder))
        folders = [out / f"split-{part}" for part in range(workers)]
        procs = [_start([str(spec_path), str(f), "1", str(part), str(workers)]) for part, f in enumerate(folders)]
        walls["split"].append(max(_walls([(f"split run {k + 1}/{workers}", p) for k, p in enumerate(procs)])))
        tables.append(sorted((r for f in folders for r in journal_rows(f)), key=lambda r: int(r["index"])))
    best_1, best_n, best_split = min(walls[1]), min(walls[workers]), min(walls["split"])
    return {
        "cases": len(tables[0]),
        "workers": workers,
        "repeat": repeat,
        "wall_1_s": best_1,
        f"wall_{workers}_s": best_n,
        "wall_split_s": best_split,
        "median_1_s": statistics.median(walls[1]),
        f"median_{workers}_s": statistics.median(walls[workers]),
        "median_split_s": statistics.median(walls["split"]),
        "walls_1_s": walls[1],
        f"walls_{workers}_s": walls[workers],
        "walls_split_s": walls["split"],
        "speedup": best_1 / best_n,
        "ceiling": best_1 / best_split,
        "identical": all(same_table(tables[0], t) for t in tables[1:]),
    }
