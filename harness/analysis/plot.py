"""Plots in the paper's layout: position and reference on top, PWM below, time in s."""

from __future__ import annotations

from pathlib import Path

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


def plot_run(trace: Trace, path: Path | str, title: str = "", t0: float = 0.0) -> Path:
    """Write a PNG (or any matplotlib format, by extension) of a run to exactly ``path``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fmt = plot_format(path)
    t_pos, pos = trace.signal("Truth_Position")
    if t_pos.size == 0:
        raise ConfigError("nothing to plot: the trace has no HIL_Truth frames")
    t_ref, ref = trace.signal("Demand_Position")
    t_pwm, pwm = trace.signal("Command_Duty")
    t_est, est = trace.signal("Status_Position")
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5), constrained_layout=True)
    ax1.step(t_ref - t0, ref, where="post", color="tab:red", lw=1.2, label="reference")
    ax1.plot(t_pos - t0, pos, color="tab:blue", lw=1.4, label="position (truth)")
    if t_est.size:
        ax1.plot(t_est - t0, est, color="tab:green", lw=0.8, ls="--", label="position (ECU estimate)")
    ax1.set_ylabel("wastegate position [%]\n(100 = closed)")
    ax1.set_ylim(-5, 105)
    ax1.grid(True, alpha=0.3)
    ax1.legend(loc="best", fontsize=8)
    if title:
        import textwrap

        ax1.set_title("\n".join(textwrap.wrap(title, 80)), fontsize=10)
    ax2.plot(t_pwm - t0, pwm, color="tab:purple", lw=0.8, label="PWM duty")
    ax2.axhline(50.0, color="grey", lw=0.6, ls=":")
    ax2.set_ylabel("control signal [%]")
    ax2.set_xlabel("time [s]")
    ax2.grid(True, alpha=0.3)
    try:
        fig.savefig(path, dpi=110, format=fmt)  # the format given: matplotlib never appends an extension
    except OSError as err:
        raise ConfigError(f"cannot write plot {path}: {err.strerror or err}") from err
    except ValueError as err:
        raise ConfigError(f"cannot write plot {path}: {err}") from err
    finally:
        plt.close(fig)
    return path
