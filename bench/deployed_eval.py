#!/usr/bin/env python3
"""The deployed figures of a sweep's runs: each run's int8 export in a firmware-sim scenario.

For every group of a `trainer sweep` folder (one setting, its seeds): `trainer export` of
each seed, then `firmware-sim run` with the embedded filter (the task return and the filter's
interventions per episode) and without it (the violations per episode), averaged over the
seeds, as a Markdown table; and `firmware-sim mismatch` of every group's exports over one plant
parameter (its table on stdout, mismatch.json and mismatch.png in SWEEP/deployed/).

    python3 bench/deployed_eval.py runs/sweeps/deployed-pendulum --scenario pendulum --parameter m

Uses target/release/trainer and target/release/firmware-sim (`cargo build --release -p trainer
-p firmware-sim`). Standard library only.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
TRAINER = ROOT / "target/release/trainer"
FIRMWARE_SIM = ROOT / "target/release/firmware-sim"


def run(args, ok=(0,)):
    out = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    if out.returncode not in ok:
        sys.exit(f"{' '.join(map(str, args))}: exit {out.returncode}: {out.stderr.strip()}")
    return out.stdout


def measure(policy, scenario, filt, report):
    # Exit 1: the run's checks failed (a bound broken without the filter), the figures stand.
    report = json.loads(run([FIRMWARE_SIM, "run", "--policy", policy, "--scenario", scenario,
                             "--filter", filt, "--report", report, "--json"], ok=(0, 1)))
    episodes = report["episodes"]
    return (report["task_return"]["mean"], report["interventions"] / episodes,
            report["violations"] / episodes)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep", type=pathlib.Path)
    ap.add_argument("--scenario", default="pendulum")
    ap.add_argument("--parameter", default="m")
    ap.add_argument("--factors", default="0.7,0.85,1,1.15,1.3")
    a = ap.parse_args()
    out = a.sweep / "deployed"
    out.mkdir(exist_ok=True)
    groups = sorted(g for g in a.sweep.iterdir() if g.is_dir() and (g / "seed-0").is_dir())
    print("| setting | seeds | filtered return | interventions / episode | "
          "unfiltered return | violations / episode |")
    print("| --- | --- | --- | --- | --- | --- |")
    mismatch = []
    for g in groups:
        rows = {"embedded": [], "none": []}
        seeds = sorted(s for s in g.iterdir() if s.name.startswith("seed-"))
        for s in seeds:
            policy = s / "deployed.policy"
            run([TRAINER, "export", "--run", s, "--out", policy, "--int8-only", "--force"])
            for filt in rows:
                rows[filt].append(measure(policy, a.scenario, filt, out / f"{g.name}-{s.name}-{filt}"))
            label = g.name.replace("=", ":").replace(",", " ")
            mismatch += ["--policy", f"{label}={policy}"]
        mean = lambda filt, i: statistics.mean(r[i] for r in rows[filt])
        print(f"| {g.name} | {len(seeds)} | {mean('embedded', 0):.1f} | {mean('embedded', 1):.2f} | "
              f"{mean('none', 0):.1f} | {mean('none', 2):.2f} |")
    print()
    print(run([FIRMWARE_SIM, "mismatch", "--scenario", a.scenario, "--parameter", a.parameter,
               "--factors", a.factors, *mismatch, "--out", out]), end="")
    print(f"wrote {out}/mismatch.json and {out}/mismatch.png", file=sys.stderr)


if __name__ == "__main__":
    main()
