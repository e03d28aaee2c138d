#!/usr/bin/env bash
# The main job on the built-in benchmark: set up, build (the dev profile, whose dependencies are
# optimised, shares its build with the tests), run experiments/benchmark.toml.
# Extra arguments go to `countertop run` (e.g. --set clusterer.kind=euclidean, --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo run --locked -p countertop-cli -- run experiments/benchmark.toml "$@"
