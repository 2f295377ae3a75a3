#!/usr/bin/env python3
"""Summarise `drystone plan` runs as one Markdown table row each.

Usage: scripts/wall_table.py OUT_DIR [OUT_DIR ...]

Reads OUT_DIR/report.json (written by `drystone plan --out OUT_DIR`) and prints, per run: stones
placed of available, wall_height_m, face_deviation_m p95, void_fraction, stable, the stop
reason and the coverage of each 25 cm band as "face 0 / face 1" in % (the bands that decide
wall_height_m, from the bottom; rounded down). Only the standard library is used.
"""
import json
import sys


def row(out_dir):
    path = f"{out_dir}/report.json"
    try:
        with open(path, encoding="utf-8") as f:
            report = json.load(f)
    except (OSError, json.JSONDecodeError) as error:
        raise SystemExit(f"{path}: {error}")
    try:
        bands = []
        for band in report["bands"][:8]:
            covered, samples = band["covered"], band["samples"]
            # Rounded down, so that a band short of the 70 % never shows as 70.
            shares = [100 * c // n if n else 0 for c, n in zip(covered, samples)]
            bands.append("/".join(str(s) for s in shares))
        deviation = report["face_deviation_m"]
        return (f"| {out_dir} | {report['stones_placed']} of {report['stones_available']} "
                f"| {report['wall_height_m']:.2f} m | {deviation['p95']:.3f} m "
                f"| {report['void_fraction']:.2f} | {'yes' if report['stable'] else 'no'} "
                f"| {report.get('stop_reason', '')} | {' '.join(bands)} |")
    except (KeyError, TypeError, ZeroDivisionError) as error:
        raise SystemExit(f"{path}: missing or malformed field {error}")


def main(argv):
    if len(argv) < 2:
        raise SystemExit(__doc__.strip())
    rows = [row(out_dir) for out_dir in argv[1:]]
    print("| run | placed | height | p95 | void | stable | stop | bands (face 0 / face 1, %) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv)
