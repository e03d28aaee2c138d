#!/usr/bin/env bash
# Runs benches and writes each one's table as a book page, docs/src/results/benches/<name>.md,
# headed by its provenance (the command, the git commit, the machine, the date; the bench
# prints its build profile itself), then docs/src/results/benches.md, which includes every
# page there. The pages are the benches' output as printed: nothing is typed by hand.
#
#   bash scripts/bench-pages.sh render fusion        # these benches (default: render fusion meanshift)
#   COUNTERTOP=target/release/countertop bash scripts/bench-pages.sh alexnet   # another binary
#   BENCH_ARGS_alexnet="--archs alexnet_small" bash scripts/bench-pages.sh alexnet
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${COUNTERTOP:-${CARGO_TARGET_DIR:-target}/debug/countertop}"
[ -x "$bin" ] || { echo "bench-pages: $bin not found; build it (cargo build -p countertop-cli) or set COUNTERTOP" >&2; exit 1; }
out=docs/src/results/benches
mkdir -p "$out"
commit="$(git rev-parse --short HEAD)"
git diff --quiet HEAD -- crates plugins || commit="$commit+modified"
cpu="$(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2 | sed 's/^ *//' || echo 'an unknown CPU')"
machine="$cpu, $(nproc) cores, $(uname -s) $(uname -m)"
for name in "${@:-render fusion meanshift}"; do
  for b in $name; do
    var="BENCH_ARGS_$b"
    args="${!var:-}"
    echo "bench-pages: countertop bench $b $args" >&2
    # The 1-minute load average as it starts: above 0 means something else shared the cores.
    load="$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo unknown)"
    table="$("$bin" bench "$b" $args)"
    {
      echo "## \`countertop bench $b${args:+ $args}\`"
      echo
      echo "Provenance: \`countertop bench $b${args:+ $args}\` at git commit $commit on $machine, $(date -u +%Y-%m-%d); the load average when it started: $load."
      echo
      # A blank line before each table that follows a line of text (Markdown needs it).
      echo "$table" | awk '{ if (NR > 1 && prev != "" && prev !~ /^\|/ && $0 ~ /^\|/) print ""; print; prev = $0 }'
    } > "$out/$b.md"
  done
done
{
  echo "# Benches"
  echo
  echo "Each table below is the output of its \`countertop bench\` command, written by"
  echo "\`scripts/bench-pages.sh\` with the command, commit and machine above it; every bench prints"
  echo "its build profile (a dev build's figures are lower for our side: our crates are built at"
  echo "opt-level 1 there, the peers are optimised C and Python wheels). Run the script again to"
  echo "regenerate them; \`countertop bench --help\` lists every bench and its arguments."
  for f in "$out"/*.md; do
    echo
    echo "{{#include benches/$(basename "$f")}}"
  done
} > docs/src/results/benches.md
echo "bench-pages: wrote $(ls "$out"/*.md | wc -l) pages and docs/src/results/benches.md" >&2
