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
# RLtools' README's fast build: OpenBLAS, -Ofast, native code.
g++ -std=c++17 -Ofast -march=native -I "$dir/rl-tools/include" -DRL_TOOLS_BACKEND_ENABLE_OPENBLAS \
    bench/rltools/pendulum_td3.cpp -lopenblas -o "$dir/pendulum_td3"

echo "RLtools (seed, final return over 10 episodes, training wall s):"
for seed in $(seq 0 9); do
    OPENBLAS_NUM_THREADS=1 "$dir/pendulum_td3" "$seed"
done

echo "ours (trainer sweep, one run at a time):"
cargo build --release -q -p trainer
out=runs/sweeps/pendulum-td3-tiny
target/release/trainer sweep --spec bench/sweeps/pendulum-td3-tiny.toml --out "$out" --jobs 1 --quiet
target/release/trainer report "$out"
