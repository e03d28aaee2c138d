#!/usr/bin/env bash
# Runs the 3D proposals on every real dataset the repository measures them on and writes the
# book's real-data results page, docs/src/results/real-data.md: one table of recall at IoU 0.5
# and 0.7 and proposals per frame for every method and dataset, each row naming the command
# that made it, then each run's own results.md under docs/src/results/real-data/<name>/.
# Nothing in the page is typed by hand.
#
#   bash scripts/real-data-pages.sh <apc-vision-toolbox>/data/sample/scene-0000
#
# The Shelf & Tote sample scene is not in the repository (tests/real/shelf_tote holds 3 of its
# 15 views): give the scene folder of a clone of github.com/andyzeng/apc-vision-toolbox at
# de8ac38b93d9a06c1cb3c2d20e94d241bead62e9, or "-" to leave its row out. The built-in
# kitchens' figures are on docs/src/results/table2-small.md, which says how they were made.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${COUNTERTOP:-${CARGO_TARGET_DIR:-target}/debug/countertop}"
[ -x "$bin" ] || { echo "real-data-pages: $bin not found; build it (cargo build -p countertop-cli) or set COUNTERTOP" >&2; exit 1; }
shelf="${1:?usage: real-data-pages.sh SHELF_TOTE_SCENE_DIR (or - to leave it out)}"
out=docs/src/results/real-data
runs="$(mktemp -d)"
commit="$(git rev-parse --short HEAD)"
git diff --quiet HEAD -- crates plugins experiments || commit="$commit+modified"
cpu="$(grep -m1 'model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2 | sed 's/^ *//' || echo 'an unknown CPU')"
machine="$cpu, $(nproc) cores"
mkdir -p "$out"
# name | experiment file | --set dataset.path (empty: the file's own)
jobs=("pcl|experiments/real/pcl.toml|" "pcl_heldout|experiments/real/pcl.toml|tests/real/pcl_heldout"
      "tum_heldout|experiments/real/pcl.toml|tests/real/tum_heldout")
[ "$shelf" != "-" ] && jobs+=("shelf_tote|experiments/real/shelf_tote.toml|$shelf|<apc-vision-toolbox>/data/sample/scene-0000")
rows=()
for j in "${jobs[@]}"; do
  IFS='|' read -r name file path shown <<< "$j"
  # The command as the page shows it: a folder outside the repository by its place in the download.
  cmd="countertop run $file${path:+ --set dataset.path=${shown:-$path}}"
  echo "real-data-pages: $cmd" >&2
  "$bin" run "$file" ${path:+--set "dataset.path=\"$path\""} --out "$runs/$name" --quiet >&2
  mkdir -p "$out/$name"
  cp "$runs/$name/results.md" "$out/$name/results.md"
  rows+=("$name|$cmd|$runs/$name/results.json")
done
python3 - "$commit" "$machine" "${rows[@]}" > docs/src/results/real-data.md <<'PY'
import json, sys
commit, machine, rows = sys.argv[1], sys.argv[2], sys.argv[3:]
print("# Real-data proposals\n")
print("Recall of every ground-truth box by the best proposal of its frame, at IoU 0.5 and 0.7, and")
print("the proposals per frame, for each method on each dataset the repository measures 3D proposals")
print("on. Written by `scripts/real-data-pages.sh`, which ran each command below at git commit")
print(f"{commit} on {machine}; each dataset's own results.md (per object, per scene) follows.\n")
print("| data | command | method | recall @0.5 | recall @0.7 | per frame |")
print("|---|---|---|---|---|---|")
def emit(name, cmd, path):
    r = json.load(open(path))
    for m, rep in sorted(r["proposals"].items()):
        rv = {round(t, 2): v for t, v in rep["recall_vs_iou"]}
        print(f"| {name} | `{cmd}` | {m} | {100 * rv.get(0.5, 0):.1f} | {100 * rv.get(0.7, 0):.1f} | {rep['proposals_per_frame']:.0f} |")
for row in rows:
    name, cmd, path = row.split("|")
    emit(name, cmd, path)
print("\nThe built-in kitchens' figures for the same methods are on [Table 2 with all five")
print("methods](table2-small.md) (`countertop run experiments/paper/table2_proposals.toml`).")
for row in rows:
    name = row.split("|")[0]
    print(f"\n## {name}\n\n{{{{#include real-data/{name}/results.md}}}}")
PY
echo "real-data-pages: wrote docs/src/results/real-data.md" >&2
