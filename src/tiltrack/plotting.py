"""Figures (matplotlib only): they take results and return figures; no simulation, no files."""

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from tiltrack.experiments.metrics import ERROR_NAMES
from tiltrack.sim.modes import MODE_FALLBACK, MODE_LOST, MODE_NAMES, MODE_SEARCHING
from tiltrack.sim.result import SimulationResult

__all__ = ["PANELS", "fig5", "panel_commands", "panel_errors", "panel_paths", "panel_si",
           "shade_modes", "single_panel"]


def panel_paths(ax: Axes, result: SimulationResult) -> None:
    """Fig. 5(a): both robots' paths on the ground plane, seen from above (x to the left)."""
    ax.plot(result["robot_x"], result["robot_z"], color="tab:blue", label="tracking robot")
    ax.plot(result["target_x"], result["target_z"], color="tab:red", ls="--", label="target")
    for name, color in (("robot", "tab:blue"), ("target", "tab:red")):
        ax.plot(result[f"{name}_x"][0], result[f"{name}_z"][0], "o", color=color, ms=5)
        ax.plot(result[f"{name}_x"][-1], result[f"{name}_z"][-1], "s", color=color, ms=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_xaxis()  # +x is to the left in the paper's frame
    ax.set_xlabel("x [m] (left)")
    ax.set_ylabel("z [m] (forward)")
    ax.set_title("(a) paths (o start, \u25a1 end)")
    ax.legend(loc="best", fontsize="small")
    ax.grid(alpha=0.3)


def panel_errors(ax: Axes, result: SimulationResult) -> None:
    """Fig. 5(b): image errors (solid) against eq. 9's exponential decay (dotted)."""
    t = result["t"]
    errors = result.errors
    rates = result.scenario.controller.rates
    colors = ("tab:blue", "tab:orange", "tab:green")
    for i, (name, color) in enumerate(zip(ERROR_NAMES, colors, strict=True)):
        ax.plot(t, errors[:, i], color=color, label=f"{name} (simulated)")
        ax.plot(t, errors[0, i] * np.exp(-rates[i] * t), color="k", ls=":", lw=1.2)
    ax.plot([], [], color="k", ls=":", label="eq. 9")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error [px]")
    ax.set_title("(b) image errors")
    # The ideal loop: the first 30 s, where eq. 9 is seen; a real robot's run: all of it.
    ax.set_xlim(0, min(t[-1], 30.0) if result.scenario.is_ideal else t[-1])
    shade_modes(ax, result)
    ax.legend(loc="best", fontsize="small")
    ax.grid(alpha=0.3)


def panel_commands(ax: Axes, result: SimulationResult) -> None:
    """Fig. 5(c): linear velocity v, angular velocity w and tilt velocity w_t."""
    t = result["t"]
    ax.plot(t, result["v"], label="v [m/s]")
    ax.plot(t, result["w"], label="w [rad/s]")
    ax.plot(t, result["w_t"], label="w_t [rad/s]")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("command")
    shade_modes(ax, result)
    ax.set_title("(c) velocity commands")
    ax.legend(loc="best", fontsize="small")
    ax.grid(alpha=0.3)


MODE_COLORS = {MODE_FALLBACK: "tab:orange", MODE_LOST: "tab:red", MODE_SEARCHING: "tab:gray"}


def shade_modes(ax: Axes, result: SimulationResult) -> None:
    """Shade the intervals spent in the fallback, lost and searching modes."""
    t, mode = result["t"], result["mode"].astype(int)
    for code, color in MODE_COLORS.items():
        inside = np.concatenate([[False], mode == code, [False]])
        starts = np.flatnonzero(inside[1:] & ~inside[:-1])
        ends = np.flatnonzero(~inside[1:] & inside[:-1])
        for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
            ax.axvspan(float(t[a]), float(t[min(int(b), len(t) - 1)]), color=color, alpha=0.15, lw=0,
                       label=MODE_NAMES[code] if k == 0 else None)


def panel_si(ax: Axes, result: SimulationResult) -> None:
    """Fig. 5(d): the singularity index of eq. 11, with the supervisor's thresholds."""
    si = result["si"]
    ax.plot(result["t"], si, color="tab:purple", label="SI")
    sup = result.scenario.supervisor
    lines = [(result.scenario.controller.min_si, "k", "--", "stop")]
    if sup.enabled:
        lines += [(sup.si_threshold, "tab:orange", "--", "to fallback"),
                  (sup.si_threshold + sup.hysteresis, "tab:green", ":", "back to the law")]
    for value, color, style, label in lines:
        ax.axhline(value, color=color, ls=style, lw=1, label=f"{label} ({value:g} px)")
    shade_modes(ax, result)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("SI [px]")
    peak = float(np.nanmax(si)) if np.any(np.isfinite(si)) else 1.0
    ax.set_ylim(0, 1.1 * max(min(peak, 4.0 * result.scenario.camera.fy), lines[-1][0]))
    ax.legend(loc="lower right", fontsize="small")
    ax.set_title("(d) singularity index (eq. 11)")
    ax.grid(alpha=0.3)


PANELS = {"paths": panel_paths, "errors": panel_errors, "commands": panel_commands,
          "si": panel_si}


def fig5(result: SimulationResult) -> Figure:
    """The four panels of Fig. 5 in one figure."""
    fig = Figure(figsize=(11, 8.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, panel in zip(axes.flat, PANELS.values(), strict=True):
        panel(ax, result)
    fig.suptitle(f"tiltrack: {result.scenario.name}")
    return fig


def single_panel(name: str, result: SimulationResult) -> Figure:
    """One panel of Fig. 5 as its own figure (name: a key of `PANELS`)."""
    fig = Figure(figsize=(5.5, 4.2), layout="constrained")
    PANELS[name](fig.subplots(), result)
    return fig
