"""SIGHUP (``systemctl reload``): read the configuration file again in a thread of its own (never
in a loop), apply the fields that are safe while the arm moves (:data:`LIVE_FIELDS`), refuse the
others with a logged reason, and report to systemd (RELOADING=1 ... READY=1)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from ..errors import ConfigError
from ..schema.daemon import LIVE_FIELDS, DaemonConfig, load_daemon_config

log = logging.getLogger("amsipd")


def diff_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Dotted paths of the leaves that differ between two nested mappings."""
    keys = []
    for k in sorted(set(a) | set(b)):
        da, db = a.get(k), b.get(k)
        path = f"{prefix}{k}"
        if isinstance(da, dict) and isinstance(db, dict):
            keys += diff_keys(da, db, path + ".")
        elif da != db:
            keys.append(path)
    return keys


def live_config(old: DaemonConfig, new: DaemonConfig) -> DaemonConfig:
    """``old`` with the live fields of ``new``."""
    return old.model_copy(update={
        "control": new.control,
        "optimizer": old.optimizer.model_copy(update={"ga": new.optimizer.ga}),
        "telemetry": old.telemetry.model_copy(update={"every_n_frames": new.telemetry.every_n_frames}),
        "loop": old.loop.model_copy(update={"stats_interval_s": new.loop.stats_interval_s}),
    })


class Reloader:
    """Runs one reload at a time in a thread. ``apply(new_cfg, changed_live_fields)`` puts the
    live fields in effect (the service's part: controller, optimizer, telemetry) and returns the
    fields it could not apply, each with a reason."""

    def __init__(self, config_file, sets: list[str], get_cfg: Callable[[], DaemonConfig],
                 apply: Callable[[DaemonConfig, list[str]], dict[str, str]], notify, status_line):
        self.config_file, self.sets = config_file, list(sets)
        self.get_cfg, self.apply = get_cfg, apply
        self.notify, self.status_line = notify, status_line
        self._thread: threading.Thread | None = None
        self.done = threading.Event()  # set after each reload (tests wait on it)

    def request(self) -> bool:
        """Start a reload unless one is running; False when one is."""
        if self._thread is not None and self._thread.is_alive():
            log.warning("reload: the previous reload is still running; this SIGHUP is ignored")
            return False
        self.done.clear()
        self._thread = threading.Thread(target=self._reload, name="reload", daemon=True)
        self._thread.start()
        return True

    def _reload(self) -> None:
        self.notify.reloading()
        try:
            self._reload_once()
        except Exception as e:  # a reload must never take the daemon down
            log.error("reload failed: %s: %s; the running configuration is kept", type(e).__name__, e)
        finally:
            self.notify.ready(self.status_line())
            self.done.set()

    def _reload_once(self) -> None:
        try:
            new = load_daemon_config(self.config_file, self.sets)
        except ConfigError as e:
            log.error("reload refused, the configuration is invalid: %s", "; ".join(e.problems))
            return
        old = self.get_cfg()
        changed = diff_keys(old.model_dump(), new.model_dump())
        live = [k for k in changed if k.startswith(LIVE_FIELDS)]
        refused = {k: "cannot change while running (restart the service)" for k in changed
                   if k not in live}
        refused.update(self.apply(new, live))
        applied = [k for k in live if k not in refused]
        for k, why in refused.items():
            log.warning("reload: %s %s; kept", k, why)
        log.info("reload: applied %s", ", ".join(applied) or "nothing (no live field changed)")
