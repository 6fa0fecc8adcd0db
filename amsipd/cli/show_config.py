"""``amsipd show-config --robot ID``: the effective configuration of a running daemon, asked
over Zenoh."""

from __future__ import annotations

import json

from ..runtime.exits import Exit
from .common import add_json, setup_logging


def register(sub) -> None:
    c = sub.add_parser("show-config", help="the effective configuration of a running daemon")
    c.add_argument("--robot", required=True, metavar="ID")
    c.add_argument("--connect", default="tcp/127.0.0.1:7447", metavar="ENDPOINT")
    c.add_argument("--zid", default=None, metavar="ZENOH_ID",
                   help="the daemon to ask, when several answer for the robot")
    add_json(c)
    c.set_defaults(func=run)


def run(args) -> int:
    from ..clients.session import check_robot, open_client, query_config

    setup_logging("WARNING")
    check_robot(args.robot)
    session = open_client(args.connect)
    try:
        zid, conf = query_config(session, args.robot, args.zid)
    finally:
        session.close()
    print(json.dumps({"zid": zid, "config": conf}, indent=None if args.json else 2))
    return Exit.OK
