#!/bin/sh
# speed-accuracy/run.sh MODE: dense against sparse for the six paper lenses.
# One `rtf sweep` per lens at the paper's ESF distances and film distance
# (Fig. 10), then results/: each lens's sweep.csv, timings.csv, pareto.csv and
# chart, speedups.csv (at equal position accuracy: the cheapest dense and sparse
# models, their cost against each other and against the exact trace) and the
# all-lens chart of error against operation count. MODE quick: 29,505-ray data
# sets, 500 rays per pixel, few budgets; full: 61,225-ray data sets (25 x 16),
# 2000 rays per pixel, dense 1-16 and four budgets per selector (a sparse fit
# then takes 30-40 s on one shared core; at 117,000 rays it took 60-75 s).
# Environment: RTF (the rtf binary), WORK (sweep folders; default ./work).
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

# At equal accuracy: for each position-RMS threshold, the cheapest dense
# and the cheapest sparse model (by operation count) that reach it.
{
  echo "# raytransfer speed-accuracy experiment, mode $mode; sweep options: $opts"
  echo "# cheapest models (by operations per ray) with output-ray position RMS (held out) <= threshold; ns per ray"
  echo "# from timings.csv (batched, one thread); exact_ns the mean of the exact trace timed beside every model"
  echo "lens,threshold_um,dense,dense_ops,dense_ns,sparse,sparse_ops,sparse_ns,exact_ns,ops_dense_over_sparse,ns_dense_over_sparse,ns_exact_over_sparse"
  for lens in dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg; do
    for thr in 100 10 1; do
      grep -v '^#' "$res/$lens.sweep.csv" | tail -n +2 >"$work/s.txt"
      grep -v '^#' "$res/$lens.timings.csv" | tail -n +2 | cut -d, -f5,6 >"$work/t.txt"
      paste -d, "$work/s.txt" "$work/t.txt" | awk -F, -v lens="$lens" -v thr="$thr" '
        { es += $13; ne++
          if ($6 == "" || $6 + 0 > thr) next
          if ($1 == "dense") { if (dops == "" || $5 + 0 < dops) { dops = $5 + 0; dns = $12; dname = "dense " $2 } }
          else if (sops == "" || $5 + 0 < sops) { sops = $5 + 0; sns = $12; sname = $1 " " $3 } }
        END {
          exact = ne ? sprintf("%.4g", es / ne) : ""
          printf "%s,%s,%s,%s,%s,%s,%s,%s,%s,", lens, thr, dname, dops, dns, sname, sops, sns, exact
          if (dops != "" && sops != "") printf "%.3g,%.3g,%.3g\n", dops / sops, dns / sns, exact / sns
          else print ",," }'
    done
  done
} >"$res/speedups.csv"
( cd "$res" && gnuplot "$here/plot.gp" )
echo "total $(( $(date +%s) - start ))" >>"$work/times.txt"
cp "$work/times.txt" "$res/times-$mode.txt"
rm -f "$work/times.txt"
