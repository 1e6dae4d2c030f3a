"""``ukf-orientation bag-reindex BAG``: make a bag whose writer died readable again (as
``ros2 bag reindex`` does): rebuild ``metadata.yaml`` — and, for mcap, the file's index —
from the messages its storage file holds. The damaged storage file is kept as
``<name>.orig``; a bag that already reads to the end is left alone."""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("bag-reindex", help="recover a bag whose recorder was killed",
                              description=__doc__.split("\n\n")[0].split(": ", 1)[1])
    p.add_argument("bag", type=Path, help="the bag folder (with its .mcap or .db3 file)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..bags import BagError, open_bag
    from ..bags.recover import recover

    if (args.bag / "metadata.yaml").is_file():
        try:
            with open_bag(args.bag, require_messages=False) as bag:
                n = sum(1 for _ in bag.messages())
            print(f"{args.bag}: reads to the end ({n} messages); nothing to do")
            return 0
        except BagError:
            pass                       # metadata there but the storage is cut: rebuild
    storage, counts = recover(args.bag)
    print(f"{args.bag}: rebuilt from {storage.name}.orig: {sum(counts.values())} messages ("
          + ", ".join(f"{t} {n}" for t, n in counts.items()) + ")")
    with open_bag(args.bag, require_messages=False) as bag:
        sum(1 for _ in bag.messages())          # it reads to the end now
    return 0
