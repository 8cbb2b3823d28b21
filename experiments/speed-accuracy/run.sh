#!/bin/sh
# speed-accuracy/run.sh MODE: dense against sparse for the six paper lenses.
# One `rtf sweep` per lens at the paper's ESF distances and film distance
# (Fig. 10), then results/: each lens's sweep.csv, timings.csv, pareto.csv and
# chart, speedups.csv (at equal position accuracy: the cheapest dense and sparse
# models, their cost against each other and against the exact trace) and the
# all-lens chart of error against operation count. MODE quick: 29,505-ray data
# sets, 500 rays per pixel, few budgets; full: 61,225-ray data sets (25 x 16),
# 10000 rays per pixel (rtf sweep's default), dense 1-16 and four budgets per selector (a sparse fit
# then takes 30-40 s on one shared core; at 117,000 rays it took 60-75 s).
# With EVAL_POLY (bench/eval_poly), codegen.csv: the speedups.csv pairs timed
# again, polynomials only, built-in and as generated C.
# Environment: RTF (the rtf binary), WORK (sweep folders; default ./work),
# EVAL_POLY (optional).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/speed-accuracy-$mode
res=$here/results
mkdir -p "$work" "$res"
if [ "$mode" = quick ]; then
  opts="--quick --dense 1,3,5,7,9 --sparse ols,omp --terms 10,20,40"
else
  # (dense 1-16 as paper/run.sh expects: the paper experiment reuses these sweeps)
  opts="--heights 25 --rings 16 --dense 1-16 --sparse ols,omp --terms 10,20,40,80"
fi
start=$(date +%s)
# lens, the paper's two object distances (mm, from the scene-side vertex), film distance (mm)
while read -r lens dist film surface; do
  t0=$(date +%s)
  # The wide-angle lens's rays end on its front surface (out z and dz fitted),
  # as in the paper: on a plane its steep rays make the map needlessly hard.
  extra=""; [ -n "$surface" ] && extra="--output-surface $surface"
  echo "speed-accuracy: $lens ($mode)" >&2
  # shellcheck disable=SC2086
  "$rtf" sweep "$lens" $opts $extra --distances "$dist" --film-distance "$film" --no-table -o "$work/$lens" 2>"$work/$lens.log" ||
    { tail -5 "$work/$lens.log" >&2; exit 1; }
  for f in sweep.csv timings.csv pareto.csv reference.csv; do cp "$work/$lens/$f" "$res/$lens.$f"; done
  cp "$work/$lens/speed_accuracy.png" "$res/$lens.speed_accuracy.png"
  echo "$lens $(( $(date +%s) - t0 ))" >>"$work/times.txt"
done <<LENSES
dgauss28deg 1000,1200 67.768
inversetelephoto 3000,40 1.195
petzval 3000,3500 18.667
cooke40deg 300,500 51.915
tessar 1267.384,2000 100
wideangle200deg 3000,100 2.010 front
LENSES

# At equal accuracy (position RMS, and ESF RMSE): speedups.sh.
sh "$here/speedups.sh" "$res" "$mode" "$opts" >"$res/speedups.csv"
if [ -n "${EVAL_POLY:-}" ]; then
  echo "speed-accuracy: the pairs as generated C" >&2
  sh "$here/codegen.sh" "$res" "$work" "$EVAL_POLY" >"$res/codegen.csv"
fi
( cd "$res" && gnuplot "$here/plot.gp" )
echo "total $(( $(date +%s) - start ))" >>"$work/times.txt"
cp "$work/times.txt" "$res/times-$mode.txt"
rm -f "$work/times.txt"
