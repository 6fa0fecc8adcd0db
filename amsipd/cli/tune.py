"""``amsipd tune``: an Optuna study over the GA's parameters, over scenes and seeds, resumable,
on this machine or a Dask cluster (docs/tune.md)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from ..runtime.exits import Exit
from .common import add_json, count, finite, positive_seconds, print_table


def _floor(text: str) -> tuple[str, float]:
    name, sep, value = text.rpartition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not SCENE=VALUE (e.g. paper-pa10=0.02)")
    return name, finite(value)


def register(sub) -> None:
    c = sub.add_parser("tune", help="search the GA's parameters over scenes and seeds (an Optuna study)")
    c.add_argument("--scene", required=True, action="append", metavar="NAME",
                   help="scene name or path (repeatable: every trial runs every scene)")
    c.add_argument("--seeds", type=count(1, 1000), default=5, metavar="N",
                   help="seeds 1..N of every scene per trial (default 5)")
    c.add_argument("--trials", type=count(0), required=True, metavar="T",
                   help="complete trials the study should hold (a resumed study runs the rest)")
    c.add_argument("--storage", required=True, metavar="FILE",
                   help="the study's Optuna journal file (created, or resumed)")
    c.add_argument("--out", required=True, metavar="DIR",
                   help="trials.csv, best.yaml, summary.json and the figures")
    c.add_argument("--frames", type=count(1), default=None, metavar="F",
                   help="only the first F frames of each path (default: the whole path)")
    c.add_argument("--scan-every", type=count(1), default=33, metavar="K",
                   help="GA / max at every K-th frame (default 33, as simulate --scan-every 33)")
    c.add_argument("--workers", type=count(1, 256), default=1, metavar="K",
                   help="processes on this machine (default 1: this process)")
    c.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="run the trials on the Dask scheduler at ADDRESS (tcp://HOST:PORT)")
    c.add_argument("--cluster-timeout", type=positive_seconds, default=10.0, metavar="S",
                   help="how long to wait for the scheduler to answer (default 10 s)")
    c.add_argument("--s-floor", type=_floor, action="append", metavar="SCENE=VALUE",
                   help="S of the actual arm must stay >= VALUE on every seed of SCENE "
                        "(default 0; repeatable)")
    c.add_argument("--max-population", type=count(2), default=None, metavar="N",
                   help="the budget: no trial above N individuals per generation (default: "
                        "the scene's population today)")
    c.add_argument("--study-name", default="amsipd-tune", metavar="NAME")
    c.add_argument("--cache", default=None, metavar="DIR",
                   help="the references' cache (default ~/.cache/amsipd/references)")
    c.add_argument("--sampler-seed", type=count(0, 2**31 - 1), default=0, metavar="N")
    c.add_argument("--progress", action="store_true", help="progress bar even when not a terminal")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    """An Optuna study over the GA's parameters (docs/tune.md)."""
    from ..offline.tune.study import TuneOptions, tune

    opts = TuneOptions(
        scenes=args.scene, storage=Path(args.storage), out=Path(args.out), trials=args.trials,
        seeds=args.seeds, frames=args.frames, workers=args.workers, cluster=args.cluster,
        cluster_timeout_s=args.cluster_timeout,
        scan_every=args.scan_every, floors=dict(args.s_floor or []), budget=args.max_population,
        study_name=args.study_name, cache=None if args.cache is None else Path(args.cache),
        sampler_seed=args.sampler_seed, progress=not args.json and sys.stderr.isatty() or args.progress,
        command=shlex.join(["amsipd", *sys.argv[1:]]) if sys.argv[1:2] == ["tune"] else "")
    summary = tune(opts)
    if args.json:
        print(json.dumps(summary))
        return Exit.OK
    best = summary["best"]
    print(f"study {summary['study']} in {summary['storage']}: {summary['trials_complete']} trials "
          f"complete ({summary['trials_failed']} failed), {summary['study_time_s']:.0f} s of trials, "
          f"on {summary['engine']}")
    if best is not None:
        print(f"best: trial {best['trial']}, quality {best['quality']:.4f}, population "
              f"{best['population']}, feasible: {'yes' if best['feasible'] else 'no'}")
        print_table(["scene", "GA/max p05", "GA/max mean", "frames", "S min", "seed"],
                    [[n, s["p05"], s["mean"], s["ratio_frames"], s["S_min"], s["S_min_seed"]]
                     for n, s in best["scenes"].items()])
    print(f"wrote {args.out}/trials.csv, best.yaml, summary.json and "
          f"{', '.join(summary['figures'])}")
    return Exit.OK
