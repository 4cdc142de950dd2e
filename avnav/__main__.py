"""``python -m avnav sync DIR``: the client's own command, for machines with only the client."""

from __future__ import annotations

import argparse
import sys

from ._sync import said, sync
from ._transport import Refused, Unreachable


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m avnav", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sync", help="send the runs a spool folder holds to the store")
    p.add_argument(
        "folder",
        nargs="?",
        default="avnav-spool",
        help="a run's spool, or a folder of them (./avnav-spool by default)",
    )
    p.add_argument("--url", help="the server (default $AVNAV_URL; none: the local database)")
    args = parser.parse_args(argv)
    try:
        for row in sync(args.folder, args.url):
            print(said(row))
    except (Unreachable, Refused, FileNotFoundError) as exc:
        print(f"avnav sync: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
