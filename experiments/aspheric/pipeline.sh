#!/bin/sh
# aspheric/pipeline.sh LENS RESULTS WORK: the single commands of the pipeline on
# LENS at small sizes, with what they print, into RESULTS/LENS.pipeline.txt:
# rtf trace (21 heights x 12 rings), rtf fit (dense degree 7 and OLS 40
# terms), rtf eval --lens on each (5000 held-out rays, seed 1), rtf relillum of
# the lens and of each model against it (11 heights), rtf esf of the lens and
# of the dense model (1 m, field height 1.5 mm, 1.12 um pixels). Wall-clock
# seconds of each step are printed beside it (one machine, one run: only a
# rough guide; speed is compared in the sweep's timings, side by side).
set -e
lens=$1
res=$2
work=$3
rtf=${RTF:-rtf}
mkdir -p "$work"
out=$res/$lens.pipeline.txt
run() {
  t0=$(date +%s.%N)
  echo "\$ $*" | sed "s|$work/||g; s|$rtf|rtf|"
  "$@" 2>&1 | sed "s|$work/||g"
  echo "($(echo "$(date +%s.%N) - $t0" | bc | xargs printf '%.1f') s)"
  echo
}
{
  run "$rtf" trace "$lens" --heights 21 --rings 12 --format bin -o "$work/rays.bin"
  run "$rtf" fit "$work/rays.bin" --dense 7 -o "$work/dense7.json"
  run "$rtf" fit "$work/rays.bin" --sparse ols --terms 40 -o "$work/ols40.json"
  run "$rtf" eval "$work/dense7.json" --lens "$lens" --eval-rays 5000 --seed 1
  run "$rtf" eval "$work/ols40.json" --lens "$lens" --eval-rays 5000 --seed 1
  run "$rtf" relillum --lens "$lens" --points 11 -o "$work/ri_lens.csv"
  run "$rtf" relillum --model "$work/dense7.json" --points 11 --reference "$work/ri_lens.csv" -o "$work/ri_dense7.csv"
  run "$rtf" relillum --model "$work/ols40.json" --points 11 --reference "$work/ri_lens.csv" -o "$work/ri_ols40.csv"
  run "$rtf" esf --lens "$lens" --distances 1000 --field-height 1.5 --pixel-um 1.12 --rays-per-pixel 200 -o "$work/esf_lens.csv"
  run "$rtf" esf --model "$work/dense7.json" --distances 1000 --field-height 1.5 --pixel-um 1.12 --rays-per-pixel 200 -o "$work/esf_dense7.csv"
} >"$out"
