"""``ukf-orientation bag-info BAG``: what a rosbag2 bag holds (storage, duration, topics with
their types and message counts), after checking that it reads to the end."""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("bag-info", help="check a rosbag2 bag and list its topics",
                              description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("bag", type=Path, help="the bag (folder with metadata.yaml)")
    p.add_argument("--quick", action="store_true",
                   help="read only the metadata, not every message")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..bags import open_bag

    from ..bags import _storage_paths
    from ..bags.integrity import check_storage

    with open_bag(args.bag) as bag:
        crc_note = ""
        if not args.quick:      # raises if the storage does not hold what metadata lists
            n = sum(1 for _ in bag.messages())
            checks = [check_storage(f) for f in _storage_paths(bag.path) if f.is_file()]
            ok = sum(c.checked for c in checks)
            unchecked = sum(c.unchecked for c in checks)
            crc_note = (f"; storage checked ({ok} chunk CRCs)" if bag.storage == "mcap"
                        else "; storage checked (sqlite3 quick_check)")
            if unchecked:
                crc_note += f", {unchecked} chunk(s) written without a CRC"
        else:
            n = bag.message_count
        span = (bag.end_time - bag.start_time) / 1e9
        print(f"{bag.path}: {bag.storage or '?'}, {n} messages over {span:.3f} s "
              f"(log time {bag.start_time} .. {bag.end_time} ns){crc_note}")
        for t in bag.topics:
            print(f"  {t.name}  {t.msgtype}  {t.count}")
    return 0
