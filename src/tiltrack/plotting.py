"""Figures (matplotlib only): they take results and return figures; no simulation, no files."""

from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from tiltrack.control.modes import (
    MODE_COASTING,
    MODE_FALLBACK,
    MODE_LOST,
    MODE_NAMES,
    MODE_SEARCHING,
)
from tiltrack.sim.result import ERROR_NAMES, SimulationResult

__all__ = ["PANELS", "estimator_figure", "fig5", "integral_figure", "loss_figure",
           "noise_figure", "occlusion_figure", "panel_commands", "panel_errors", "panel_paths",
           "panel_si", "quantization_figure", "shade_modes", "single_panel",
           "singularity_figure", "suite_bars", "suite_heatmap", "sweep_maps",
           "theorem2_figure"]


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


MODE_COLORS = {MODE_FALLBACK: "tab:orange", MODE_LOST: "tab:red", MODE_SEARCHING: "tab:gray",
               MODE_COASTING: "tab:cyan"}


def shade_modes(ax: Axes, result: SimulationResult) -> None:
    """Shade the intervals spent in the fallback, lost, searching and coasting modes."""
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


# Figures of the robustness studies (`tiltrack.experiments.robustness`).


def _time_axes(ax: Axes, title: str, ylabel: str) -> None:
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def estimator_figure(study: Any) -> Figure:
    """Kalman estimate of the target's velocity and the tracking error it gives."""
    k, tv = study.kalman, study.true_velocity
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    a, b, c = fig.subplots(1, 3)
    t = k["t"]
    for comp, color in (("x", "tab:blue"), ("z", "tab:green")):
        a.plot(t, k[f"target_v{comp}_est"], color=color, lw=0.8, label=f"v_{comp} estimated")
        a.plot(t, k[f"target_v{comp}"], color="k", ls=":", lw=1.2)
    a.plot([], [], color="k", ls=":", label="true")
    _time_axes(a, "(a) target velocity", "[m/s]")
    err = np.linalg.norm(np.stack([k[f"target_v{c}_est"] - k[f"target_v{c}"] for c in "xyz"],
                                  axis=1), axis=1)
    b.semilogy(t, np.maximum(err, 1e-6), lw=0.8, label="|V_est - V|")
    shade_modes(b, k)
    _time_axes(b, "(b) estimate error", "[m/s]")
    c.plot(t, tv.errors[:, 0], lw=0.8, color="k", label="x_e, true velocity")
    c.plot(t, k.errors[:, 0], lw=0.8, color="tab:red", alpha=0.8, label="x_e, Kalman")
    c.set_ylim(-8, 8)
    _time_axes(c, "(c) tracking error", "[px]")
    fig.suptitle("Kalman target-velocity estimate, 'noisy' scenario (noise, bursts of drops, "
                 "latency, outliers)")
    return fig


def quantization_figure(study: Any) -> Figure:
    """Steady-state image errors and wheel speeds with and without error feedback."""
    fig = Figure(figsize=(12, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    runs = (("plain rounding", study.plain, "tab:red"),
            ("error feedback", study.error_feedback, "tab:blue"))
    for label, r, color in runs:
        t = r["t"]
        tail = t >= t[-1] - 30.0
        axes[0].plot(t[tail], r.errors[tail, 0], color=color, lw=0.9, label=label)
        axes[1].plot(t[tail], r.errors[tail, 2], color=color, lw=0.9, label=label)
        window = (t >= t[-1] - 5.0)
        axes[2].step(t[window], r["wheel_r"][window], where="post", color=color, lw=0.9,
                     label=f"right wheel, {label}")
    _time_axes(axes[0], "(a) x_e, last 30 s", "[px]")
    _time_axes(axes[1], "(b) d_e, last 30 s", "[px]")
    _time_axes(axes[2], "(c) applied wheel speed, last 5 s", "[m/s]")
    q = study.metrics["wheel_quantum_m_s"]
    fig.suptitle(f"Wheel speeds quantized to {q * 100:g} cm/s on the paper's circle")
    return fig


def singularity_figure(study: Any) -> Figure:
    """The supervisor's switch near the singular set, and the same run without it."""
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(2, 2)
    sup, uns = study.supervised, study.unsupervised
    panel_si(axes[0, 0], sup)
    axes[0, 0].set_title("(a) SI with the supervisor (shaded: fallback)")
    panel_commands(axes[0, 1], sup)
    axes[0, 1].set_title("(b) commands with the supervisor")
    t = sup["t"]
    for i, name in enumerate(ERROR_NAMES):
        axes[1, 0].plot(t, sup.errors[:, i], lw=0.9, label=name)
    shade_modes(axes[1, 0], sup)
    _time_axes(axes[1, 0], "(c) image errors with the supervisor", "[px]")
    for i, name in enumerate(ERROR_NAMES):
        axes[1, 1].plot(uns["t"], uns.errors[:, i], lw=0.9, label=name)
    shade_modes(axes[1, 1], uns)
    axes[1, 1].set_ylim(-300, 300)
    _time_axes(axes[1, 1], "(d) image errors without it (clipped)", "[px]")
    fig.suptitle("'singular': a target climbing above the head; PID fallback below SI = "
                 f"{sup.scenario.supervisor.si_threshold:g} px")
    return fig


def loss_figure(study: Any) -> Figure:
    """Loss, stop, search and reacquisition in the 'lost' and 'occluded' scenarios."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    for row, (name, r) in enumerate((("lost", study.lost), ("occluded", study.occluded))):
        t = r["t"]
        axes[row, 0].plot(t, r["x_i"], color="k", lw=0.9, label="x_i (true)")
        axes[row, 0].plot(t, r["x_i_meas"], color="tab:blue", lw=0.9, ls="--",
                          label="x_i measured")
        half = r.scenario.camera.image_width / 2
        axes[row, 0].set_ylim(-2.5 * half, 2.5 * half)
        axes[row, 0].axhline(r.scenario.camera.image_width - r.scenario.camera.cx, color="gray",
                             lw=0.8)
        axes[row, 0].axhline(-r.scenario.camera.cx, color="gray", lw=0.8)
        shade_modes(axes[row, 0], r)
        _time_axes(axes[row, 0], f"({'ac'[row]}) '{name}': x_i and the image edges", "[px]")
        v, w = (r["wheel_r"] + r["wheel_l"]) / 2, (r["wheel_r"] - r["wheel_l"]) / \
            r.scenario.robot.wheel_base
        axes[row, 1].plot(t, v, label="v applied [m/s]")
        axes[row, 1].plot(t, w, label="w applied [rad/s]")
        shade_modes(axes[row, 1], r)
        _time_axes(axes[row, 1], f"({'bd'[row]}) '{name}': applied motion", "")
    fig.suptitle("Target loss: ramp to a stop, search, reacquire")
    return fig


def occlusion_figure(study: Any) -> Figure:
    """Delay to tracking again against the occlusion's length, before and after coasting and
    the predicted search; and the longest occlusion's run (after)."""
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    ax = axes[0]
    for variant, color, data in (("before", "tab:red", study.before),
                                 ("after", "tab:blue", study.after)):
        for k, (phase, marker) in enumerate(zip(study.phases, "o^s", strict=True)):
            ax.plot(study.lengths, data[k], color=color, marker=marker, ms=4, lw=0.8,
                    label=f"{variant}, hidden from {phase:g} s")
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.set_xlabel("occlusion [s]")
    ax.set_ylabel("tracking again after the target shows [s]")
    ax.set_title("(a) 'occluded', one occlusion at three phases")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="x-small")
    r = study.hidden
    t = r["t"]
    axes[1].plot(t, r["x_i"], color="k", lw=0.9, label="x_i (true)")
    axes[1].plot(t, r["x_i_meas"], color="tab:blue", lw=0.9, ls="--", label="x_i measured")
    half = r.scenario.camera.image_width / 2
    axes[1].axhline(half, color="gray", lw=0.8)
    axes[1].axhline(-half, color="gray", lw=0.8)
    axes[1].set_ylim(-2.5 * half, 2.5 * half)
    shade_modes(axes[1], r)
    (start, end), = r.scenario.sensing.occlusions
    for ax_ in axes[1:]:
        ax_.set_xlim(start - 3.0, end + 6.0)
    _time_axes(axes[1], f"(b) hidden {start:g}-{end:g} s: x_i", "[px]")
    v = (r["wheel_r"] + r["wheel_l"]) / 2
    w = (r["wheel_r"] - r["wheel_l"]) / r.scenario.robot.wheel_base
    axes[2].plot(t, v, label="v applied [m/s]")
    axes[2].plot(t, w, label="w applied [rad/s]")
    shade_modes(axes[2], r)
    _time_axes(axes[2], "(c) coast, stop, search", "")
    fig.suptitle("Occlusions on the paper's circle: coasting on the prediction, then a search "
                 "that looks where the target will be")
    return fig


def noise_figure(study: Any) -> Figure:
    """Tracking share and RMS image error against the real pixel noise, the filter assuming
    0.5 px: before, after (noise estimated online) and told the true noise."""
    fig = Figure(figsize=(11, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    styles = {"before": ("tab:red", "-"), "after": ("tab:blue", "-"), "told": ("k", ":")}
    for variant, (color, style) in styles.items():
        for m, (model, marker) in enumerate(zip(study.models, "os", strict=True)):
            label = f"{variant}, noise on the {model}"
            axes[0].plot(study.levels, 100 * study.tracking[variant][m], color=color, ls=style,
                         marker=marker, ms=4, label=label)
            axes[1].semilogy(study.levels, study.rms_px[variant][m], color=color, ls=style,
                             marker=marker, ms=4, label=label)
    axes[0].set_ylabel("tracking after 5 s [%]")
    axes[0].set_title("(a) time tracking")
    axes[1].set_ylabel("RMS image error after 5 s [px]")
    axes[1].set_title("(b) image error (lost runs: the target far off the image)")
    for ax in axes:
        ax.set_xlabel("real pixel noise [px] (the filter assumes 0.5 px)")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize="x-small")
    fig.suptitle("'noisy' with pixel noise only: the filter not told the detector's noise")
    return fig


def _outcome_image(data: Any) -> NDArray[np.float64]:
    """RGB per cell: green converged, orange bounded offset, red lost, mixed by fraction."""
    colors = np.array([[0.2, 0.65, 0.3], [0.95, 0.6, 0.1], [0.85, 0.15, 0.15]])
    return np.asarray(np.einsum("guk,kc->guc", data.fractions, colors), dtype=np.float64)


def _map_panel(ax: Axes, data: Any, title: str) -> None:
    ax.imshow(_outcome_image(data), origin="lower", aspect="auto")
    ax.set_xticks(range(len(data.levels)), [f"{v:g}" for v in data.levels])
    ax.set_yticks(range(len(data.gain_scales)), [f"{v:g}" for v in data.gain_scales])
    for gi in range(len(data.gain_scales)):
        for li in range(len(data.levels)):
            off = data.median_offset_px[gi, li]
            ax.text(li, gi, "lost" if not np.isfinite(off) or off > 100 else f"{off:.2g}",
                    ha="center", va="center", fontsize=7)
    ax.set_xlabel("uncertainty level (f_x, W, feed-forward within +-)")
    ax.set_ylabel("gain scale (x rho)")
    ax.set_title(title)


def theorem2_figure(study: Any) -> Figure:
    """eq. 16 checked, eq. 17's bounds measured, the robustness maps with and without integral."""
    fig = Figure(figsize=(12, 9), layout="constrained")
    axes = fig.subplots(2, 2)
    m = study.moving_rates
    v = 0.5 * np.sum(m.errors**2, axis=1)
    axes[0, 0].plot(m.t, np.gradient(v, m.t), color="k", lw=1.5, label="dV/dt (trace)")
    axes[0, 0].plot(m.t, m.lyapunov_rate, color="tab:orange", lw=1.0, ls="--",
                    label="-(f + delta f) (eq. 16)")
    axes[0, 0].set_xlim(0, 30)
    _time_axes(axes[0, 0], "(a) eq. 16 on the circle, f_x and W +20 %", "[px^2/s]")
    ax = axes[0, 1]
    rates = study.moving.scenario.controller.rates
    for i, (name, color) in enumerate(zip(ERROR_NAMES, ("tab:blue", "tab:orange", "tab:green"),
                                          strict=True)):
        ax.loglog(study.floors, study.moving_bounds[:, i], color=color, marker="o", ms=3,
                  label=f"{name}: circle")
        ax.loglog(study.floors, study.static_bounds[:, i], color=color, ls=":", marker="x",
                  ms=3, label=f"{name}: static")
        ax.axhline(rates[i], color=color, lw=0.8, alpha=0.6)
    ax.set_xlabel("|x_e,i| >= [px]")
    ax.set_ylabel("smallest delta~_i of eq. 17 [1/s]")
    ax.set_title("(b) eq. 17's bound: grows as 1/|e| on the circle (lines: rho_i beta_i)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="x-small", ncol=2)
    _map_panel(axes[1, 0], study.plain_map, "(c) plain law: outcome (text: median max|e| px)")
    _map_panel(axes[1, 1], study.integral_map, "(d) with integral action")
    fig.suptitle("Theorem 2 measured (green: converged < 1 px, orange: bounded offset, "
                 "red: lost)")
    return fig


def integral_figure(study: Any) -> Figure:
    """The steady offset of the plain law under 20 % errors, and integral action removing it."""
    fig = Figure(figsize=(11, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    for r, label, color in ((study.moving, "plain law", "tab:red"),
                            (study.moving_integral, "integral action", "tab:blue")):
        axes[0].plot(r["t"], r.errors[:, 0], color=color, label=f"x_e, {label}")
        axes[1].plot(r["t"], r.errors[:, 2], color=color, label=f"d_e, {label}")
    _time_axes(axes[0], "(a) x_e", "[px]")
    _time_axes(axes[1], "(b) d_e", "[px]")
    fig.suptitle("The paper's circle with f_x and W 20 % too large")
    return fig


def suite_heatmap(controllers: list[str], scenarios: list[str], mean: NDArray[np.float64],
                  metric: str) -> Figure:
    """The suite's main metric, controller by scenario (log colour scale, values written)."""
    fig = Figure(figsize=(max(6.0, 0.7 * len(scenarios) + 2.0), 0.6 * len(controllers) + 2.2),
                 layout="constrained")
    ax = fig.subplots()
    shown = np.log10(np.maximum(mean, 1e-3))
    image = ax.imshow(shown, aspect="auto", cmap="viridis_r")
    ax.set_xticks(range(len(scenarios)), scenarios, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(controllers)), controllers)
    for i in range(len(controllers)):
        for j in range(len(scenarios)):
            ax.text(j, i, f"{mean[i, j]:.2g}", ha="center", va="center", fontsize=7,
                    color="w" if shown[i, j] > np.nanmean(shown) else "k")
    fig.colorbar(image, ax=ax, label=f"log10 {metric}")
    ax.set_title(f"Suite: {metric}, mean over seeds (lower is better)")
    return fig


def suite_bars(controllers: list[str], scenarios: list[str], mean: NDArray[np.float64],
               spread: NDArray[np.float64], metric: str) -> Figure:
    """Per scenario, each controller's mean with its spread over seeds (log scale)."""
    fig = Figure(figsize=(max(8.0, 0.9 * len(scenarios)), 4.2), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(controllers)
    x = np.arange(len(scenarios))
    for i, name in enumerate(controllers):
        ax.bar(x + (i - (len(controllers) - 1) / 2) * width, np.maximum(mean[i], 1e-3), width,
               yerr=spread[i], capsize=2, label=name)
    ax.set_yscale("log")
    ax.set_xticks(x, scenarios, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel(metric)
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize="small")
    ax.set_title("Suite: per scenario, mean and spread over seeds")
    return fig


def sweep_maps(spec: Any, points: list[tuple[float, ...]], mean: NDArray[np.float64],
               success: NDArray[np.float64]) -> Figure:
    """A sweep's metric and success rate over its first two axes (a grid's cells, averaged
    over any further axes; the points of a random or Latin-hypercube layout)."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    names = [a.key + (" (x)" if a.scale else "") for a in spec.axes]
    pts = np.array(points)
    for ax, values, title, cmap in ((axes[0], mean, f"{spec.metric}, mean", "viridis_r"),
                                    (axes[1], success, "success rate", "RdYlGn")):
        if pts.shape[1] == 1:
            ax.plot(pts[:, 0], values, marker="o")
            ax.set_xlabel(names[0])
        elif spec.layout == "grid":
            xs, ys = sorted(set(pts[:, 0])), sorted(set(pts[:, 1]))
            grid = np.full((len(xs), len(ys)), np.nan)
            for i, x in enumerate(xs):
                for j, y in enumerate(ys):
                    here = (pts[:, 0] == x) & (pts[:, 1] == y)
                    grid[i, j] = np.nanmean(values[here])
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap=cmap)
            ax.set_yticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_xticks(range(len(ys)), [f"{v:g}" for v in ys])
            for i in range(len(xs)):
                for j in range(len(ys)):
                    ax.text(j, i, f"{grid[i, j]:.2g}", ha="center", va="center", fontsize=7)
            ax.set_ylabel(names[0])
            ax.set_xlabel(names[1])
            fig.colorbar(image, ax=ax)
        else:
            image = ax.scatter(pts[:, 1], pts[:, 0], c=values, cmap=cmap, s=25)
            ax.set_ylabel(names[0])
            ax.set_xlabel(names[1])
            fig.colorbar(image, ax=ax)
        ax.set_title(title)
    fig.suptitle(f"Sweep of '{spec.base.name}', {spec.trials} trials a point")
    return fig


def physics_figure(study: Any) -> Figure:
    """The physics study (`tiltrack.experiments.physics`): the paper's run in the kinematic
    and the MuJoCo world (paths; the image errors' difference), the `square` walk's image
    error and the `lost` dash's time lost against the wheels' time constant, per floor
    friction, with the kinematic world's value."""
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    axes = fig.subplots(1, 4)
    k, p = study.kinematic, study.physical
    ax = axes[0]
    ax.plot(k["robot_x"], k["robot_z"], color="k", lw=1.0, label="robot, kinematic")
    ax.plot(p["robot_x"], p["robot_z"], color="tab:blue", lw=1.0, ls="--",
            label="robot, MuJoCo")
    ax.plot(k["target_x"], k["target_z"], color="tab:red", lw=0.8, ls=":", label="target")
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_xaxis()  # +x is to the left in the paper's frame
    ax.set_xlabel("x [m] (left)")
    ax.set_ylabel("z [m] (forward)")
    ax.set_title("(a) 'paper': paths in both worlds")
    ax.legend(fontsize="x-small")
    ax.grid(alpha=0.3)
    t = k["t"]
    colors = ("tab:blue", "tab:orange", "tab:green")
    for i, (name, color) in enumerate(zip(ERROR_NAMES, colors, strict=True)):
        axes[1].plot(t, p.errors[:, i] - k.errors[:, i], color=color, lw=1.0, label=name)
    _time_axes(axes[1], "(b) 'paper': image errors, MuJoCo - kinematic", "[px]")
    ticks = list(study.time_constants)
    for ax, data, base, title, unit in (
            (axes[2], study.rms_px, study.kinematic_rms_px, "(c) 'square': RMS image error",
             "[px] (second half)"),
            (axes[3], study.time_lost_s, study.kinematic_time_lost_s, "(d) 'lost': time lost",
             "[s]")):
        for row, friction in zip(data, study.frictions, strict=True):
            ax.plot(ticks, row, marker="o", ms=4, lw=1.0, label=f"MuJoCo, friction {friction:g}")
        ax.axhline(base, color="k", ls="--", lw=1.0, label="kinematic world")
        ax.set_xscale("log")
        ax.set_xticks(ticks, [f"{tau:g}" for tau in ticks])
        ax.minorticks_off()
        ax.set_xlabel("wheel time constant [s]")
        ax.set_ylabel(unit)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="x-small")
    fig.suptitle("The physics world: a body with mass, motors with a bandwidth, a floor with "
                 "friction (MuJoCo), against the kinematic world of eq. 1")
    return fig


def tuning_front(spec: Any, table: dict[str, list[Any]], default: dict[str, float] | None
                 ) -> Figure:
    """A tuning study's candidates in its objectives (`tiltrack.experiments.tuning`): two
    objectives against each other, the Pareto front of the feasible joined; one objective
    against the candidate's number. The controller's default is marked where it is scored."""
    fig = Figure(figsize=(6.4, 4.6), layout="constrained")
    ax = fig.subplots()
    feasible = np.array(table["feasible"], bool)
    best = np.array(table["best"], bool)
    first = np.array(table[spec.objectives[0]], float)
    x = (np.array(table[spec.objectives[1]], float) if len(spec.objectives) == 2
         else np.array(table["trial"], float))
    ax.scatter(x[~feasible], first[~feasible], s=14, c="0.7", marker="x", label="infeasible")
    ax.scatter(x[feasible & ~best], first[feasible & ~best], s=14, c="tab:blue",
               label="feasible")
    order = np.argsort(x[best])
    ax.plot(x[best][order], first[best][order], "o-", c="tab:red", ms=5,
            label="Pareto front" if len(spec.objectives) == 2 else "best")
    if default is not None:
        dx = default[spec.objectives[1]] if len(spec.objectives) == 2 else 0.0
        ax.plot(dx, default[spec.objectives[0]], "*", c="k", ms=14, label="default gains")
    ax.set_xlabel(spec.objectives[1] if len(spec.objectives) == 2 else "candidate")
    ax.set_ylabel(spec.objectives[0])
    ax.set_title(f"{spec.name}: {len(first)} candidates ({spec.sampler}), "
                 f"{spec.seeds} seeds each")
    ax.legend(fontsize=8)
    return fig


def tuning_fronts(objectives: Any, fronts: Any) -> Figure:
    """Each controller's tuned candidates and Pareto front (`tiltrack.experiments.suite
    .tuned_fronts`): the error against the effort, one colour a controller."""
    fig = Figure(figsize=(7.0, 4.8), layout="constrained")
    ax = fig.subplots()
    error, effort = objectives
    for k, (kind, (points, front)) in enumerate(fronts.items()):
        colour = f"C{k}"
        ax.scatter(points[:, 1], points[:, 0], s=8, c=colour, alpha=0.25)
        ax.plot(front[:, 1], front[:, 0], "o-", c=colour, ms=4, label=f"{kind} front")
    ax.set_xlabel(effort)
    ax.set_ylabel(error)
    ax.set_yscale("log")
    ax.set_title("Tuned on the tuning scenario: every controller, the same budget")
    ax.legend(fontsize=8)
    return fig
