#!/bin/sh
# image-space/run.sh MODE: image-space error against polynomial cost, the chart
# the ray-pass plateau showed in. One `rtf sweep` of dgauss28deg with dense
# degrees (quick 3-11 odd, full 3-15 odd) and two ray-pass functions, each
# fitted to the boundary the sweep bisects through the lens: minimal ellipses
# (the old default) and radial. results/image-space.csv: per model, operations
# per ray, ESF RMSE against the exact lens at both paper distances divided by
# the exact ESF's own seed-to-seed RMSE (1 = the sampling noise), and the
# relative-illumination RMSE against the exact lens. Environment: RTF (the rtf
# binary), WORK (sweep folder; default ./work).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/image-space-$mode
res=$here/results
mkdir -p "$work" "$res"
if [ "$mode" = quick ]; then opts="--quick --dense 3,5,7,9,11"; else opts="--heights 25 --rings 16 --dense 3,5,7,9,11,13,15"; fi
start=$(date +%s)
# shellcheck disable=SC2086
"$rtf" sweep dgauss28deg $opts --raypass minimalellipse,radial --distances 1000,1200 --film-distance 67.768 \
  --no-table --no-plot -o "$work/sweep" 2>"$work/sweep.log" || { tail -5 "$work/sweep.log" >&2; exit 1; }
noise=$(sed -n 's/.*esf_noise = RMSE of the exact ESF against itself with another seed: \([0-9.e-]*\) \([0-9.e-]*\).*/\1 \2/p' \
  "$work/sweep/reference.csv")
set -- $noise
out=$res/image-space.csv
{
  echo "# raytransfer image-space experiment, mode $mode: rtf sweep dgauss28deg $opts --raypass minimalellipse,radial --distances 1000,1200 --film-distance 67.768"
  echo "# esf_noise (exact ESF against itself, another seed): $1 at 1000 mm, $2 at 1200 mm; esf_rel = esf_rmse / esf_noise"
  echo "method,degree,raypass,ops_per_ray,pos_rms_um,esf_rel_1,esf_rel_2,ri_rmse"
  grep -v '^#' "$work/sweep/sweep.csv" | tail -n +2 | awk -F, -v n1="$1" -v n2="$2" \
    '{ printf "%s,%s,%s,%s,%s,%.4g,%.4g,%s\n", $1, $2, $4, $5, $6, $8 / n1, $9 / n2, $10 }'
} >"$out"
( cd "$res" && gnuplot "$here/plot.gp" )
echo "total $(( $(date +%s) - start ))" >"$res/times-$mode.txt"
