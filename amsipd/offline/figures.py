"""Figures of a simulated run (matplotlib, Agg), after the paper's Figs. 4-5, 6-10, 11 and 15."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core import kernels as K  # noqa: E402
from ..core.kinematics import frames  # noqa: E402
from ..core.scan import planar_grid  # noqa: E402
from ..core.world import World  # noqa: E402

DPI = 90


def _draw_object_2d(ax, world: World) -> None:
    """The polygon and its potential bands (contours of the exact distance at k dh)."""
    sc = world.scene
    poly = sc.polygon_m
    lo, hi = poly.min(0) - 0.5, poly.max(0) + 0.5
    h = 0.01
    nx, ny = int((hi[0] - lo[0]) / h), int((hi[1] - lo[1]) / h)
    d = K.polygon_field(poly, float(lo[0]), float(lo[1]), h, nx, ny).T
    xs, ys = lo[0] + h * np.arange(nx), lo[1] + h * np.arange(ny)
    levels = sc.dh_m * np.arange(1, len(sc.v) + 1)
    ax.contourf(xs, ys, d, levels=[-1e9, 0], colors=["0.75"])
    ax.contour(xs, ys, d, levels=levels, colors="tab:orange", linewidths=0.6, linestyles="--")


def _save(fig, out: Path, name: str) -> Path:
    fig.tight_layout()
    f = Path(out) / name
    fig.savefig(f, dpi=DPI)
    plt.close(fig)
    return f


def _draw_arm_2d(ax, world: World, q, **kw) -> None:
    o = frames(world.arm, q)
    ax.plot(o[:, 0], o[:, 1], "-o", ms=2.5, **kw)


def fig_amsip_map(world: World, out: Path, grid: int = 181) -> Path:
    """Figs. 4-5: AMSI E and AMSIP S over (q1, q2) with the hand fixed at C (best branch per
    point), peaks marked, S < 0 in grey; and the two optimal shapes over the object."""
    path = world.scene.path
    C = path.vertices_m[min(2, len(path.vertices_m) - 1)]
    q, ok, idx = planar_grid(world, C, grid)
    E = np.where(ok, idx.E, np.nan).max(axis=0)
    S = np.where(ok, idx.S, -np.inf)
    S = S.max(axis=0)
    ax_deg = np.degrees(np.linspace(-np.pi, np.pi, grid))
    kE = np.unravel_index(np.nanargmax(np.where(ok, idx.E, -np.inf)), idx.E.shape)
    kS = np.unravel_index(np.argmax(np.where(ok, idx.S, -np.inf)), idx.S.shape)
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.6))
    im = axs[0].pcolormesh(ax_deg, ax_deg, E.T, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=axs[0])
    axs[0].plot(*np.degrees(q[kE][:2]), "r*", ms=14, label=f"AMSI peak E={idx.E[kE]:.2f}")
    axs[0].set_title("(a) AMSI E, hand at C")
    Sshow = np.where(np.isfinite(S) & (S >= 0), S, np.nan)
    axs[1].pcolormesh(ax_deg, ax_deg, np.where(np.isfinite(S) & (S < 0), 0.0, np.nan).T,
                      shading="auto", cmap="Greys", vmin=-1, vmax=1)
    im = axs[1].pcolormesh(ax_deg, ax_deg, Sshow.T, shading="auto", cmap="viridis")
    fig.colorbar(im, ax=axs[1])
    axs[1].plot(*np.degrees(q[kS][:2]), "r*", ms=14, label=f"AMSIP peak S={idx.S[kS]:.2f}")
    axs[1].set_title(f"(b) AMSIP S (grey: S < 0, {np.mean(S < 0) * 100:.0f} %; white: unreachable)")
    for a in axs[:2]:
        a.set_xlabel("q1 (deg)")
        a.set_ylabel("q2 (deg)")
        a.legend(loc="lower left", fontsize=8)
    _draw_object_2d(axs[2], world)
    _draw_arm_2d(axs[2], world, q[kE], color="tab:red", label=f"AMSI-optimal (S={idx.S[kE]:.0f})")
    _draw_arm_2d(axs[2], world, q[kS], color="tab:blue", label=f"AMSIP-optimal (S={idx.S[kS]:.2f})")
    axs[2].plot(*C, "k+", ms=12)
    axs[2].set_aspect("equal")
    axs[2].set_xlim(-1.5, 3.0)
    axs[2].set_ylim(-1.5, 3.0)
    axs[2].legend(loc="lower right", fontsize=8)
    axs[2].set_title("(c) optimal shapes with the hand at C")
    return _save(fig, out, "fig_amsip_map.png")


def fig_tracking(world: World, tr, out: Path) -> Path:
    """Fig. 11 / Fig. 15: (a) the imaginary arm, "1-step GA value" against "maximum value";
    (b) E and S of the actual arm; for an axis or a pose task (c) the TCP's position error (mm)
    and orientation error (deg)."""
    oriented = getattr(tr, "orientation_error_deg", None) is not None
    fig, axs = plt.subplots(3 if oriented else 2, 1, figsize=(9, 9 if oriented else 6.5), sharex=True)
    axs[0].plot(tr.t, tr.S_ga, lw=1, label="1-step GA value (S of the imaginary arm at t*)")
    has = np.isfinite(tr.S_max)
    if has.any():
        axs[0].plot(tr.t[has], tr.S_max[has], "o", ms=3.5, mfc="none", label="maximum value (global exploration)")
    axs[0].set_ylabel("S")
    axs[0].legend(fontsize=8)
    axs[0].set_title(f"(a) imaginary arm, {world.scene.name}")
    Sa = np.clip(tr.S, -5, None)
    axs[1].plot(tr.t, tr.E, lw=1, label="E (AMSI) of the actual arm")
    axs[1].plot(tr.t, Sa, lw=1, label="S (AMSIP) of the actual arm (clipped at -5)")
    axs[1].axhline(0, color="k", lw=0.5)
    axs[1].legend(fontsize=8)
    axs[1].set_title("(b) actual arm")
    if oriented:
        axs[2].plot(tr.t, 1e3 * np.linalg.norm(tr.x - tr.xd, axis=1), lw=1, color="C0",
                    label="position error (mm)")
        axs[2].set_ylabel("mm")
        rot = axs[2].twinx()
        rot.plot(tr.t, tr.orientation_error_deg, lw=1, color="C3", label="orientation error (deg)")
        rot.set_ylabel("deg")
        axs[2].legend(handles=axs[2].get_lines() + rot.get_lines(), fontsize=8)
        axs[2].set_title(f"(c) TCP, task {world.arm.task_kind}")
    axs[-1].set_xlabel("t (s)")
    return _save(fig, out, "fig_tracking.png")


def fig_shapes(world: World, tr, out: Path, count: int = 11) -> Path:
    """Figs. 6-10: the actual arm's shapes along the path over the object and its bands (planar),
    or in two views over the box (PA10)."""
    picks = np.linspace(0, len(tr.t) - 1, count).astype(int)
    cmap = plt.get_cmap("viridis")
    if world.arm.m == 2:
        fig, ax = plt.subplots(figsize=(8, 7))
        _draw_object_2d(ax, world)
        ax.plot(*world.scene.path.vertices_m.T, "k:", lw=1)
        for i, f in enumerate(picks):
            _draw_arm_2d(ax, world, tr.q[f], color=cmap(i / max(1, count - 1)), lw=1.2,
                         label=f"t={tr.t[f]:.0f} s" if i % 2 == 0 else None)
        ax.set_aspect("equal")
        pts = np.concatenate([frames(world.arm, tr.q[f]) for f in picks])
        lo = np.minimum(pts.min(axis=0), world.scene.polygon_m.min(axis=0)) - 0.2
        hi = np.maximum(pts.max(axis=0), world.scene.polygon_m.max(axis=0)) + 0.2
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.legend(fontsize=7, loc="lower right")
        ax.set_title("actual arm along A..F (grey: object, dashed: bands)")
        axes = [ax]
    else:
        fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
        bmin, bmax = world.scene.boxes_m[0]
        for ax, (i, j, name) in zip(axes, [(0, 2, "x-z (side)"), (1, 2, "y-z (front)")]):
            for b in world.scene.boxes_m:
                ax.add_patch(plt.Rectangle((b[0][i], b[0][j]), b[1][i] - b[0][i], b[1][j] - b[0][j],
                                           color="0.75"))
                g = world.scene.dh_m
                ax.add_patch(plt.Rectangle((b[0][i] - g, b[0][j] - g), b[1][i] - b[0][i] + 2 * g,
                                           b[1][j] - b[0][j] + 2 * g, fill=False, ls="--",
                                           color="tab:orange", lw=0.7))
            for k, f in enumerate(picks):
                o = frames(world.arm, tr.q[f])
                ax.plot(o[:, i], o[:, j], "-o", ms=2.5, color=cmap(k / max(1, count - 1)),
                        label=f"t={tr.t[f]:.0f} s" if k % 2 == 0 else None)
            ax.set_aspect("equal")
            ax.set_xlabel("xyz"[i] + " (m)")
            ax.set_ylabel("xyz"[j] + " (m)")
            ax.set_title(name)
        axes[0].legend(fontsize=7)
        fig.suptitle("PA10 along eq. 26 over the box (dashed: first band)")
    return _save(fig, out, "fig_shapes.png")


def all_figures(world: World, tr, out: Path) -> list[Path]:
    out = Path(out)
    files = [fig_tracking(world, tr, out), fig_shapes(world, tr, out)]
    if world.arm.kind == "planar" and world.arm.task_kind == "position":
        # the map is over (q1, q2) with the hand's position fixed: a pose task leaves q1 only
        files.append(fig_amsip_map(world, out))
    return files


def fig_camera(views, out: Path, count: int = 6) -> Path | None:
    """What the camera saw: ``count`` of a run's kept frames (path time, grey image, the
    extracted surface in pixels), the surface drawn on each."""
    if not views:
        return None
    picks = np.unique(np.linspace(0, len(views) - 1, min(count, len(views))).astype(int))
    cols = 3
    rows = int(np.ceil(len(picks) / cols))
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axs.flat:
        ax.axis("off")
    for ax, i in zip(axs.flat, picks):
        t, image, polylines_px = views[i]
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        for pl in polylines_px:
            ax.plot(pl[:, 0], pl[:, 1], "-", color="tab:red", lw=1.2)
        ax.set_title(f"t = {t:.1f} s: {len(polylines_px)} surface piece(s)", fontsize=9)
    fig.suptitle("what the camera saw (red: the extracted surface)")
    return _save(fig, out, "fig_camera.png")


def fig_map(world: World, maps, out: Path, count: int = 4) -> Path | None:
    """The object map over time: cells seen (light), object cells (dark) and the potential
    bands the index reads from it, with the true outline (and obstacles) and the path."""
    if not maps:
        return None
    picks = np.unique(np.linspace(0, len(maps) - 1, min(count, len(maps))).astype(int))
    sc = world.scene
    fig, axs = plt.subplots(1, len(picks), figsize=(4.3 * len(picks), 4.2), squeeze=False)
    nk = len(sc.v)
    for ax, i in zip(axs[0], picks):
        t, grid, known, origin, h = maps[i]
        ext = (origin[0], origin[0] + h * grid.shape[0], origin[1], origin[1] + h * grid.shape[1])
        img = np.full(grid.shape, 1.0)
        if known is not None:
            img[known] = 0.85
        for k in range(1, nk + 1):
            img[grid == k] = 0.85 - 0.12 * (nk + 1 - k)
        img[grid == 0] = 0.1
        ax.imshow(img.T, origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1)
        poly = np.vstack([sc.polygon_m, sc.polygon_m[:1]])
        ax.plot(poly[:, 0], poly[:, 1], "-", color="tab:blue", lw=0.8)
        for ob in sc.obstacles_at(t):
            ob = np.vstack([ob, ob[:1]])
            ax.plot(ob[:, 0], ob[:, 1], "-", color="tab:red", lw=1.0)
        ax.plot(*sc.path.vertices_m.T, "k:", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t:.1f} s", fontsize=9)
    fig.suptitle("the object map (dark: object, grey: its bands, light: seen; blue: true outline, "
                 "red: true obstacles)", fontsize=9)
    return _save(fig, out, "fig_map.png")


def fig_obstacle(world: World, tr, out: Path) -> Path | None:
    """The sudden obstacle: (a) S of the actual arm against the true geometry (the obstacle
    included) and the imaginary arm's S as the optimizer saw it, the appearance marked; (b) the
    actual and the imaginary arm's clearance to the obstacle; (c) the actual arm's shapes
    from 1 s before to 4 s after the appearance, over the object and the obstacle."""
    from .truth import obstacle_clearance_m

    sc = world.scene
    if not sc.obstacles or world.arm.m != 2:
        return None
    t0 = sc.obstacles[0][1]
    fig = plt.figure(figsize=(14, 6.5))
    a1 = fig.add_subplot(2, 2, 1)
    a2 = fig.add_subplot(2, 2, 3, sharex=a1)
    a3 = fig.add_subplot(1, 2, 2)
    a1.plot(tr.t, np.clip(tr.S, -5, None), lw=1, label="S of the actual arm (true geometry)")
    a1.plot(tr.t, tr.S_ga, lw=1, label="S of the imaginary arm (on the map)")
    a1.axhline(0, color="k", lw=0.5)
    for k, (_, ta, _) in enumerate(sc.obstacles):
        for ax in (a1, a2):
            ax.axvline(ta, color="tab:red", lw=1, ls="--", label="obstacle appears" if ax is a1 and k == 0 else None)
    a1.set_ylabel("S")
    a1.legend(fontsize=8)
    a1.set_title("(a) the index, true geometry")
    d_a = obstacle_clearance_m(world, 0, tr.t, tr.q)
    d_d = obstacle_clearance_m(world, 0, np.maximum(tr.t + sc.preview_s, t0), tr.q_best)
    a2.plot(tr.t, d_a, lw=1, label="actual arm")
    a2.plot(tr.t, d_d, lw=1, label="imaginary arm (the GA's best at t*; the obstacle where it will be)")
    a2.axhline(0, color="k", lw=0.5)
    a2.set_xlim(max(float(tr.t[0]), t0 - 5.0), float(tr.t[-1]))
    a2.set_ylim(-0.05, max(0.3, float(np.nanmax(d_d[tr.t >= t0 - 5.0], initial=0.0))))
    a2.set_ylabel("clearance to the obstacle (m)")
    a2.set_xlabel("t (s)")
    a2.legend(fontsize=8)
    a2.set_title("(b) clearance to the obstacle")
    _draw_object_2d(a3, world)
    a3.plot(*sc.path.vertices_m.T, "k:", lw=1)
    for ob in sc.obstacles_at(t0 + 4.0):
        a3.fill(ob[:, 0], ob[:, 1], color="tab:red", alpha=0.6)
    cmap = plt.get_cmap("viridis")
    offsets = (-1.0, 0.0, 0.5, 1.0, 2.0, 4.0)
    for i, dt in enumerate(offsets):
        f = int(np.argmin(np.abs(tr.t - (t0 + dt))))
        _draw_arm_2d(a3, world, tr.q[f], color=cmap(i / (len(offsets) - 1)), lw=1.2,
                     label=f"t = {tr.t[f]:.1f} s ({dt:+.1f} s)")
    a3.set_aspect("equal")
    a3.legend(fontsize=7, loc="lower left")
    a3.set_title("(c) the actual arm around the appearance (red: the obstacle)")
    return _save(fig, out, "fig_obstacle.png")
