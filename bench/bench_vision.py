"""The camera pipeline's cost and accuracy per 640 x 480 frame, on one core (issue 10, item 7).

    python bench/bench_vision.py [--frames 300] [--json] [--plot FILE.png] [--report FILE.json]

Timing: a camera 0.6 m wide with a slight tilt follows the paper's hand path (look-ahead 0.1 m,
a slow turn), noise, blur and uneven light on; an obstacle appears in view halfway. The frames
are rendered first (not timed); then each is extracted (``extract_surface``) and taken into the
object map (``ObjectMap.update``, 5 mm cells over 3.6 x 3.0 m), each timed alone. Targets:
extraction <= 3 ms median, the map update <= 5 ms p99.

Accuracy: synthetic images with known ground truth (the renderer's exact boundary), six views
and several seeds per condition: mean and max distance (px) from the extracted surface to the
true one and the coverage of the visible true boundary within 1 px; a plain Otsu threshold with
its contour pixels as the baseline. Targets: mean <= 0.5 px, max <= 2 px, coverage >= 98 %.

Prints a table and one JSON line (``--json``: the JSON only). The machine's load
(``os.getloadavg``) is reported next to the timings: on a shared machine they are indicative.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"  # one core, before numpy loads

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import reportlib  # noqa: E402

from amsipd.core.world import load_world  # noqa: E402
from amsipd.perception.accuracy import surface_accuracy  # noqa: E402
from amsipd.perception.calibration import pose_matrix  # noqa: E402
from amsipd.perception.extract import ExtractConfig, extract_surface, warm_up  # noqa: E402
from amsipd.perception.objectmap import MapConfig, ObjectMap  # noqa: E402
from amsipd.perception.render import RenderOptions, pinhole_calibration, render_view, true_boundary_px  # noqa: E402

cv2.setNumThreads(1)

VIEWS = [(0.85, 1.25, 0.3), (1.2, 0.8, -0.2), (1.6, 1.3, 0.5), (0.9, 0.7, 0.1), (1.45, 1.45, -0.4), (0.4, 1.35, 0.8)]
OBSTACLE = np.array([[1.15, 0.52], [1.34, 0.47], [1.29, 0.62]])
HARD = dict(noise_sigma=4.0, blur_sigma_px=1.2, light_gradient=0.6, vignette=0.3)
TILT = (6.0, 4.0)
CONDITIONS = {
    "clean": ((0.0, 0.0), {}),
    "noise (sigma 4)": ((0.0, 0.0), dict(noise_sigma=4.0)),
    "blur (sigma 1.2 px)": ((0.0, 0.0), dict(blur_sigma_px=1.2)),
    "uneven light (x2.6)": ((0.0, 0.0), dict(light_gradient=0.6, vignette=0.3)),
    "perspective (6, 4 deg)": (TILT, {}),
    "all together": (TILT, HARD),
}


def pct(a, q):
    return float(np.percentile(np.asarray(a) * 1e3, q))


def sequence(poly, frames: int):
    """(image, pose, calib) along the hand path, the obstacle from the middle on."""
    world = load_world("paper-planar4")
    path = world.scene.path
    calib = pinhole_calibration(0.6, (640, 480), tilt_deg=TILT)
    out = []
    for k in range(frames):
        s = path.length_m * k / max(frames - 1, 1)
        x, y = path.at_arclength(min(s + 0.1, path.length_m))
        P = pose_matrix(x, y - 0.12, 0.25 * np.sin(2.0 * s))
        polys = [poly, OBSTACLE] if k >= frames // 2 else [poly]
        out.append((render_view(calib, P, polys, options=RenderOptions(seed=k, **HARD)), P, calib))
    return out


def time_pipeline(frames, poly):
    warm_up()
    m = ObjectMap(MapConfig(origin_m=(-0.8, 0.2), size_m=(3.6, 3.0), cell_m=0.005, dh_m=0.1, nk=3))
    cfg = ExtractConfig(uniform_level=130)
    t_ext, t_map, t_snap, bad = [], [], [], 0
    for img, P, calib in frames:
        t0 = time.perf_counter()
        res = extract_surface(img, calib, P, cfg)
        t1 = time.perf_counter()
        if not res.ok:
            bad += 1
            continue
        fp = calib.footprint_m(P)
        t2 = time.perf_counter()
        m.update(res.outlines_m, fp)
        t3 = time.perf_counter()
        m.snapshot(sdf=False)
        t4 = time.perf_counter()
        t_ext.append(t1 - t0)
        t_map.append(t3 - t2)
        t_snap.append(t4 - t3)
    return t_ext, t_map, t_snap, bad, m


def plain_threshold(img, w, h):
    """The baseline: Otsu on the image, its contour pixels (border pixels left out)."""
    _, mask = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in cs:
        p = c.reshape(-1, 2).astype(float)
        p = p[(p[:, 0] > 0) & (p[:, 1] > 0) & (p[:, 0] < w - 1) & (p[:, 1] < h - 1)]
        if len(p) > 20:
            out.append(p)
    return out


def accuracy(poly, seeds: int):
    rows = {}
    example = None
    for name, (tilt, kw) in CONDITIONS.items():
        calib = pinhole_calibration(0.6, (640, 480), tilt_deg=tilt)
        means, maxs, covs, base = [], [], [], []
        for k in range(seeds * len(VIEWS)):
            P = pose_matrix(*VIEWS[k % len(VIEWS)])
            polys = [poly, OBSTACLE]
            img = render_view(calib, P, polys, options=RenderOptions(seed=k, **kw))
            res = extract_surface(img, calib, P)
            truth = true_boundary_px(calib, P, polys)
            a = surface_accuracy(res.polylines_px, res.closed, truth, calib.image_size)
            means.append(a.mean_px), maxs.append(a.max_px), covs.append(a.coverage)
            pl = plain_threshold(img, *calib.image_size)
            base.append(surface_accuracy(pl, [False] * len(pl), truth, calib.image_size).mean_px)
            if name == "all together" and k == 0:
                example = (img, res, truth)
        rows[name] = {"images": len(means), "mean_px": float(np.mean(means)), "worst_mean_px": float(np.max(means)),
                      "max_px": float(np.max(maxs)), "coverage_min": float(np.min(covs)),
                      "plain_threshold_mean_px": float(np.mean(base))}
    return rows, example


def plot(path, example, m, t_ext, t_map, poly):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img, res, truth = example
    fig, ax = plt.subplots(2, 2, figsize=(12, 9))
    ax[0, 0].imshow(img, cmap="gray", vmin=0, vmax=255)
    for p in res.polylines_px:
        ax[0, 0].plot(p[:, 0], p[:, 1], "r-", lw=0.8)
    ax[0, 0].set_title("noise, blur, uneven light, tilt: extracted surface (red)")
    ax[0, 0].axis("off")
    # a zoom on a corner of the block: truth (green) against the extraction (red)
    c = truth[np.argmin(np.abs(truth[:, 0] - 320) + np.abs(truth[:, 1] - 240))]
    ax[0, 1].imshow(img, cmap="gray", vmin=0, vmax=255, extent=(-0.5, img.shape[1] - 0.5, img.shape[0] - 0.5, -0.5))
    ax[0, 1].plot(truth[:, 0], truth[:, 1], "g.", ms=1, label="true boundary")
    for p in res.polylines_px:
        ax[0, 1].plot(p[:, 0], p[:, 1], "r.-", lw=0.6, ms=3, label="extracted" if p is res.polylines_px[0] else None)
    ax[0, 1].set_xlim(c[0] - 8, c[0] + 8)
    ax[0, 1].set_ylim(c[1] + 6, c[1] - 6)
    ax[0, 1].set_title("16 px zoom (pixels are the grey squares)")
    ax[0, 1].legend(loc="lower right")
    ax[1, 0].hist(np.asarray(t_ext) * 1e3, bins=50, alpha=0.7, label="extraction")
    ax[1, 0].hist(np.asarray(t_map) * 1e3, bins=50, alpha=0.7, label="map update")
    ax[1, 0].axvline(3.0, color="C0", ls="--", lw=0.8)
    ax[1, 0].axvline(5.0, color="C1", ls="--", lw=0.8)
    ax[1, 0].set_xlabel("ms per 640 x 480 frame, one core")
    ax[1, 0].legend()
    h = m.config.cell_m
    x0, y0 = m.config.origin_m
    nx, ny = m.config.shape
    show = np.ma.masked_array(m.grid.T, mask=~m.known.T)
    im = ax[1, 1].imshow(show, origin="lower", extent=(x0, x0 + nx * h, y0, y0 + ny * h), cmap="viridis",
                         interpolation="nearest", vmin=0, vmax=m.config.nk + 1)
    ax[1, 1].plot(*np.vstack([poly, poly[:1]]).T, "r-", lw=0.8, label="true workpiece")
    ax[1, 1].plot(*np.vstack([OBSTACLE, OBSTACLE[:1]]).T, "r-", lw=0.8)
    ax[1, 1].legend(loc="upper right")
    ax[1, 1].set_title("object map after the run: band codes where seen (0 object)")
    ax[1, 1].set_xlabel("x (m)")
    ax[1, 1].set_ylabel("y (m)")
    fig.colorbar(im, ax=ax[1, 1], shrink=0.8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=3, help="seeds per view and condition (6 views)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", metavar="FILE.png")
    reportlib.add_argument(ap)
    args = ap.parse_args(argv)
    run = reportlib.start(argv=None if argv is None else ["bench/bench_vision.py", *argv])
    poly = np.asarray(load_world("paper-planar4").scene.polygon_m, float)
    frames = sequence(poly, args.frames)
    load_before = os.getloadavg()
    t_ext, t_map, t_snap, bad, m = time_pipeline(frames, poly)
    load_after = os.getloadavg()
    rows, example = accuracy(poly, args.seeds)
    report = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "opencv": cv2.__version__,
                    "cpus": os.cpu_count(), "loadavg_before": load_before, "loadavg_after": load_after},
        "frames": len(t_ext), "bad_frames": bad,
        "extract_ms": {"median": pct(t_ext, 50), "p99": pct(t_ext, 99), "max": pct(t_ext, 100)},
        "map_update_ms": {"median": pct(t_map, 50), "p99": pct(t_map, 99), "max": pct(t_map, 100)},
        "snapshot_ms": {"median": pct(t_snap, 50), "p99": pct(t_snap, 99)},
        "map_version": m.version,
        "accuracy": rows,
    }
    ok_acc = all(r["mean_px"] <= 0.5 and r["max_px"] <= 2.0 and r["coverage_min"] >= 0.98 for r in rows.values())
    report["targets_met"] = {"extract_median_le_3ms": report["extract_ms"]["median"] <= 3.0,
                             "map_p99_le_5ms": report["map_update_ms"]["p99"] <= 5.0, "accuracy": ok_acc}
    if args.plot:
        plot(args.plot, example, m, t_ext, t_map, poly)
        report["figure"] = args.plot
    report = run.finish(report)
    reportlib.write(report, args.report)
    if not args.json:
        la = ", ".join(f"{x:.2f}" for x in load_before)
        print(f"one core, {len(t_ext)} frames of 640 x 480 (load average before: {la}; "
              f"after: {', '.join(f'{x:.2f}' for x in load_after)})")
        print(f"{'stage':<14}{'median ms':>11}{'p99 ms':>9}{'max ms':>9}   target")
        for name, key, target in (("extraction", "extract_ms", "median <= 3 ms"), ("map update", "map_update_ms", "p99 <= 5 ms"),
                                  ("snapshot", "snapshot_ms", "(copy of the band grid)")):
            r = report[key]
            print(f"{name:<14}{r['median']:>11.2f}{r['p99']:>9.2f}{r.get('max', float('nan')):>9.2f}   {target}")
        print()
        print(f"{'condition':<24}{'images':>7}{'mean px':>9}{'worst mean':>11}{'max px':>8}{'coverage':>10}{'plain Otsu':>11}")
        for name, r in rows.items():
            print(f"{name:<24}{r['images']:>7}{r['mean_px']:>9.3f}{r['worst_mean_px']:>11.3f}{r['max_px']:>8.3f}"
                  f"{100 * r['coverage_min']:>9.2f}%{r['plain_threshold_mean_px']:>11.3f}")
        print("targets: mean <= 0.5 px, max <= 2 px, coverage >= 98 % (coverage: the worst image; plain Otsu: "
              "the mean px of Otsu's contour pixels)")
        if args.plot:
            print(f"figure: {args.plot}")
    print(reportlib.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
