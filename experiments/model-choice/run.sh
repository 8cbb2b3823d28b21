#!/bin/sh
# model-choice/run.sh MODE: the model sized to the scene. `rtf choose` for three
# sensors (1.0 um phone pixels on a 6.4 x 4.8 mm sensor, 4 um on APS-C
# 23.5 x 15.6 mm, 8 um on full frame 36 x 24 mm) on two lenses, tolerance
# 0.25 px, ESF at 1 m with the film focused there. results/choice.csv: what was
# chosen, its cost and errors, or how close the best candidate came.
# The pupil is sampled on the paper's 30 rings: the minimal ellipses enclose the
# sampled passing rays, so a coarser grid shrinks them and moves the ESF's 10 %
# and 90 % points by more than a pixel of these sizes. MODE quick: 11 heights
# (92,081 rays), 1000 rays per pixel, dense degrees up to 15, budgets 20,40,80;
# full: the same data set, 2000 rays per pixel, dense up to 15, budgets 10-80.
# Then results/pixels.csv: one full-frame sensor at pixels of 2-32 um.
# Environment: RTF (the rtf binary), WORK (scratch; default ./work).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/model-choice-$mode
res=$here/results
mkdir -p "$work" "$res"
# Both the minimal ellipses and the circle intersections are tried (the
# ellipses' ESF shift limits the smallest pixels; see the ray-pass experiment).
if [ "$mode" = quick ]; then
  opts="--heights 11 --rings 30 --rays-per-pixel 1000 --max-dense 15 --terms 20,40,80 --raypass minimalellipse,circles"
else
  opts="--heights 11 --rings 30 --rays-per-pixel 2000 --max-dense 15 --terms 10,20,40,80 --raypass minimalellipse,circles"
fi
start=$(date +%s)
out=$res/choice.csv
{
  echo "# raytransfer model-choice experiment, mode $mode: rtf choose LENS --sensor-mm W,H --pixel-um P --tol-pixels 0.25 --distances 1000 $opts"
  echo "# seed 1; chosen = cheapest model (operations per ray) with output-ray position RMS (held out) and 10/50/90 % ESF point shifts (on axis and at 0.7 of the half-diagonal) <= 0.25 px"
  echo "lens,sensor_w_mm,sensor_h_mm,pixel_um,chosen,ops_per_ray,position_px,esf_shift_px,candidates,seconds"
} >"$out"
# choose LENS W,H P OPTS CSV TAG: one `rtf choose`, one row of CSV (TAG names its logs)
choose() {
  t0=$(date +%s)
  echo "model-choice: $1, sensor $2 mm, $3 um pixels ($mode)" >&2
  # shellcheck disable=SC2086
  if "$rtf" choose "$1" --sensor-mm "$2" --pixel-um "$3" --tol-pixels 0.25 --distances 1000 $4 \
      -o "$work/$1-$3um.json" >"$work/out.txt" 2>"$work/err.txt"; then
    label=$(sed -n 's/^chose .*(\(.*\)): .*/\1/p' "$work/out.txt" |
      awk -F, '{ if ($1 == "dense") print "dense degree " $2 " / " $4; else print $1 " " $3 " terms / " $4 }')
    row=$(grep ' chosen$' "$work/out.txt")
    ops=$(echo "$row" | awk '{print $2}'); lp=$(echo "$row" | awk '{print $3}'); es=$(echo "$row" | awk '{print $4}')
    ncand=$(grep -c -e ' chosen$' -e ' too coarse$' -e ' meets, dearer$' "$work/out.txt")
  elif grep -q 'no model meets' "$work/err.txt"; then
    label="none"; ops=""
    lp=$(sed -n 's/.*best [a-z]* RMS was \([^ ]*\) px.*/\1/p' "$work/err.txt")
    es=$(sed -n 's/.*best ESF point shift \([^ ]*\) px.*/\1/p' "$work/err.txt")
    ncand=$(grep -c '^rtf choose:   ' "$work/err.txt")
  else
    cat "$work/err.txt" >&2; exit 1
  fi
  name=$1-$3um; [ "$6" = sensor ] || name=$6-$name
  cp "$work/out.txt" "$res/$name.txt" 2>/dev/null || true
  grep '^rtf choose: ' "$work/err.txt" | grep -v '^rtf choose:   ' >"$res/$name.log" || true
  echo "$1,$2,$3,$label,$ops,$lp,$es,$ncand,$(( $(date +%s) - t0 ))" >>"$5"
}
for lens in dgauss28deg tessar; do
  for sensor in "6.4,4.8 1.0" "23.5,15.6 4" "36,24 8"; do
    set -- $sensor
    choose "$lens" "$1" "$2" "$opts" "$out" sensor
  done
done
# One sensor, pixels from 2 to 32 um: the same field to cover, a tolerance
# growing with the pixel, and finer budgets, so that the cost of the chosen
# model follows the pixel (larger pixels, cheaper models).
px=$res/pixels.csv
popts="--heights 11 --rings 30 --rays-per-pixel $([ "$mode" = quick ] && echo 1000 || echo 2000) --max-dense 11 --terms 5,10,15,20,25,30,40,60 --raypass minimalellipse,circles"
{
  echo "# raytransfer model-choice experiment, mode $mode: rtf choose dgauss28deg --sensor-mm 36,24 --pixel-um P --tol-pixels 0.25 --distances 1000 $popts"
  echo "# seed 1; the same sensor at pixel pitches 2-32 um; chosen as in choice.csv"
  echo "lens,sensor_w_mm,sensor_h_mm,pixel_um,chosen,ops_per_ray,position_px,esf_shift_px,candidates,seconds"
} >"$px"
for p in 2 4 8 16 32; do choose dgauss28deg 36,24 "$p" "$popts" "$px" pixels; done
( cd "$res" && gnuplot "$here/plot.gp" )
# Every shipped lens at 2 um, and dgauss28deg 36 x 24 at 1, 2, 4 um (lenses.sh;
# about 40 min on 2 shared cores, so in full mode only: quick keeps the table
# the last full run left; NO_LENSES=1 skips it, when lenses.sh ran apart).
if [ "$mode" = full ] && [ -z "${NO_LENSES:-}" ]; then RTF=$rtf WORK=${WORK:-work} sh "$here/lenses.sh" "$mode"; fi
echo "total $(( $(date +%s) - start ))" >"$res/times-$mode.txt"
