#!/usr/bin/env bash
# RLtools' own Pendulum TD3 (bench/rltools/pendulum_td3.cpp, built from RLtools' repository
# at a pinned commit) beside ours (bench/sweeps/pendulum-td3-tiny.toml), ten seeds each, one
# after the other on this machine. BENCHMARKS.md: "Pendulum TD3 over ten seeds".
#
# RLTOOLS_SRC: where to clone RLtools from (default its GitHub repository). Needs g++ and
# OpenBLAS's headers and library (Debian: libopenblas-dev); RLtools runs with one BLAS thread.
# Usage: bench/rltools.sh
set -euo pipefail
cd "$(dirname "$0")/.."
src=${RLTOOLS_SRC:-https://github.com/rl-tools/rl-tools}
commit=9acdf5c83cf2e7f2871cc4c37d002d5e3666d723
dir=target/rltools
if [ ! -d "$dir/rl-tools" ]; then
    git clone -q "$src" "$dir/rl-tools"
fi
git -C "$dir/rl-tools" checkout -q "$commit"
# RLtools' README's fast build: OpenBLAS, -Ofast, native code. A second binary evaluates
# the final policy over 100 episodes instead of 10, which shrinks the evaluation's own noise.
for episodes in 10 100; do
    g++ -std=c++17 -Ofast -march=native -I "$dir/rl-tools/include" -DRL_TOOLS_BACKEND_ENABLE_OPENBLAS \
        -DEVAL_EPISODES=$episodes bench/rltools/pendulum_td3.cpp -lopenblas -o "$dir/pendulum_td3_$episodes"
done
cargo build --release -q -p trainer

# Speed: RLtools and ours alternate seed by seed, so both see the same machine.
echo "seed, RLtools final return over 10 episodes, its training wall s, ours, our wall s:"
for seed in $(seq 0 9); do
    theirs=$(OPENBLAS_NUM_THREADS=1 "$dir/pendulum_td3_10" "$seed" | tail -n 1)
    rm -rf "$dir/ours-$seed"
    target/release/trainer train --preset tiny --algo td3 --seed "$seed" --quiet --out "$dir/ours-$seed" >/dev/null
    ours=$(python3 -c 'import json, sys; s = json.load(open(sys.argv[1])); print(s["eval_return_mean"], s["wall_s"])' "$dir/ours-$seed/summary.json")
    echo "$theirs $ours"
done | tee "$dir/side_by_side.txt"
echo "RLtools:"
python3 bench/iqm.py 2 <"$dir/side_by_side.txt"
awk '{t += $3; o += $5} END {printf "mean wall s: RLtools %.2f, ours %.2f (ours / RLtools %.2f)\n", t / NR, o / NR, o / t}' "$dir/side_by_side.txt"
echo "ours, the same configuration as a sweep (bit-identical runs):"
out=runs/sweeps/pendulum-td3-tiny
target/release/trainer sweep --spec bench/sweeps/pendulum-td3-tiny.toml --out "$out" --jobs 1 --quiet
target/release/trainer report "$out"

echo "RLtools, the same runs evaluated over 100 episodes (seed, return, wall s):"
for seed in $(seq 0 9); do
    OPENBLAS_NUM_THREADS=1 "$dir/pendulum_td3_100" "$seed" | tail -n 1
done | tee "$dir/returns_100.txt"
python3 bench/iqm.py <"$dir/returns_100.txt"
echo "ours, the same runs evaluated over 100 episodes (seed, return):"
for seed in $(seq 0 9); do
    printf '%s ' "$seed"
    target/release/trainer eval --run "$out/base/seed-$seed" --episodes 100 --json |
        sed -E 's/.*"eval_return_mean":([^,]*).*/\1/'
done | tee "$dir/ours_100.txt"
python3 bench/iqm.py <"$dir/ours_100.txt"
