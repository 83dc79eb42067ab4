"""IQM, its 95% percentile bootstrap interval (50,000 resamples), median and mean +- standard
error of the numbers on stdin, one per line or `seed value ...` rows (the value is column 2):
rliable's definitions, as `trainer report` computes them, for results that are not run folders
(RLtools' runs). Usage: ... | python3 bench/iqm.py [COLUMN]"""
import random
import statistics
import sys


def iqm(v):
    v = sorted(v)
    cut = len(v) // 4
    middle = v[cut:len(v) - cut]
    return sum(middle) / len(middle)


def quantile(sorted_v, q):
    pos = q * (len(sorted_v) - 1)
    below = int(pos)
    above = min(below + 1, len(sorted_v) - 1)
    return sorted_v[below] + (pos - below) * (sorted_v[above] - sorted_v[below])


column = int(sys.argv[1]) if len(sys.argv) > 1 else 2
values = [float(line.split()[column - 1]) for line in sys.stdin if line.strip()]
rng = random.Random(0)
estimates = sorted(iqm(rng.choices(values, k=len(values))) for _ in range(50_000))
se = statistics.stdev(values) / len(values) ** 0.5 if len(values) > 1 else 0.0
print(
    f"{len(values)} runs: IQM {iqm(values):.1f} [{quantile(estimates, 0.025):.1f}, "
    f"{quantile(estimates, 0.975):.1f}], median {statistics.median(values):.1f}, "
    f"mean {statistics.mean(values):.1f} ± {se:.1f}, worst {min(values):.1f}"
)
