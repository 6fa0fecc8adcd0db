"""``amsipd warm-up --config FILE``: build numba's cache for a daemon configuration (a set-up
step, so that the first start does not compile before READY). Its two parts
(:mod:`amsipd.runtime.warm`) compile at once, one in a child process, where there are two cores:
the child starts once the world's own kernels are compiled, which both parts load."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from ..runtime.exits import Exit

PARTS = ("control", "optimizer")  # amsipd.runtime.warm.PARTS (not imported: numba, the kernels)


def register(sub) -> None:
    c = sub.add_parser("warm-up", help="build numba's cache for a daemon configuration (set-up)")
    c.add_argument("--config", required=True, help="daemon YAML (e.g. config/planar4_sim.yaml)")
    c.add_argument("--set", action="append", metavar="DOTTED.KEY=VALUE")
    c.add_argument("--jobs", type=int, choices=(1, 2), default=None,
                   help="processes compiling at once (default: 2 where there are two cores)")
    c.add_argument("--part", choices=PARTS, default=None,
                   help="only this part's kernels (what each of the two processes does)")
    c.add_argument("--tools", action="store_true",
                   help="also the kernels no daemon process calls (amsipd kinematics, the oriented "
                        "tasks' packing, the camera's extraction): the test suite's set-up")
    c.set_defaults(func=run)


def _child(args, part: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "amsipd.cli", "warm-up", "--config", args.config, "--part", part]
    for s in args.set or []:
        argv += ["--set", s]
    return subprocess.Popen(argv, stdout=subprocess.DEVNULL)


def run(args) -> int:
    """Build numba's cache for a daemon configuration (a set-up step)."""
    from ..schema.daemon import load_daemon_config

    cfg = load_daemon_config(args.config, args.set or [])  # a config error before any child
    t0 = time.perf_counter()
    jobs = args.jobs or (2 if (os.cpu_count() or 1) >= 2 else 1)
    parts = (args.part,) if args.part else PARTS
    split = jobs == 2 and len(parts) == 2  # the last part in a child process
    here = (parts[:-1] if split else parts) + (("tools",) if args.tools else ())
    from ..core import jit
    from ..core.world import load_world
    from ..runtime.warm import warm_kernels

    world = load_world(cfg.scene)  # its own kernels compiled once, before the second process
    child = _child(args, parts[-1]) if split else None
    try:
        warm_kernels(cfg, here, world)
    except BaseException:
        if child is not None:
            child.kill()
            child.wait()
        raise
    if child is not None and child.wait() != Exit.OK:
        print(f"amsipd warm-up: the {parts[-1]} part exited {child.returncode}", file=sys.stderr)
        return child.returncode or Exit.OUTPUT
    print(f"kernels for {args.config}{f' ({args.part})' if args.part else ''} loaded in "
          f"{time.perf_counter() - t0:.1f} s (cache: {jit.CACHE_DIR or 'next to the sources'})")
    return Exit.OK
