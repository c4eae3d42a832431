"""``python -m uavtrack_rl.figures NAME MULTIRUN_DIR --out DIR`` (or ``all ROOT --out DIR``), or from
the figure's CSV: ``NAME --from-csv DIR/NAME.csv --out DIR`` (``all --from-csv DIR``)."""

from __future__ import annotations

import argparse
import sys

from uavtrack_rl.figures import FIGURES, MultirunError, draw, draw_all, redraw_all, redraw_from_csv


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m uavtrack_rl.figures",
        description="Draw a paper figure (PNG, PDF and the CSV of its numbers) from a multirun folder, or redraw "
                    "it from the CSV it wrote (statistics recomputed from the per-seed values).")
    parser.add_argument("name", help=f"one of {', '.join(FIGURES)}, or all")
    parser.add_argument("multirun_dir", metavar="MULTIRUN_DIR", nargs="?",
                        help="the multirun folder (with all: a folder holding multirun folders, e.g. multirun/)")
    parser.add_argument("--from-csv", metavar="CSV", help="redraw from this CSV instead (with all: a folder of "
                        "figure CSVs, e.g. docs/figures)")
    parser.add_argument("--out", default="figures", help="output folder (default: figures)")
    args = parser.parse_args(argv)
    if (args.multirun_dir is None) == (args.from_csv is None):
        print("error: give either MULTIRUN_DIR or --from-csv CSV", file=sys.stderr)
        return 2
    try:
        if args.name == "all":
            if args.from_csv:
                drawn, failed = redraw_all(args.from_csv, args.out)
            else:
                drawn, failed = draw_all(args.multirun_dir, args.out)
            print(f"{len(drawn)} figures written to {args.out}; {len(failed)} not drawn")
            return 1 if failed else 0
        paths = (redraw_from_csv(args.name, args.from_csv, args.out) if args.from_csv else
                 draw(args.name, args.multirun_dir, args.out))
        for path in paths:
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
