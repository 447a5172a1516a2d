#!/usr/bin/env python3
"""Markdown table: trocar criterion medians vs the C++ Pinocchio harness.

    bench_ratio_table.py --criterion-dir target/criterion --pinocchio pin.json
"""

import argparse
import json
import os
import sys

OPS = ["fk_jacobian_tip", "rnea", "crba", "coriolis_matrix", "aba", "nle"]


def criterion_median_ns(root, bench_id):
    path = os.path.join(root, bench_id, "new", "estimates.json")
    try:
        with open(path) as fh:
            est = json.load(fh)
    except FileNotFoundError:
        return None
    return float(est["median"]["point_estimate"])  # criterion stores ns


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--criterion-dir", required=True)
    ap.add_argument("--pinocchio", required=True, help="JSON written by pinocchio_bench")
    args = ap.parse_args()
    with open(args.pinocchio) as fh:
        pin = json.load(fh)
    meta = pin.get("meta", {})
    print(f"Pinocchio {meta.get('pinocchio', '?')} (crba convention {meta.get('crba_convention', '?')}, "
          f"aba convention {meta.get('aba_convention', '?')}); trocar: criterion median\n")
    print("| operation | trocar ns | Pinocchio ns | ratio ours/Pinocchio |")
    print("|---|---:|---:|---:|")
    missing = False
    for op in OPS:
        ours = criterion_median_ns(args.criterion_dir, op)
        theirs = pin.get(op, {}).get("median_ns")
        o = f"{ours:.1f}" if ours is not None else "n/a"
        t = f"{theirs:.1f}" if theirs is not None else "n/a"
        r = f"{ours / theirs:.2f}" if ours is not None and theirs else "n/a"
        missing |= ours is None or theirs is None
        print(f"| {op} | {o} | {t} | {r} |")
    print("\nnotes: Pinocchio crba fills only the upper triangle (symmetrised: "
          f"{pin.get('crba_symmetrised', {}).get('median_ns', float('nan')):.1f} ns); "
          "trocar `aba` is `forward_dynamics` (CRBA + RNEA + Cholesky), Pinocchio's is ABA.")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
