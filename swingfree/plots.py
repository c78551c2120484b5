"""Figures (the only module that imports matplotlib). Angles in degrees, SI otherwise.

Each function takes simulation results and a path, draws one figure and
writes it atomically (PNG).
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import kinematics as kin  # noqa: E402
from .report import write_atomic  # noqa: E402

_CHAIN = ("A", "C1", "B", "C1", "E", "F", "G", "H", "G", "P", "R")
_CENTRES = (("C2", "boom C2"), ("C3", "stick C3"), ("C4", "bucket C4"), ("R", "payload R"))


def _save(fig, path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, bbox_inches="tight")
    plt.close(fig)
    return write_atomic(path, buf.getvalue())


def stability_vs_height(results: dict, path, title: str = "") -> Path:
    """u_s^st and u_s^dyn against y_H during the motion (the paper's Fig. 5). ``results``: label -> result."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    first = True
    for label, r in results.items():
        m = r.ts <= r.t_motion
        if first:
            ax.plot(r.h_cmd[m, 1], r.us_static[m], "k--", lw=1.5, label="static $u_s^{st}$")
            first = False
        ax.plot(r.h_cmd[m, 1], r.us_dyn[m], lw=1.2, label=f"dynamic $u_s^{{dyn}}$ {label}")
    ax.axhline(1.15, color="tab:red", lw=0.8, ls=":", label="$u_s$ = 1.15")
    ax.set_xlabel("commanded $y_H$ [m]")
    ax.set_ylabel("stability coefficient $u_s$")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def deformation_and_stability(results: dict, path, title: str = "") -> Path:
    """dy_A(t) and u_s^dyn(t) (the paper's Figs. 6 and 7)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    for label, r in results.items():
        a1.plot(r.ts, r.dy[:, 0] * 1e3, lw=1.1, label=label)
        a2.plot(r.ts, r.us_dyn, lw=1.1, label=label)
    for r in results.values():
        a1.axvline(r.t_motion, color="0.6", lw=0.8, ls=":")
        a2.axvline(r.t_motion, color="0.6", lw=0.8, ls=":")
        break
    a1.axhline(0.0, color="k", lw=0.6)
    a2.axhline(1.0, color="tab:red", lw=0.8, ls=":")
    a1.set_ylabel(r"$\Delta y_A$ [mm]")
    a2.set_ylabel("$u_s^{dyn}$")
    a2.set_xlabel("t [s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    a1.set_title(title, fontsize=10)
    return _save(fig, path)


def frame_strip(model, result, path, n_frames: int = 7, title: str = "") -> Path:
    """Frames of the motion with the trajectories of the mass centres and the overall CG (the paper's Fig. 4)."""
    p = model.params
    pts = kin.points(p, result.q.T)
    masses = np.array([p.m1, p.m2, p.m3, p.m4, p.m5])
    cx = sum(m * pts[kin.BODY_CENTRES[b]][0] for m, b in zip(masses, kin.BODIES)) / masses.sum()
    cy = sum(m * pts[kin.BODY_CENTRES[b]][1] for m, b in zip(masses, kin.BODIES)) / masses.sum()
    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    ks = np.linspace(0, int(np.searchsorted(result.ts, result.t_motion)), n_frames).astype(int)
    for j, k in enumerate(ks):
        shade = str(0.75 - 0.65 * j / max(n_frames - 1, 1))
        ax.plot([pts[n][0][k] for n in _CHAIN], [pts[n][1][k] for n in _CHAIN], "-o", color=shade, ms=2.5, lw=1.4)
    for name, label in _CENTRES:
        ax.plot(pts[name][0], pts[name][1], lw=1.0, label=label)
    ax.plot(cx, cy, "k-", lw=1.6, label="system CG")
    ax.plot([p.xA, p.xB], [p.yA, p.yB], "kv", ms=8)
    ax.axhline(p.yA, color="0.4", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def overlay(results: dict, path, title: str = "") -> Path:
    """Comparison of motions: u_s^dyn, swing, dy_A and torques against time. ``results``: label -> result."""
    fig, axes = plt.subplots(2, 2, figsize=(10.5, 6.8), sharex=True)
    a_us, a_sw, a_dy, a_tau = axes.ravel()
    for label, r in results.items():
        line, = a_us.plot(r.ts, r.us_dyn, lw=1.1, label=label)
        a_sw.plot(r.ts, np.degrees(r.swing), lw=1.1, color=line.get_color())
        a_dy.plot(r.ts, r.dy[:, 0] * 1e3, lw=1.1, color=line.get_color())
        a_tau.plot(r.ts, r.tau[:, 0] / 1e3, lw=1.1, color=line.get_color())
    a_us.axhline(1.0, color="tab:red", lw=0.8, ls=":")
    a_us.set_ylabel("$u_s^{dyn}$")
    a_sw.set_ylabel("swing from vertical [deg]")
    a_dy.set_ylabel(r"$\Delta y_A$ [mm]")
    a_tau.set_ylabel(r"boom torque $\tau_2$ [kN m]")
    for a in (a_dy, a_tau):
        a.set_xlabel("t [s]")
    for a in axes.ravel():
        a.grid(alpha=0.3)
    a_us.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _joint_panels(results: dict, rows, path, title: str) -> Path:
    """One column per actuated joint, one row per (series of a result, y-label pattern) in ``rows``."""
    fig, axes = plt.subplots(len(rows), 3, figsize=(11, 2.75 * len(rows) + 0.5), sharex=True, squeeze=False)
    for label, r in results.items():
        for i, (series, _) in enumerate(rows):
            for j in range(3):
                axes[i, j].plot(r.ts, series(r)[:, j], lw=1.1, label=label)
    for i, (_, ylabel) in enumerate(rows):
        for j in range(3):
            axes[i, j].set_ylabel(ylabel.format(j + 2))
            axes[i, j].grid(alpha=0.3)
    for j in range(3):
        axes[-1, j].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def joints(results: dict, path, title: str = "") -> Path:
    """Actuated joint angles and rates against time. ``results``: label -> result."""
    return _joint_panels(results, [(lambda r: np.degrees(r.q[:, 1:4]), r"$\theta_{}$ [deg]"),
                                   (lambda r: np.degrees(r.qd[:, 1:4]), r"$\dot\theta_{}$ [deg/s]")], path, title)

def free_decay(ts, measured, fitted, path, title: str = "") -> Path:
    """Measured and fitted vertical acceleration of the mass centre (the paper's Fig. 11b)."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(ts, measured, ".", ms=2, color="0.5", label="measured (19)")
    ax.plot(ts, fitted, "-", lw=1.3, color="tab:red", label="fitted (20)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\ddot s$ [m/s$^2$]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def robustness(errors, curves: dict, path, title: str = "") -> Path:
    """Residual swing against the relative error of the sling length, one line per planner."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for name, values in curves.items():
        ax.plot(100 * np.asarray(errors), values, "o-", lw=1.2, ms=4, label=name)
    ax.set_xlabel("sling length error [%]")
    ax.set_ylabel("residual swing [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def torques(results: dict, path, title: str = "") -> Path:
    """Driving torques tau2..tau4 (17) against time. ``results``: label -> result."""
    return _joint_panels(results, [(lambda r: r.tau / 1e3, r"$\tau_{}$ [kN m]")], path, title)


def _draw_scene(ax, scene) -> None:
    """Ground (filled below its profile) and obstacles."""
    if scene is None:
        return
    prof = scene.profile
    bottom = float(prof[:, 1].min()) - 2.0
    ax.fill(np.r_[prof[:, 0], prof[-1, 0], prof[0, 0]], np.r_[prof[:, 1], bottom, bottom], color="#d8c9a8",
            zorder=0)
    ax.plot(prof[:, 0], prof[:, 1], color="#7a6a48", lw=1.0, zorder=1)
    for poly in scene.obstacles:
        ax.fill(poly.vertices[:, 0], poly.vertices[:, 1], color="#b0b0b0", ec="0.3", lw=0.8, zorder=1)


_CYLINDER_STYLES = {"boom": ("tab:red", 4), "stick": ("tab:orange", 3.5), "bucket": ("tab:purple", 3),
                    "rocker": ("0.3", 1.5), "link": ("0.3", 1.5)}


def animate(runs: dict, path, scene=None, payload_radius: float = 0.0, fps: float = 10.0, title: str = "",
            hydraulics=None) -> Path:
    """A GIF of each run side by side: the machine on its tyres, boom, stick, bucket, sling and payload over
    the terrain and obstacles, and a trace of u_s^dyn below.

    ``runs`` maps a label to (params, result): the machine's ``ExcavatorParams`` and its ``SimulationResult``.
    With ``hydraulics`` (a ``Hydraulics``) every frame draws the cylinders and the bucket's rocker and link.
    """
    from matplotlib.animation import FuncAnimation

    labels = list(runs)
    fig, axes = plt.subplots(2, len(labels), figsize=(4.6 * len(labels), 5.4), squeeze=False,
                             gridspec_kw={"height_ratios": [3.2, 1.0]})
    t_end = min(r.ts[-1] for _, r in runs.values())
    frames = np.arange(0.0, t_end, 1.0 / fps)
    artists = []
    for j, label in enumerate(labels):
        params, r = runs[label]
        pts = kin.points(params, r.q.T)
        top, low = axes[0, j], axes[1, j]
        _draw_scene(top, scene)
        xs = np.concatenate([pts[n][0] for n in ("A", "B", "F", "G", "H", "R")])
        ys = np.concatenate([pts[n][1] for n in ("A", "B", "F", "G", "H", "R")])
        top.set_xlim(xs.min() - 1.0, xs.max() + 1.0)
        top.set_ylim(min(ys.min(), -1.04) - 1.0, ys.max() + 1.0)
        top.set_aspect("equal")
        top.set_title(label, fontsize=10)
        top.grid(alpha=0.25)
        base, = top.fill([0, 0, 0, 0], [0, 0, 0, 0], color="#e0a030", ec="0.2", zorder=2)
        arm, = top.plot([], [], "-", color="#c07010", lw=3.0, solid_capstyle="round", zorder=3)
        sling, = top.plot([], [], "-", color="0.2", lw=1.0, zorder=3)
        tyres, = top.plot([], [], "o", color="0.1", ms=7, zorder=3)
        load = plt.Circle((0, 0), max(payload_radius, 0.15), color="#3060c0", zorder=4)
        top.add_patch(load)
        low.plot(r.ts, r.us_dyn, color="C0", lw=1.0)
        low.axhline(1.0, color="C3", lw=0.8, ls="--")
        low.set_xlim(0, t_end)
        low.set_xlabel("t [s]")
        low.set_ylabel("$u_s^{dyn}$")
        low.grid(alpha=0.3)
        marker, = low.plot([], [], "o", color="C3", ms=5)
        cylinders = {n: top.plot([], [], "-", color=c, lw=w, solid_capstyle="butt", zorder=3.5)[0]
                     for n, (c, w) in _CYLINDER_STYLES.items()} if hydraulics is not None else {}
        artists.append((params, r, pts, base, arm, sling, tyres, load, marker, cylinders))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()

    def draw(t):
        out = []
        for params, r, pts, base, arm, sling, tyres, load, marker, cylinders in artists:
            k = min(int(np.searchsorted(r.ts, t)), r.ts.size - 1)
            if cylinders:
                for name, (a, b) in hydraulics.segments(params, r.q[k]).items():
                    cylinders[name].set_data([a[0], b[0]], [a[1], b[1]])
                out += list(cylinders.values())
            at = {n: (pts[n][0][k], pts[n][1][k]) for n in pts}
            a, b = np.array(at["A"]), np.array(at["B"])
            u = (b - a) / np.linalg.norm(b - a)
            up = 1.7 * np.array([-u[1], u[0]])  # the base: a box on its tyres, 1.7 m high
            base.set_xy([a, b, b + up, a + 0.35 * (b - a) + up, a + 0.8 * up])
            chain = ("E", "F", "G", "H", "P", "G")
            arm.set_data([at[n][0] for n in chain], [at[n][1] for n in chain])
            sling.set_data([at["P"][0], at["R"][0]], [at["P"][1], at["R"][1]])
            tyres.set_data([at["A"][0], at["B"][0]], [at["A"][1], at["B"][1]])
            load.center = at["R"]
            marker.set_data([r.ts[k]], [r.us_dyn[k]])
            out += [base, arm, sling, tyres, load, marker]
        return out

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    return _save_gif(anim, fig, path, fps)


def load_chart(radii, heights, ratings: dict, path, title: str = "") -> Path:
    """Rated loads side by side, one panel per rating: height against radius, kg in each cell.

    ``ratings``: label -> array (len(heights), len(radii)) [kg], NaN where a cell has none.
    """
    radii, heights = np.asarray(radii, float), np.asarray(heights, float)
    values = [np.asarray(v, float) for v in ratings.values()]
    finite = np.concatenate([v[np.isfinite(v)] for v in values] + [np.zeros(1)])
    vmax = max(float(finite.max()), 1.0)
    fig, axes = plt.subplots(1, len(values), figsize=(4.2 * len(values) + 1.0, 4.2), sharey=True, squeeze=False)
    for ax, (label, grid) in zip(axes[0], zip(ratings, values)):
        im = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap="viridis", vmin=0.0, vmax=vmax, aspect="auto")
        for i in range(heights.size):
            for j in range(radii.size):
                value = grid[i, j]
                text = f"{value:.0f}" if np.isfinite(value) else "—"
                ax.text(j, i, text, ha="center", va="center", fontsize=8,
                        color="0.4" if not np.isfinite(value) else ("k" if value > 0.6 * vmax else "w"))
        ax.set_xticks(range(radii.size), [f"{r:g}" for r in radii])
        ax.set_yticks(range(heights.size), [f"{h:g}" for h in heights])
        ax.set_xlabel("radius of the lift point P [m]")
        ax.set_title(label, fontsize=10)
    axes[0, 0].set_ylabel("height of P above the ground [m]")
    fig.colorbar(im, ax=axes[0].tolist(), label="rated load [kg]", shrink=0.9)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def montecarlo(rows: list[dict], path, u_min: float, title: str = "") -> Path:
    """Box plots per planner of min u_s^dyn and of the residual swing over the drawn machines."""
    names = list(dict.fromkeys(r["planner"] for r in rows))
    us = [[r["min_us_dyn"] for r in rows if r["planner"] == n] for n in names]
    swing = [[r["residual_swing_deg"] for r in rows if r["planner"] == n and np.isfinite(r["residual_swing_deg"])]
             for n in names]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    a.boxplot(us, showfliers=True)
    a.axhline(u_min, color="C3", ls="--", lw=1.0, label=f"u_min = {u_min:g}")
    a.set_ylabel("min $u_s^{dyn}$")
    a.legend(fontsize=8)
    b.boxplot(swing, showfliers=True)
    b.set_yscale("symlog", linthresh=0.01)
    b.set_ylabel("residual swing [deg]")
    for ax in (a, b):
        ax.set_xticks(range(1, len(names) + 1), names, rotation=35, ha="right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def closed_loop(runs: dict, estimates: dict, truth: dict, t_f: float, path, title: str = "") -> Path:
    """Swing, u_s^dyn and dy_A against time of every run on the true machine (``runs``: label -> result), and the
    closed loop's estimates of the sling length and payload mass (``estimates``: t, sling_length, mass; optionally
    the limiter's level per update, 2 = stop, drawn as a red line) with the true values (``truth``) dashed."""
    fig, axes = plt.subplots(2, 2, figsize=(10.5, 6.8), sharex=True)
    a_sw, a_us, a_dy, a_est = axes.ravel()
    for label, r in runs.items():
        line, = a_sw.plot(r.ts, np.degrees(r.swing), lw=1.1, label=label)
        a_us.plot(r.ts, r.us_dyn, lw=1.1, color=line.get_color())
        a_dy.plot(r.ts, r.dy[:, 0] * 1e3, lw=1.1, color=line.get_color())
    levels = np.asarray(estimates.get("limiter", []))
    stops = np.flatnonzero(levels == 2)
    for a in (a_sw, a_us, a_dy):
        a.axvline(t_f, color="0.6", lw=0.8, ls=":")
        if stops.size:  # the stability limiter stopped the lift here
            a.axvline(estimates["t"][stops[0]], color="tab:red", lw=1.0, ls="--")
    if stops.size:
        a_us.text(estimates["t"][stops[0]], a_us.get_ylim()[1], " limiter: stop", color="tab:red", fontsize=8,
                  va="top")
    a_dy.axhline(0.0, color="k", lw=0.6)
    a_sw.set_ylabel("swing from vertical [deg]")
    a_us.set_ylabel("$u_s^{dyn}$")
    a_dy.set_ylabel(r"$\Delta y_A$ [mm]")
    t = estimates["t"]
    a_est.plot(t, estimates["sling_length"], color="tab:blue", lw=1.2, label="sling length")
    a_est.axhline(truth["sling_length"], color="tab:blue", lw=0.8, ls="--")
    a_est.set_ylabel("estimated sling length [m]", color="tab:blue")
    a_m = a_est.twinx()
    a_m.plot(t, estimates["mass"], color="tab:red", lw=1.2, label="payload mass")
    a_m.axhline(truth["mass"], color="tab:red", lw=0.8, ls="--")
    a_m.set_ylabel("estimated payload mass [kg]", color="tab:red")
    for a in (a_dy, a_est):
        a.set_xlabel("t [s]")
    for a in axes.ravel():
        a.grid(alpha=0.3)
    a_sw.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def linkage(model, hydraulics, qs: dict, path, title: str = "") -> Path:
    """The arm in a few poses with its cylinders and the bucket's rocker and link. ``qs``: label -> q (6,)."""
    fig, axes = plt.subplots(1, len(qs), figsize=(4.2 * len(qs), 4.6), squeeze=False)
    styles = {"boom": ("tab:red", 6), "stick": ("tab:orange", 5), "bucket": ("tab:purple", 4),
              "rocker": ("0.3", 2), "link": ("0.3", 2)}
    for ax, (label, q) in zip(axes[0], qs.items()):
        for outline in hydraulics.segments(model.params, q, outlines=True).values():
            xy = np.array(outline)
            ax.plot(xy[:, 0], xy[:, 1], "-", color="0.55", lw=2.5, solid_capstyle="round")
        for name, (a, b) in hydraulics.segments(model.params, q).items():
            colour, width = styles[name]
            ax.plot([a[0], b[0]], [a[1], b[1]], "-", color=colour, lw=width, solid_capstyle="butt",
                    label=name if label == next(iter(qs)) else None)
            ax.plot([a[0], b[0]], [a[1], b[1]], "o", color="k", ms=3)
        lengths = hydraulics.lengths(np.asarray(q)[1:4])
        ax.set_title(f"{label}\nL = " + " / ".join(f"{v:.2f}" for v in lengths) + " m")
        ax.axhline(model.params.yB, color="0.7", lw=1)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
    axes[0][0].set_ylabel("y [m]")
    axes[0][0].legend(loc="lower left", fontsize=8)
    if title:
        fig.suptitle(title, y=1.06)
    return _save(fig, path)


def animate_slewing(ts, points, us_dyn, critical, path, names, edges, fps: float = 10.0, title: str = "") -> Path:
    """A GIF of a slewing run in 3-D (issue 20): tyres and their support polygon with the critical edge in red,
    the upper structure, boom, stick, bucket, sling and payload; u_s^dyn below.

    ``points`` (N, n_points, 3) world positions [m] (x forward, y up, z right) of ``names`` (``slewing.kinematics
    .POINTS``: C1, S, E, F, G, H, P, R, then the four tyres in polygon order); ``critical`` (N,) the critical
    edge's index into ``edges`` (edge i joins tyre i and tyre i + 1); ``us_dyn`` (N,).
    """
    from matplotlib.animation import FuncAnimation

    ts, pts = np.asarray(ts, float), np.asarray(points, float)
    at = {n: i for i, n in enumerate(names)}
    tyres = [at[n] for n in names[8:]]
    fig = plt.figure(figsize=(6.4, 6.4))
    ax = fig.add_subplot(4, 1, (1, 3), projection="3d")
    low = fig.add_subplot(4, 1, 4)

    def view(p):  # world (x forward, y up, z right) -> plot (x, left, up): right-handed
        return p[..., 0], -p[..., 2], p[..., 1]

    x, y, z = view(pts)
    span = max(np.ptp(x), np.ptp(y), np.ptp(z)) / 2 + 0.5
    mid = [(v.max() + v.min()) / 2 for v in (x, y, z)]
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("left [m]")
    ax.set_zlabel("y [m]")
    ax.set_title(title, fontsize=9)
    polygon, = ax.plot([], [], [], "-", color="0.3", lw=1.5)
    edge, = ax.plot([], [], [], "-", color="C3", lw=3.5)
    wheels, = ax.plot([], [], [], "o", color="0.1", ms=6)
    upper, = ax.plot([], [], [], "-", color="#e0a030", lw=5.0)
    arm, = ax.plot([], [], [], "-", color="#c07010", lw=3.0)
    sling, = ax.plot([], [], [], "-", color="0.2", lw=1.0)
    load, = ax.plot([], [], [], "o", color="#3060c0", ms=9)
    low.plot(ts, us_dyn, color="C0", lw=1.0)
    low.axhline(1.0, color="C3", lw=0.8, ls="--")
    low.set_xlim(ts[0], ts[-1])
    low.set_xlabel("t [s]")
    low.set_ylabel("$u_s^{dyn}$")
    low.grid(alpha=0.3)
    marker, = low.plot([], [], "o", color="C3", ms=5)
    label = low.text(0.01, 0.9, "", transform=low.transAxes, fontsize=8, va="top")
    fig.tight_layout()

    def line(artist, idx, k):
        px, py, pz = view(pts[k, idx])
        artist.set_data(px, py)
        artist.set_3d_properties(pz)

    def draw(t):
        k = min(int(np.searchsorted(ts, t)), ts.size - 1)
        line(polygon, tyres + tyres[:1], k)
        c = int(critical[k])
        line(edge, [tyres[c], tyres[(c + 1) % len(tyres)]], k)
        line(wheels, tyres, k)
        line(upper, [at["C1"], at["S"], at["E"]], k)
        line(arm, [at[n] for n in ("E", "F", "G", "H", "P", "G")], k)
        line(sling, [at["P"], at["R"]], k)
        line(load, [at["R"]], k)
        marker.set_data([ts[k]], [us_dyn[k]])
        label.set_text(f"t = {ts[k]:.1f} s, critical edge {edges[c]}")
        return [polygon, edge, wheels, upper, arm, sling, load, marker, label]

    anim = FuncAnimation(fig, draw, frames=np.arange(ts[0], ts[-1], 1.0 / fps), blit=False)
    return _save_gif(anim, fig, path, fps)


def _save_gif(anim, fig, path, fps: int) -> Path:
    """Write an animation as a GIF atomically (a temporary file beside it, then renamed)."""
    from matplotlib.animation import PillowWriter

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        anim.save(tmp, writer=PillowWriter(fps=fps), dpi=72)
        plt.close(fig)
        return Path(write_atomic(path, tmp.read_bytes()))
    finally:
        tmp.unlink(missing_ok=True)
