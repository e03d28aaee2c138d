#!/usr/bin/env bash
# The main job on the built-in benchmark: set up, build (the dev profile, whose dependencies are
# optimised; built with every target so it shares one build, features and all, with the tests),
# run experiments/benchmark.toml.
# Extra arguments go to `countertop run` (e.g. --set clusterer.kind=euclidean, --out DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup.sh
cargo build --locked --workspace --all-targets
"${CARGO_TARGET_DIR:-target}/debug/countertop" run experiments/benchmark.toml "$@"
