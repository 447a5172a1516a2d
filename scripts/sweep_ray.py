#!/usr/bin/env python3
"""Run a `trocar-control sweep --plan` on Ray, then merge (docs/simulator.md §Robustness sweep).

    trocar-control sweep --plan --controllers ihrcc,secs --runs 2000 --seed 1 --out PLAN
    .venv/bin/python scripts/sweep_ray.py PLAN --binary target/release/trocar-control [--address auto]
    # -> PLAN/results/job-*.json and PLAN/sweep.json (the same bytes as the local sweep)

One Ray task per job. A task gets the plan's text, runs `trocar-control sweep --job` in its own
temporary folder (single-threaded: Ray does the parallelism) and returns the job's JSON, so the
workers need the binary but no shared file system. Without --address a local single-node cluster
is started (what the test does); with --address it joins an existing one.
"""
import argparse
import os
import subprocess
import sys
import tempfile

import ray


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("plan_dir", help="folder with plan.json (from `sweep --plan`)")
    ap.add_argument("--binary", default="trocar-control", help="trocar-control on every worker")
    ap.add_argument("--address", default=None, help="an existing Ray cluster (default: start a local one)")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local cluster")
    args = ap.parse_args()

    plan_path = os.path.join(args.plan_dir, "plan.json")
    with open(plan_path, encoding="utf-8") as f:
        plan_text = f.read()
    import json

    plan = json.loads(plan_text)
    per = max(1, int(plan["situations_per_job"]))
    jobs = -(-int(plan["runs"]) // per)
    binary = os.path.abspath(args.binary) if os.path.exists(args.binary) else args.binary

    ray.init(address=args.address, num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=1)
    def run_job(index: int) -> tuple:
        with tempfile.TemporaryDirectory() as tmp:
            local_plan = os.path.join(tmp, "plan.json")
            with open(local_plan, "w", encoding="utf-8") as f:
                f.write(plan_text)
            out = subprocess.run(
                [binary, "sweep", "--job", local_plan, "--index", str(index), "--out", tmp, "--threads", "1", "--quiet"],
                capture_output=True,
                text=True,
            )
            if out.returncode != 0:
                return index, None, out.stderr
            with open(os.path.join(tmp, f"job-{index:05d}.json"), encoding="utf-8") as f:
                return index, f.read(), ""

    results_dir = os.path.join(args.plan_dir, "results")
    os.makedirs(results_dir, exist_ok=True)
    failed = []
    for index, text, err in ray.get([run_job.remote(i) for i in range(jobs)]):
        if text is None:
            failed.append(f"job {index}: {err.strip()}")
            continue
        with open(os.path.join(results_dir, f"job-{index:05d}.json"), "w", encoding="utf-8") as f:
            f.write(text)
    ray.shutdown()
    if failed:
        print("\n".join(failed), file=sys.stderr)
        return 1
    return subprocess.run([binary, "sweep", "--merge", args.plan_dir]).returncode


if __name__ == "__main__":
    sys.exit(main())
