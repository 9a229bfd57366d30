"""The paper's Figures 3-16 from flight results (matplotlib, Agg backend; needs the
``plots`` extra). Input: a dict ``law -> SimulationResult``; output: PNG files.

Frames as the paper draws them: north, east and *altitude* (up) in metres.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from airship_fc.analysis.actuator_health import actuator_health
from airship_fc.analysis.metrics import body_velocity_error, estimator_errors
from airship_fc.errors import AirshipFcError

LAW_LABELS = {"ftss": "FTSS", "ft": "FT", "sm": "SM"}
LAW_STYLES = {"ftss": dict(color="tab:red", lw=1.4), "ft": dict(color="tab:blue", lw=1.0, ls="--"),
              "sm": dict(color="tab:green", lw=1.0, ls="-.")}
POS_LABELS = ("north", "east", "down")
ATT_LABELS = ("roll", "pitch", "yaw")
MAX_POINTS = 6000


def _plt():
    """matplotlib's pyplot on the Agg backend (imported here: it is the optional ``plots`` extra)."""
    try:
        import matplotlib
    except ImportError as exc:
        raise AirshipFcError(f"plotting needs matplotlib: pip install 'airship_fc[plots]' ({exc})") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _idx(t: np.ndarray, t_end: float | None = None, t_start: float = 0.0) -> np.ndarray:
    sel = np.nonzero((t >= t_start) & (t <= (t_end if t_end is not None else t[-1])))[0]
    step = max(1, sel.size // MAX_POINTS)
    return sel[::step]


def _envelope(t: np.ndarray, v: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min/max per block of the selected samples: decimation that cannot hide chattering
    (plain decimation aliases a period-2 oscillation into a false offset)."""
    if sel.size == 0:
        return t[sel], v[sel]
    a, b = sel[0], sel[-1] + 1
    n = b - a
    block = max(1, n // (MAX_POINTS // 2))
    m = n // block
    if block == 1 or m == 0:
        return t[a:b], v[a:b]
    vv = v[a:a + m * block].reshape(m, block)
    tt = t[a:a + m * block].reshape(m, block)[:, 0]
    return np.repeat(tt, 2), np.column_stack([vv.min(axis=1), vv.max(axis=1)]).ravel()


def _style(law: str) -> dict:
    return LAW_STYLES.get(law, dict(lw=1.0))


def _label(law: str) -> str:
    return LAW_LABELS.get(law, law)


def error_window_s(results: dict) -> float:
    """The transient window drawn in the error figures: 40 s, or the whole flight if shorter."""
    r = next(iter(results.values()))
    return float(min(40.0, r.t[-1]))


def figure_files() -> dict[int, str]:
    return {
        3: "fig03_trajectory_3d.png", 4: "fig04_trajectory_north_east.png",
        5: "fig05_trajectory_vertical_planes.png", 6: "fig06_ftss_position_errors_bounds.png",
        7: "fig07_ftss_attitude_errors_bounds.png", 8: "fig08_ft_errors.png", 9: "fig09_sm_errors.png",
        10: "fig10_ftss_errors.png", 11: "fig11_ft_velocity_errors.png", 12: "fig12_sm_velocity_errors.png",
        13: "fig13_ftss_velocity_errors.png", 14: "fig14_forces.png", 15: "fig15_torques.png",
        16: "fig16_estimation_errors.png", 17: "fig17_truth_estimate_increments.png",
        18: "fig18_actuators.png",
    }


def _save(plt, fig, path: Path, written: list) -> None:
    """Write one figure (PNG, 110 dpi), close it, and note its path."""
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)


def write_figures(results: dict, out_dir: str | Path) -> list[Path]:
    """Write Figures 3-16 for the laws in ``results`` (those missing a law are skipped)."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = figure_files()
    written: list[Path] = []
    ref = next(iter(results.values()))
    win = error_window_s(results)

    def save(fig, num):
        _save(plt, fig, out / names[num], written)

    # Fig. 3: 3-D trajectory
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    i = _idx(ref.t)
    ax.plot(ref.y_ref[i, 0], ref.y_ref[i, 1], -ref.y_ref[i, 2], color="k", lw=2.2, label="reference")
    for law, r in results.items():
        j = _idx(r.t)
        ax.plot(r.y[j, 0], r.y[j, 1], -r.y[j, 2], label=_label(law), **_style(law))
    ax.set_xlabel("north (m)")
    ax.set_ylabel("east (m)")
    ax.set_zlabel("altitude (m)")
    ax.set_title("Fig. 3  3-D trajectory tracking")
    ax.legend()
    fig.tight_layout()
    save(fig, 3)

    # Fig. 4: north-east plane with a zoom on the start
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, zoom in zip(axes, (False, True)):
        ax.plot(ref.y_ref[i, 1], ref.y_ref[i, 0], color="k", lw=2.2, label="reference")
        for law, r in results.items():
            j = _idx(r.t, 60.0 if zoom else None)
            ax.plot(r.y[j, 1], r.y[j, 0], label=_label(law), **_style(law))
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.grid(alpha=0.3)
        if zoom:
            y0 = ref.y[0]
            ax.set_xlim(y0[1] - 150, y0[1] + 600)
            ax.set_ylim(y0[0] - 150, y0[0] + 600)
            ax.set_title("first 60 s (enlarged)")
        else:
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title("Fig. 4  north-east plane")
            ax.legend()
    fig.tight_layout()
    save(fig, 4)

    # Fig. 5: north-altitude and east-altitude planes
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, c, name in zip(axes, (0, 1), ("north", "east")):
        ax.plot(ref.y_ref[i, c], -ref.y_ref[i, 2], color="k", lw=2.2, label="reference")
        for law, r in results.items():
            j = _idx(r.t)
            ax.plot(r.y[j, c], -r.y[j, 2], label=_label(law), **_style(law))
        ax.set_xlabel(f"{name} (m)")
        ax.set_ylabel("altitude (m)")
        ax.grid(alpha=0.3)
        ax.set_title(f"Fig. 5  {name}-altitude plane")
    axes[0].legend()
    fig.tight_layout()
    save(fig, 5)

    # Fig. 6-7: FTSS errors against the prescribed bounds
    if "ftss" in results:
        r = results["ftss"]
        e1 = r.e1_true  # the truth's error (with sensors the controller saw another: drawn thin)
        sensed = r.y_est is not None
        j = _idx(r.t, win)
        jl = _idx(r.t, min(r.t[-1], 300.0))
        for num, base, labels, unit, scale in ((6, 0, POS_LABELS, "m", 1.0), (7, 3, ATT_LABELS, "deg", 180 / math.pi)):
            fig, axes = plt.subplots(3, 2, figsize=(13, 8), sharex="col")
            for row, (c, name) in enumerate(zip(range(base, base + 3), labels)):
                ax = axes[row, 0]
                ax.plot(r.t[j], scale * e1[j, c], color="tab:red", label="error (truth)" if sensed else "error")
                if sensed:
                    ax.plot(r.t[j], scale * r.e1[j, c], color="tab:gray", lw=0.8, label="error (estimate)")
                ax.plot(r.t[j], scale * r.varpi[j, c], color="k", ls="--", lw=1, label="±ϖ bound")
                ax.plot(r.t[j], -scale * r.varpi[j, c], color="k", ls="--", lw=1)
                lim = scale * max(np.abs(e1[j, c]).max(), 1e-12) * 1.6
                ax.set_ylim(-lim, lim)
                ax.set_ylabel(f"{name} error ({unit})")
                ax = axes[row, 1]
                ax.semilogy(r.t[jl], scale * np.abs(e1[jl, c]) + 1e-30, color="tab:red", label="|error|")
                ax.semilogy(r.t[jl], scale * r.varpi[jl, c], color="k", ls="--", lw=1, label="bound ϖ")
                ax.set_ylim(bottom=max(1e-12, scale * np.abs(e1[jl, c]).min() + 1e-30))
                for a in axes[row]:
                    a.grid(alpha=0.3)
            axes[0, 0].legend(loc="upper right")
            axes[0, 1].legend(loc="upper right")
            kind = "position" if base == 0 else "attitude"
            axes[0, 0].set_title(f"Fig. {num}  FTSS {kind} errors within ±ϖ (transient)")
            axes[0, 1].set_title("|error| against the shrinking bound (log scale)")
            axes[-1, 0].set_xlabel("time (s)")
            axes[-1, 1].set_xlabel("time (s)")
            fig.tight_layout()
            save(fig, num)

    # Fig. 8-10: position and attitude errors per law; 11-13: body velocity errors per law
    for law, num_e, num_v in (("ft", 8, 11), ("sm", 9, 12), ("ftss", 10, 13)):
        if law not in results:
            continue
        r = results[law]
        j = _idx(r.t, win)
        save(_two_panels(plt, r.t[j], r.e1_true[j], POS_LABELS, ATT_LABELS, "position error (m)", "attitude error (deg)",
                         f"Fig. {num_e}  {_label(law)} position and attitude errors"), num_e)
        xe = body_velocity_error(r.y[j], r.x[j], r.y_ref[j], r.y_ref_dot[j])
        save(_two_panels(plt, r.t[j], xe, ("u", "v", "w"), ("p", "q", "r"), "velocity error (m/s)",
                         "angular rate error (deg/s)", f"Fig. {num_v}  {_label(law)} body velocity errors x - x_c"),
             num_v)

    # Fig. 14-15: forces and torques, transient (symlog) and steady state (linear)
    for num, base, labels, unit in ((14, 0, ("Fx", "Fy", "Fz"), "N"), (15, 3, ("Mx", "My", "Mz"), "N·m")):
        fig, axes = plt.subplots(3, 2, figsize=(12, 8), gridspec_kw={"width_ratios": [1, 2]})
        for row, name in enumerate(labels):
            c = base + row
            for law, r in results.items():
                t_split = min(win, 40.0)
                j0 = np.nonzero(r.t <= t_split)[0]
                j1 = np.nonzero((r.t > t_split) & (r.t <= 400.0))[0]
                axes[row, 0].plot(*_envelope(r.t, r.wrench[:, c], j0), label=_label(law), **_style(law))
                if j1.size:
                    axes[row, 1].plot(*_envelope(r.t, r.wrench[:, c], j1), label=_label(law), **_style(law))
            axes[row, 0].set_yscale("symlog", linthresh=1e4)
            axes[row, 0].set_ylabel(f"{name} ({unit})")
            for ax in axes[row]:
                ax.grid(alpha=0.3)
        axes[0, 0].set_title("transient (symlog)")
        axes[0, 1].set_title(f"Fig. {num}  {'force' if base == 0 else 'torque'} inputs after the transient "
                             "(to 400 s; min/max envelope per pixel)")
        if axes[0, 1].lines:
            axes[0, 1].legend(loc="upper right")
        else:
            axes[0, 0].legend(loc="upper right")
        axes[-1, 0].set_xlabel("time (s)")
        axes[-1, 1].set_xlabel("time (s)")
        fig.tight_layout()
        save(fig, num)

    # Fig. 16: FTSDO estimation errors (FTSS run); the estimate itself if the truth is unknown
    r = results.get("ftss", ref)
    j = _idx(r.t, min(win, 30.0))
    truth_known = not np.isnan(r.disturbance).all()
    err = r.disturbance - r.delta_hat if truth_known else r.delta_hat
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for c, name in enumerate(("Fx", "Fy", "Fz")):
        axes[0].plot(r.t[j], err[j, c], label=name)
    for c, name in enumerate(("Mx", "My", "Mz")):
        axes[1].plot(r.t[j], err[j, 3 + c], label=name)
    axes[0].set_ylabel("force estimation error (N)")
    axes[1].set_ylabel("torque estimation error (N·m)")
    axes[0].set_title(f"Fig. 16  FTSDO ({r.meta.get('observer')}) " + (
        f"estimation errors δ - δ̂, {_label(r.meta.get('law') or '')} run" if truth_known
        else "estimate δ̂ (the true δ is not in this log)"))
    for ax in axes:
        ax.set_yscale("symlog", linthresh=10.0)
    _finish_panels(axes)
    fig.tight_layout()
    save(fig, 16)
    sensed = {law: r for law, r in results.items() if r.y_est is not None}
    if sensed:
        _sensed_figure(plt, sensed, out / names[17], written)
    actuated = {law: r for law, r in results.items() if r.commands is not None}
    if actuated:
        _actuator_figure(plt, actuated, out / names[18], written)
    return written


def _actuator_figure(plt, results: dict, path: Path, written: list) -> None:
    """Fig. 18 (flights with actuators), for the first law: propeller thrusts and tilts, fin
    deflections (commanded dashed, delivered solid), the law's wrench against what the
    actuators delivered, and where the allocation fell short (shaded)."""
    law, r = next(iter(results.items()))
    names = r.meta.get("actuators", {}).get("commands") or [f"command {j}" for j in range(r.commands.shape[1])]
    i = _idx(r.t)
    t = r.t[i]
    fig, axes = plt.subplots(3, 2, figsize=(14, 11), sharex=True)
    groups = (("thrust_n", axes[0, 0], "thrust (kN)", 1e-3), ("tilt_rad", axes[1, 0], "tilt (deg)", 180 / np.pi),
              ("deflection_rad", axes[2, 0], "fin deflection (deg)", 180 / np.pi))
    for suffix, ax, label, scale in groups:
        for j, name in enumerate(names):
            if not name.endswith(suffix):
                continue
            line, = ax.plot(t, scale * r.positions[i, j], lw=1.0, label=name.split(".")[0])
            ax.plot(t, scale * r.commands[i, j], lw=0.6, ls="--", color=line.get_color())
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    act = r.meta.get("actuators") or {}
    health = actuator_health(r.t, r.commands, r.positions, r.power_w, names, act.get("limits"))
    travel = health["tilt_travel_mean_rad_per_h"]
    axes[0, 0].set_title(f"Fig. 18  actuators ({_label(law)}): delivered (solid), commanded (dashed)")
    if travel is not None:
        axes[1, 0].set_title(f"tilt travel {math.degrees(travel):,.0f} deg/h per swivel (mean)", fontsize=9)
    if health["fin_rate_rms_rad_s"] is not None:
        at = health.get("fins_at_limit_fraction")
        axes[2, 0].set_title(f"fin rate RMS {math.degrees(health['fin_rate_rms_rad_s']):.1f} deg/s "
                             f"(commands {math.degrees(health['fin_command_rate_rms_rad_s']):.1f} deg/s)"
                             + ("" if at is None else f"; at a limit {100 * at:.0f} % of the time"), fontsize=9)
    short = r.unmet[i].astype(bool)
    for c, (ax, unit, scale) in enumerate(((axes[0, 1], "force (kN)", 1e-3), (axes[1, 1], "torque (kN·m)", 1e-3))):
        for a, name in enumerate(("x", "y", "z")):
            line, = ax.plot(t, scale * r.wrench[i, 3 * c + a], lw=1.0, label=f"{'F' if c == 0 else 'M'}{name} delivered")
            ax.plot(t, scale * r.demand[i, 3 * c + a], lw=0.5, ls=":", color=line.get_color())
        lim = np.nanmax(np.abs(scale * r.wrench[i, 3 * c:3 * c + 3])) * 1.5 + 1e-9
        ax.set_ylim(-lim, lim)  # the law's demand may be far outside: what was delivered is the scale
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    axes[0, 1].set_title("law's wrench (dotted) and what the actuators delivered (solid)")
    ax = axes[2, 1]
    ax.fill_between(t, 0, short.astype(float), step="post", color="tab:red", alpha=0.3, lw=0,
                    label=f"allocation short ({100 * np.mean(r.unmet):.0f} % of periods)")
    if r.power_w is not None:
        ax2 = ax.twinx()
        ax2.plot(t, 1e-3 * r.power_w[i], color="k", lw=0.8,
                 label=f"electric power (mean {1e-3 * health['power_mean_w']:.0f} kW, "
                       f"peak {1e-3 * health['power_peak_w']:.0f} kW)")
        ax2.set_ylabel("propulsion electric power (kW)")
        ax2.legend(fontsize=7, loc="upper right")
    ax.set_ylim(0, 1.05)
    ax.set_yticks([])
    ax.set_xlabel("time (s)")
    axes[2, 0].set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="upper left")
    for text_t, text in (r.meta.get("actuators") or {}).get("faults", []):
        for a in axes.flat:
            a.axvline(text_t, color="tab:red", lw=1, ls="--")
        axes[0, 0].annotate(text, (text_t, axes[0, 0].get_ylim()[1]), fontsize=7, color="tab:red", va="top")
    fig.tight_layout()
    _save(plt, fig, path, written)


def _sensed_figure(plt, results: dict, path: Path, written: list) -> None:
    """Fig. 17 (flights with sensors): the truth's normalized error against the controller's
    own view, the estimator's errors, and how much each law's command chatters."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    ax = axes[0, 0]
    for law, r in results.items():
        i = _idx(r.t)
        ax.plot(r.t[i], (np.abs(r.e1_true) / r.varpi).max(axis=1)[i], label=f"{_label(law)} truth", **_style(law))
        ax.plot(r.t[i], (np.abs(r.e1) / r.varpi).max(axis=1)[i], color="tab:gray", lw=0.6)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="bound")
    ax.set_ylabel("max_i |e_i| / ϖ_i")
    ax.set_title("Fig. 17  judged against the truth (grey: the estimate's view)")
    law, r = next(iter(results.items()))
    err = estimator_errors(r)
    i = _idx(r.t)
    for c, name in enumerate(POS_LABELS):
        axes[0, 1].plot(r.t[i], err[i, c], label=name)
    axes[0, 1].set_ylabel("estimate − truth (m)")
    axes[0, 1].set_title(f"state estimator errors ({_label(law)} run): position")
    for c, name in enumerate(ATT_LABELS):
        axes[1, 0].plot(r.t[i], np.degrees(err[i, 3 + c]), label=name)
    axes[1, 0].set_ylabel("estimate − truth (deg)")
    axes[1, 0].set_xlabel("time (s)")
    axes[1, 0].set_title("attitude")
    ax = axes[1, 1]
    names = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    width = 0.8 / len(results)
    for n, (law, r) in enumerate(results.items()):
        inc = np.sqrt(np.mean(np.diff(r.wrench, axis=0) ** 2, axis=0))
        ax.bar(np.arange(6) + n * width, inc, width, label=_label(law), color=_style(law).get("color"))
    ax.set_xticks(np.arange(6) + 0.4 - width / 2, names)
    ax.set_yscale("log")
    ax.set_ylabel("RMS of τ(k) − τ(k−1) (N, N·m)")
    ax.set_title("control increments: how much the command chatters")
    for a in axes.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    axes[0, 0].set_xlabel("time (s)")
    axes[0, 1].set_xlabel("time (s)")
    fig.tight_layout()
    _save(plt, fig, path, written)


def _two_panels(plt, t, v, top_labels, bottom_labels, top_unit, bottom_unit, title):
    """Components 0-2 of ``v`` (n, 6) on top as they are, 3-5 below in degrees."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for c, name in enumerate(top_labels):
        axes[0].plot(t, v[:, c], label=name)
    for c, name in enumerate(bottom_labels):
        axes[1].plot(t, np.degrees(v[:, 3 + c]), label=name)
    axes[0].set_ylabel(top_unit)
    axes[1].set_ylabel(bottom_unit)
    axes[0].set_title(title)
    _finish_panels(axes)
    fig.tight_layout()
    return fig


def _finish_panels(axes) -> None:
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", ncol=3)
    axes[-1].set_xlabel("time (s)")
