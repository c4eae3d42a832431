"""``python -m uavtrack_rl.figures NAME MULTIRUN_DIR --out DIR`` (or ``all ROOT --out DIR``)."""

from __future__ import annotations

import argparse
import sys

from uavtrack_rl.figures import FIGURES, MultirunError, draw, draw_all


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m uavtrack_rl.figures",
        description="Draw a paper figure (PNG, PDF and the CSV of its numbers) from a multirun folder.")
    parser.add_argument("name", help=f"one of {', '.join(FIGURES)}, or all")
    parser.add_argument("multirun_dir", metavar="MULTIRUN_DIR", help="the multirun folder (with all: a folder "
                        "holding multirun folders, e.g. multirun/)")
    parser.add_argument("--out", default="figures", help="output folder (default: figures)")
    args = parser.parse_args(argv)
    try:
        if args.name == "all":
            drawn, failed = draw_all(args.multirun_dir, args.out)
            print(f"{len(drawn)} figures written to {args.out}; {len(failed)} not drawn")
            return 1 if failed else 0
        for path in draw(args.name, args.multirun_dir, args.out):
            print(path)
    except MultirunError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as err:
        print(f"error: {err.name} is missing: pip install -e '.[figures]'", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
