"""``amsipd warm-up --config FILE``: build numba's cache for a daemon configuration (a set-up
step, so that the first start does not compile before READY)."""

from __future__ import annotations

from ..runtime.exits import Exit


def register(sub) -> None:
    c = sub.add_parser("warm-up", help="build numba's cache for a daemon configuration (set-up)")
    c.add_argument("--config", required=True, help="daemon YAML (e.g. config/planar4_sim.yaml)")
    c.add_argument("--set", action="append", metavar="DOTTED.KEY=VALUE")
    c.set_defaults(func=run)


def run(args) -> int:
    """Build numba's cache for a daemon configuration (a set-up step)."""
    from ..runtime.service import warm_kernels
    from ..schema.daemon import load_daemon_config

    from ..core import jit

    took = warm_kernels(load_daemon_config(args.config, args.set or []))
    print(f"kernels for {args.config} loaded in {took:.1f} s "
          f"(cache: {jit.CACHE_DIR or 'next to the sources'})")
    return Exit.OK
