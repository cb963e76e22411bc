#!/usr/bin/env bash
# Freeze the ScanBot packages of a commit for a long run: `scripts/snapshot.sh DIR [COMMIT]`
# extracts every src/<pkg>/<pkg> module tree of COMMIT (default HEAD) into DIR. Runs started
# with `SNAPSHOT=DIR` (scripts/eval_baselines.sh, scripts/tune_frontier.sh) import from DIR
# first and record COMMIT as their code version, so editing the working tree meanwhile cannot
# change what they run.
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:?usage: scripts/snapshot.sh DIR [COMMIT]}
rev=$(git rev-parse --short "${2:-HEAD}")
rm -rf "$dir" && mkdir -p "$dir"
tmp=$(mktemp -d)
git archive "$rev" src | tar -x -C "$tmp"
for d in "$tmp"/src/*/; do
  pkg=$(basename "$d")
  [ -d "$d/$pkg" ] && cp -r "$d/$pkg" "$dir/"
done
rm -rf "$tmp"
echo "$rev" > "$dir/COMMIT"
echo "snapshot of $rev in $dir"
