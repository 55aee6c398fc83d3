"""Plots in the paper's layout: position and reference on top, the control signal below, time in s.

Truth (solid, thick) and the ECU's estimate (dashed, thin, another colour)
stay apart where they overlap; with :class:`Marks` the spec is drawn: each
step instant, the settling band around each demand and the settling time the
spec allows.  The lower panel is labelled per actuator: the electric one's
PWM with its 50 % no-torque line, the vacuum one's EPC duty.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dbc.errors import ConfigError
from harness.analysis.trace import Trace


def plot_format(path: Path | str) -> str:
    """The image format ``path`` names by its extension (``png``, ``svg``, ``pdf``...); ConfigError when it
    names none, or is a directory.  Checked before a run, so that a bad ``--plot`` costs no run."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"cannot write plot {path}: it is a directory")
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    fmt = path.suffix[1:].lower()
    if fmt not in formats:
        known = ", ".join(f".{f}" for f in sorted(formats))
        what = f"extension {path.suffix!r}" if fmt else "no extension"
        raise ConfigError(f"cannot write plot {path}: {what}; name the format ({known})")
    return fmt


@dataclass(frozen=True)
class Marks:
    """What a plot draws of the spec: the step instants (bench time) with their demands, the settling band
    (a fraction of each step's size around its demand) and the settling time allowed."""

    steps: tuple[tuple[float, float], ...] = ()  # (t_s, demand %), the first the initial demand
    end_s: float | None = None  # the run's end (the last step's band ends there)
    band_frac: float | None = None
    settling_s: float | None = None


# the lower panel per actuator: its label, and the reference line that means something for it
_LOWER = {
    "electric": ("PWM duty [%]", (50.0, "50 %: no torque (above opens, below closes)")),
    "vacuum": ("EPC duty [%]\n(100 = vented: the spring closes)", None),
}


def figure(
    trace: Trace, title: str = "", t0: float = 0.0, *, actuator: str = "electric", marks: Marks | None = None
) -> Any:
    """The run's matplotlib figure: truth, ECU estimate and reference on top (with the spec's marks),
    the actuator's control signal below.  Close it with ``matplotlib.pyplot.close``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_pos, pos = trace.signal("Truth_Position")
    if t_pos.size == 0:
        raise ConfigError("nothing to plot: the trace has no HIL_Truth frames")
    t_ref, ref = trace.signal("Demand_Position")
    t_pwm, pwm = trace.signal("Command_Duty")
    t_est, est = trace.signal("Status_Position")
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(8, 5.5), constrained_layout=True, gridspec_kw={"height_ratios": (2, 1)}
    )
    if marks is not None:
        _draw_marks(ax1, ax2, marks, t0)
    ax1.step(t_ref - t0, ref, where="post", color="tab:red", lw=1.0, label="reference (demand)")
    ax1.plot(t_pos - t0, pos, color="tab:blue", lw=2.0, ls="-", label="position: truth (HIL_Truth)", zorder=3)
    if t_est.size:
        ax1.plot(t_est - t0, est, color="tab:orange", lw=1.0, ls=(0, (4, 2)), label="position: ECU estimate", zorder=4)
    ax1.set_ylabel("wastegate position [%]\n(100 = closed)")
    ax1.set_ylim(-5, 105)
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="best", fontsize=7)
    if title:
        import textwrap

        ax1.set_title("\n".join(textwrap.wrap(title, 80)), fontsize=10)
    label, line = _LOWER.get(actuator, ("control signal [%]", None))
    ax2.plot(t_pwm - t0, pwm, color="tab:purple", lw=0.8, label=label.split("\n")[0])
    if line is not None:
        ax2.axhline(line[0], color="grey", lw=0.8, ls=":", label=line[1])
    ax2.set_ylabel(label)
    ax2.set_xlabel("time [s]")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize=7)
    return fig


def _draw_marks(ax1: Any, ax2: Any, marks: Marks, t0: float) -> None:
    steps = marks.steps
    for i, (t_s, demand) in enumerate(steps):
        if i == 0:
            continue
        first = i == 1
        for ax in (ax1, ax2):
            ax.axvline(
                t_s - t0, color="black", lw=0.6, ls="--", alpha=0.5, label="step" if first and ax is ax1 else None
            )
        if marks.band_frac is None:
            continue
        t_next = steps[i + 1][0] if i + 1 < len(steps) else (marks.end_s if marks.end_s is not None else t_s + 1.0)
        half = marks.band_frac * abs(demand - steps[i - 1][1])
        pct = f"{marks.band_frac:.0%}"
        ax1.fill_between(
            [t_s - t0, t_next - t0], demand - half, demand + half, color="tab:green", alpha=0.25, lw=0,
            label=f"settling band (±{pct} of the step)" if first else None,
        )  # fmt: skip
        if marks.settling_s is not None and t_s + marks.settling_s < t_next:
            ax1.axvline(
                t_s + marks.settling_s - t0, color="tab:green", lw=0.8, ls="-.",
                label=f"settled by (step + {marks.settling_s:g} s)" if first else None,
            )  # fmt: skip


def plot_run(
    trace: Trace,
    path: Path | str,
    title: str = "",
    t0: float = 0.0,
    *,
    actuator: str = "electric",
    marks: Marks | None = None,
) -> Path:
    """Write a PNG (or any matplotlib format, by extension) of a run to exactly ``path``; returns the path."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fmt = plot_format(path)
    fig = figure(trace, title, t0, actuator=actuator, marks=marks)
    try:
        fig.savefig(path, dpi=110, format=fmt)  # the format given: matplotlib never appends an extension
    except OSError as err:
        raise ConfigError(f"cannot write plot {path}: {err.strerror or err}") from err
    except ValueError as err:
        raise ConfigError(f"cannot write plot {path}: {err}") from err
    finally:
        plt.close(fig)
    return path


def png_bytes(
    trace: Trace, title: str = "", t0: float = 0.0, *, actuator: str = "electric", marks: Marks | None = None
) -> bytes:
    """The run's plot as PNG bytes (for a report that embeds it)."""
    import io

    import matplotlib.pyplot as plt

    fig = figure(trace, title, t0, actuator=actuator, marks=marks)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=90, format="png")
    finally:
        plt.close(fig)
    return buf.getvalue()
