#!/bin/sh
# run.sh MODE: every experiment, then REPORT.md (`make experiments` = full,
# `make experiments-quick` = quick). Environment: RTF, WORK as the experiments'.
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
start=$(date +%s)
sh "$here/speed-accuracy/run.sh" "$mode"
sh "$here/paper/run.sh" "$mode" # reuses the speed-accuracy sweeps
sh "$here/raypass/run.sh" "$mode"
sh "$here/image-space/run.sh" "$mode"
sh "$here/stability/run.sh" "$mode"
sh "$here/model-choice/run.sh" "$mode"
sh "$here/aspheric/run.sh" "$mode"
total=$(( $(date +%s) - start ))
sh "$here/report.sh" "$mode" "$total"
echo "experiments ($mode): $here/REPORT.md, $total s" >&2
