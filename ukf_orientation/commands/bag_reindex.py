"""``ukf-orientation bag-reindex BAG``: make a bag whose writer died readable again (as
``ros2 bag reindex`` does): rebuild ``metadata.yaml`` — and, for mcap, the file's index —
from the messages its storage file holds. The damaged storage file is kept as
``<name>.orig`` (numbered ``.orig.2``, ``.orig.3``, … beside the originals of earlier
re-indexes, which are never replaced); a bag that already reads to the end is left alone,
a bag that is being written (a recorder's lock, or any process with the file open for
writing) and one from which no message can be recovered are refused and left as they
were."""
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
    r = recover(args.bag)
    n = sum(r.counts.values())
    kept = f"the damaged file kept as {r.kept.name}" + (
        f", the old metadata.yaml as {r.kept_metadata.name}" if r.kept_metadata else "")
    notes = []
    if r.listed is not None and r.listed != n:
        notes.append(f"the old metadata.yaml listed {r.listed}: {r.listed - n} not "
                     f"recoverable" if r.listed > n else f"the old metadata.yaml listed "
                     f"{r.listed}")
    if r.skipped_topics:
        notes.append(f"{r.found - n} messages of topics whose type is not in the ROS 2 "
                     f"Jazzy typestore left out ({', '.join(r.skipped_topics)})")
    print(f"{args.bag}: rebuilt {r.storage.name} with {n} messages ("
          + ", ".join(f"{t} {c}" for t, c in r.counts.items()) + f"); {kept}"
          + "".join(f"; {x}" for x in notes))
    with open_bag(args.bag, require_messages=False) as bag:
        sum(1 for _ in bag.messages())          # it reads to the end now
    return 0
