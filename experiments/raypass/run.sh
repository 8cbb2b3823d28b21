#!/bin/sh
# raypass/run.sh MODE: which ray-pass function, per lens. One `rtf sweep` per
# lens with one dense polynomial (degree 9 quick, 11 full: accurate enough that
# the ray-pass decides the errors) and the three ray-pass methods, at the paper's
# distances and film distance. results/raypass.csv: ESF RMSE, relative-
# illumination RMSE, size and cost per method, the pass/fail confusion against
# the exact lens (rtf eval on new random rays over the fitted domain: false
# passes, false fails, misclassified percentage), and the recommendation
# (lowest relative-illumination RMSE; it is what the ray-pass alone decides).
# Every function is fitted to the pupil boundary the sweep bisects through the
# lens (rays.bin.boundary); auto's row names the function it chose.
# Environment: RTF (the rtf binary), WORK (sweep folders; default ./work).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/raypass-$mode
res=$here/results
mkdir -p "$work" "$res"
if [ "$mode" = quick ]; then opts="--quick --dense 9"; evalrays=5000; else opts="--heights 25 --rings 16 --dense 11"; evalrays=40000; fi
start=$(date +%s)
out=$res/raypass.csv
{
  echo "# raytransfer ray-pass experiment, mode $mode: rtf sweep LENS $opts --raypass minimalellipse,circles,nnmask,radial,auto --distances D1,D2 --film-distance F"
  echo "# seed 1; ns_per_ray wall clock (batched, one thread); recommended = lowest ri_rmse"
  echo "# false_pass, false_fail, misclassified_pct: rtf eval MODEL --lens LENS --eval-rays $evalrays --seed 1 (rays uniform over the fitted domain)"
  echo "lens,raypass,esf_rmse_1,esf_rmse_2,ri_rmse,size_bytes,ns_per_ray,false_pass,false_fail,misclassified_pct,recommended"
} >"$out"
while read -r lens dist film; do
  echo "raypass: $lens ($mode)" >&2
  # shellcheck disable=SC2086
  "$rtf" sweep "$lens" $opts --raypass minimalellipse,circles,nnmask,radial,auto --distances "$dist" \
    --film-distance "$film" --no-table --no-plot -o "$work/$lens" 2>"$work/$lens.log" ||
    { tail -5 "$work/$lens.log" >&2; exit 1; }
  cp "$work/$lens/sweep.csv" "$res/$lens.sweep.csv"
  cp "$work/$lens/timings.csv" "$res/$lens.timings.csv"
  grep -v '^#' "$work/$lens/sweep.csv" | tail -n +2 >"$work/s.txt"
  grep -v '^#' "$work/$lens/timings.csv" | tail -n +2 | cut -d, -f5 >"$work/t.txt"
  # Pass/fail confusion of each model (models/NNN.json in job order, the rows'
  # order), matched to its row by the ray-pass method the model file names.
  : >"$work/c.txt"
  for mf in "$work/$lens"/models/*.json; do
    rp=$("$rtf" model info "$mf" --json | sed -n 's/.*"raypass": "\([a-z]*\)".*/\1/p' | head -1)
    # auto's model names the function it chose; the row says auto
    "$rtf" eval "$mf" --lens "$lens" --eval-rays "$evalrays" --seed 1 --json >"$work/e.json"
    conf=$(tr -d ' \n' <"$work/e.json" | sed -n 's/.*"confusion":{"tp":\([0-9]*\),"fp":\([0-9]*\),"fn":\([0-9]*\),"tn":\([0-9]*\)}.*/\1 \2 \3 \4/p')
    echo "$rp $conf" >>"$work/c.txt"
  done
  paste -d, "$work/s.txt" "$work/t.txt" | awk -F, -v lens="$lens" -v cf="$work/c.txt" '
    BEGIN { while ((getline l < cf) > 0) { split(l, f, " "); tot = f[2] + f[3] + f[4] + f[5]; m++
              chose[m] = f[1]; fp[m] = f[3]; fn[m] = f[4]; mis[m] = tot ? sprintf("%.3g", 100 * (f[3] + f[4]) / tot) : "" } }
    { n++; rp[n] = $4; e1[n] = $8; e2[n] = $9; ri[n] = $10; sz[n] = $11; ns[n] = $12
      if (best == "" || $10 + 0 < ri[best] + 0) best = n }
    END { for (i = 1; i <= n; i++)
            printf "%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s\n", lens, rp[i] == "auto" ? "auto:" chose[i] : rp[i], e1[i], e2[i],
                   ri[i], sz[i], ns[i], fp[i], fn[i], mis[i], i == best ? "yes" : "" }' >>"$out"
done <<LENSES
dgauss28deg 1000,1200 67.768
inversetelephoto 3000,40 1.195
petzval 3000,3500 18.667
cooke40deg 300,500 51.915
tessar 1267.384,2000 100
wideangle200deg 3000,100 2.010
LENSES
( cd "$res" && gnuplot "$here/plot.gp" )
echo "total $(( $(date +%s) - start ))" >"$res/times-$mode.txt"
