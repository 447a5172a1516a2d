#!/usr/bin/env python3
"""How much of a run's error an adaptive compensator of a given speed could remove.

    slow_share.py RUN_FOLDER [--signal tip|wall] [--windows 0.5 1 3 8]

Reads RUN_FOLDER/timeseries.csv (written by `trocar-control sim`) and takes one error vector:
`tip` = tip - tip_d (m), `wall` = the wall force on the shaft (N, the RCM error times the
contact stiffness). It prints the vector's RMS, its mean, the RMS left by the best constant bias
(what a compensator whose basis is constant over the workspace converges to), and the RMS left
after subtracting a centred moving mean of each window (an estimate of what a compensator that
adapts on that time scale could remove). Used in docs/controllers.md for 000's 5 Hz paths and
001's teleoperation tasks. Needs numpy (the oracle venv of the README's test command has it).
"""

import argparse
import math
import os
import sys

import numpy as np


def error_vector(data, signal):
    if signal == "tip":
        return np.stack([data[f"tip_{a}"] - data[f"tip_d_{a}"] for a in "xyz"], 1)
    return np.stack([data[f"wall_f{a}"] for a in "xyz"], 1)


def rms(v):
    return math.sqrt(float(np.mean(np.sum(v**2, 1))))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", help="a run folder holding timeseries.csv")
    parser.add_argument("--signal", choices=["tip", "wall"], default="tip")
    parser.add_argument("--windows", type=float, nargs="+", default=[0.5, 1.0, 3.0, 8.0], help="seconds")
    args = parser.parse_args()
    path = os.path.join(args.run, "timeseries.csv")
    if not os.path.exists(path):
        sys.exit(f"{path}: no such file (a `trocar-control sim --out` folder holds it)")
    data = np.genfromtxt(path, delimiter=",", names=True)
    t = data["t"]
    if len(t) < 2:
        sys.exit(f"{path}: fewer than two samples")
    e = error_vector(data, args.signal)
    total = rms(e)
    mean = e.mean(0)
    best_bias = math.sqrt(max(total**2 - float(np.sum(mean**2)), 0.0))
    print(f"{args.run}: {args.signal} RMS {total:.5g}, |mean| {np.linalg.norm(mean):.5g}, "
          f"best constant bias leaves {best_bias / total:.3f}")
    dt = float(t[1] - t[0])
    for window in args.windows:
        n = max(1, int(round(window / dt)))
        kernel = np.ones(n) / n
        slow = np.stack([np.convolve(e[:, i], kernel, mode="same") for i in range(3)], 1)
        print(f"  minus a centred {window:g} s moving mean: {rms(e - slow) / total:.3f} of the RMS left")


if __name__ == "__main__":
    main()
