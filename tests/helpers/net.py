"""Free loopback ports, waiting for a condition, and a Zenoh client session of the tests' own
(not amsipd's: multicast and gossip scouting off, one explicit tcp/127.0.0.1 endpoint)."""

from __future__ import annotations

import json
import time

from faultlib import free_port  # noqa: F401  (the benches' and the tests' one definition)


def wait_for(cond, timeout_s: float = 5.0, step_s: float = 0.05, action=None) -> bool:
    """Poll ``cond()`` (after ``action()``, where given) until it holds or ``timeout_s`` passed;
    its last value."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if action is not None:
            action()
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


def zenoh_client(endpoint: str | int):
    """An independent Zenoh session in client mode on ``endpoint`` (``tcp/127.0.0.1:PORT`` or a
    port), written out by hand rather than through amsipd's own configuration."""
    import zenoh

    if isinstance(endpoint, int):
        endpoint = f"tcp/127.0.0.1:{endpoint}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)
