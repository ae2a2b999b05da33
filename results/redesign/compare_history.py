"""Two run folders' history.csv, column by column: the largest relative difference of each.

    .venv/bin/python results/redesign/compare_history.py RUN_A RUN_B [--tol 1e-12] [--skip wall_s]
                                                         [--added c0_lambda]

A value's relative difference is |a - b| / max(|a|, |b|) (0 when both are 0); blank cells must
be blank in both.  Prints one line per column and exits 1 if the runs differ in their columns
(but columns named in --added, which only RUN_B may have: asked for since RUN_A was made)
or number of rows, or any column (but the skipped ones, wall time by default) differs by more
than --tol.  No dolfinx: plain csv.
"""
import argparse
import csv
import math
import pathlib
import sys


def read(run_dir):
    with open(pathlib.Path(run_dir) / "history.csv", newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def relative_difference(a, b):
    """Of two cells (text as written); inf when only one is blank or they are not numbers."""
    if a == "" or b == "":
        return 0.0 if a == b else math.inf
    try:
        x, y = float(a), float(b)
    except ValueError:
        return 0.0 if a == b else math.inf
    scale = max(abs(x), abs(y))
    return 0.0 if x == y else abs(x - y) / scale


def compare(rows_a, rows_b, columns):
    """{column: max relative difference over the rows}."""
    return {c: max((relative_difference(a[c], b[c]) for a, b in zip(rows_a, rows_b)), default=0.0)
            for c in columns}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_a")
    ap.add_argument("run_b")
    ap.add_argument("--tol", type=float, default=1e-12)
    ap.add_argument("--skip", nargs="*", default=["wall_s"], help="columns not compared")
    ap.add_argument("--added", nargs="*", default=[], help="columns only RUN_B may have")
    args = ap.parse_args(argv)
    columns_a, rows_a = read(args.run_a)
    columns_b, rows_b = read(args.run_b)
    ok = True
    if columns_a != [c for c in columns_b if c not in args.added]:
        print(f"columns differ: {columns_a} vs {columns_b}")
        ok = False
    if len(rows_a) != len(rows_b):
        print(f"rows differ: {len(rows_a)} vs {len(rows_b)}")
        ok = False
    shared = [c for c in columns_a if c in columns_b]
    for column, diff in compare(rows_a, rows_b, shared).items():
        skipped = column in args.skip
        bad = not skipped and diff > args.tol
        ok &= not bad
        note = "skipped" if skipped else ("ABOVE TOL" if bad else "ok")
        print(f"{column:16s} {diff:10.3g}  {note}")
    for column in (c for c in columns_b if c in args.added and c not in columns_a):
        print(f"{column:16s} {'':>10s}  added (only in {args.run_b})")
    print(f"{len(rows_a)} rows; max relative difference {'within' if ok else 'NOT within'} {args.tol:g}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
