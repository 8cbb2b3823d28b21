#!/bin/sh
# widefield/run.sh MODE: wide fields. Two studies, CSV in results/ (parameters
# and seeds in # lines), charts from plot.gp:
#   1. direction parametrisations on every shipped lens (params.csv): each
#      lens traced on the paper's plan to the output surface chosen for it
#      (rtf trace's default, outsurf.h), fitted dense with the direction as
#      dx, dy (cartesian), stereographic and equal-area (u, v), judged by
#      `rtf eval --lens` on 20,000 new rays; the file's pbrt-v4 view (dx, dy,
#      dz = sign(outdz) sqrt|1 - dx^2 - dy^2|) on the training rays, as rtf fit
#      records it;
#   2. error over field angle (fieldangle.csv, ri.csv) for the 200-degree
#      lens and the fisheye, dense and sparse: every model judged on a held-out
#      data set of 40 field heights (none of them a training height but the
#      first and last), height by height: position and direction error of the
#      rays both pass, pass/fail disagreement; the field angle of a height is
#      the exact chief ray's angle to the axis as it leaves the lens. Relative
#      illumination of each model against the exact lens's (rtf relillum).
#      The three polynomial models take rtf fit's default ray-pass function
#      (auto: its choice in the raypass column); the pass/fail disagreement
#      and relative illumination are decided by the ray-pass function alone,
#      so the equal-area dense model is fitted once more with each ray-pass
#      function (minimal ellipses, circles, radial, the mask).
#      fieldangle_summary.csv: per model, over all heights (RMS pooled over
#      the rays both pass, maxima, first angle whose direction RMS is over
#      0.2 mrad, disagreement over all rays) and its RI RMSE.
# MODE quick: dense degree 9, the two wide lenses in study 1; full: degree 11
# and all seven lenses. run.sh MODE 2 (or 1): that study alone (the other's
# results are left as they are). Environment: RTF (the rtf binary), WORK
# (scratch).
set -e
mode=${1:-quick}
studies=${2:-1 2}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/widefield-$mode
res=$here/results
mkdir -p "$work" "$res"
OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
export OPENBLAS_NUM_THREADS
# Study 1 on 31 heights x 20 rings (117,211 rays): the paper's plan (426,921)
# makes each dense-11 fit four times dearer on a shared 2-core machine and
# changes none of the conclusions. Study 2 fits on the same data sets.
plan1="--heights 31 --rings 20"
if [ "$mode" = quick ]; then
  deg=9
  lenses1="wideangle200deg fisheye10mm"
else
  deg=11
  lenses1="dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg fisheye10mm"
fi
wide="wideangle200deg fisheye10mm"
sparse="--sparse ols --terms 150 --max-degree 15"
eseed=1
start=$(date +%s)

# num KEY FILE: the first number after "KEY" in a JSON file (rms of a stat)
num() { sed -n "s/.*\"$1\": *{\"rms\": *\([^,}]*\), *\"max\": *\([^,}]*\)}.*/\1 \2/p" "$2" | head -1; }

# ---- 1. parametrisations on every lens
case " $studies " in *" 1 "*)
p=$res/params.csv
{
  echo "# widefield study 1: rtf trace LENS $plan1 (default output surface); rtf fit --dense $deg --direction P; rtf eval --lens LENS --json --seed $eseed"
  echo "lens,surface,max_angle_deg,direction,degree,terms_dy,position_um_rms,direction_mrad_rms,direction_mrad_max,train_mrad_rms,train_mrad_max,pbrt_train_mrad_rms,pbrt_train_mrad_max"
} >"$p"
for L in $lenses1; do
  "$rtf" trace "$L" $plan1 -v -o "$work/$L.s1.bin" 2>"$work/$L.s1.trace.log"
  for P in cartesian stereographic equal-area; do
    m=$work/$L.d$deg.$P.json
    "$rtf" fit "$work/$L.s1.bin" --dense $deg --direction $P -o "$m" 2>"$m.log"
    "$rtf" eval "$m" --lens "$L" --json --seed $eseed >"$m.eval"
    amax=$(sed -n 's/.*widest ray \([0-9.]*\) deg.*/\1/p' "$m.log" | head -1)
    surf=$(sed -n 's/.*output surface: \([a-z]*\).*/\1/p' "$m.log" | head -1)
    tdy=$(sed -n 's/.*terms[^;]* dy \([0-9]*\).*/\1/p' "$m.log" | head -1)
    pos=$(num position_um "$m.eval" | cut -d' ' -f1)
    dir=$(num direction_mrad "$m.eval")
    tr_=$(sed -n "s/.*direction (training rays): $P \([0-9.e+-]*\) mrad RMS, \([0-9.e+-]*\) max.*/\1 \2/p" "$m.log")
    pb=$(sed -n 's/.*pbrt-v4 reads them \([0-9.e+-]*\) mrad RMS, \([0-9.e+-]*\) max.*/\1 \2/p' "$m.log")
    echo "$L,$surf,$amax,$P,$deg,$tdy,$pos,$(echo $dir | tr ' ' ','),$(echo $tr_ | tr ' ' ','),$(echo $pb | tr ' ' ',')" >>"$p"
  done
done
;; esac

# ---- 2. over field angle, the two wide lenses
case " $studies " in *" 2 "*)
f=$res/fieldangle.csv
r=$res/ri.csv
sm=$res/fieldangle_summary.csv
{
  echo "# widefield study 2: models of rtf trace LENS $plan1 (front surface) judged on rtf trace LENS --heights 40 --rings 12 --max-height H (H: the training set's), height by height with rtf eval MODEL RAYS --json"
  echo "# raypass: the model's ray-pass function (auto: rtf fit's choice)"
  echo "lens,model,height_mm,field_angle_deg,rays,both_pass,position_um_rms,position_um_max,direction_mrad_rms,direction_mrad_max,disagree,raypass"
} >"$f"
{
  echo "# widefield study 2: rtf relillum --lens LENS and --model MODEL (same film distance, image heights)"
  echo "lens,model,image_height_mm,relative_illumination"
} >"$r"
{
  echo "# widefield study 2 over all heights of fieldangle.csv: RMS pooled over the rays both pass, maxima over the heights, the first field angle (deg) whose direction RMS exceeds 0.2 mrad (empty: none), pass/fail disagreement over all rays; ri_rmse: rtf relillum --model MODEL --reference (the exact lens's curve)"
  echo "lens,model,raypass,terms_max,position_um_rms,position_um_max,direction_mrad_rms,direction_mrad_max,first_angle_over_0.2mrad,disagree,ri_rmse"
} >"$sm"
for L in $wide; do
  [ -f "$work/$L.s1.bin" ] || "$rtf" trace "$L" $plan1 -v -o "$work/$L.s1.bin" 2>"$work/$L.s1.trace.log"
  H=$(sed -n 's/.*over [0-9]* heights to \([0-9.e+-]*\) mm.*/\1/p' "$work/$L.s1.trace.log")
  "$rtf" trace "$L" --heights 40 --rings 12 --max-height "$H" --format text -o "$work/$L.held.txt" 2>/dev/null
  # one file per height: the # lines, the header, that height's rows (the
  # plan line, which counts the rays of all heights, left out)
  rm -rf "$work/$L.h"; mkdir -p "$work/$L.h"
  awk -v d="$work/$L.h" '
    /^# plan:/ { next }
    /^#/ { hdr = hdr $0 "\n"; next }
    /^Count/ { hdr = hdr $0 "\n"; next }
    { if ($3 != y || n == 0) { n++; y = $3; f = sprintf("%s/%03d.txt", d, n); printf "%s", hdr > f;
        a = atan2(sqrt($11 * $11 + $12 * $12), $13) * 45 / atan2(1, 1);
        printf "%03d %s %s\n", n, $3, (NF == 14 ? a : "nan") > (d "/angles") }
      print > f }' "$work/$L.held.txt"
  "$rtf" relillum --lens "$L" -o "$work/$L.ri.csv" 2>/dev/null
  film=$(grep -o 'film[^,]*' "$work/$L.ri.csv" | head -1 || true)
  grep -v '^#' "$work/$L.ri.csv" | tail -n +2 | sed "s/^/$L,exact,/" >>"$r"
  maxh=$(grep -v '^#' "$work/$L.ri.csv" | tail -1 | cut -d, -f1)
  for M in "dense$deg-cartesian:--dense $deg --direction cartesian" "dense$deg-equal-area:--dense $deg --direction equal-area" \
           "ols150-equal-area:$sparse --direction equal-area" \
           "dense$deg-equal-area-minimalellipse:--dense $deg --direction equal-area --raypass minimalellipse" \
           "dense$deg-equal-area-circles:--dense $deg --direction equal-area --raypass circles" \
           "dense$deg-equal-area-radial:--dense $deg --direction equal-area --raypass radial" \
           "dense$deg-equal-area-nnmask:--dense $deg --direction equal-area --raypass nnmask"; do
    name=${M%%:*}; opts=${M#*:}
    m=$work/$L.$name.json
    [ -f "$m" ] || "$rtf" fit "$work/$L.s1.bin" $opts -o "$m" 2>"$m.log"
    rp=$(grep -o '"raypass": *"[a-z]*"' "$m" | head -1 | sed 's/.*"\([a-z]*\)"$/\1/')
    case $opts in *--raypass*) ;; *) rp="auto ($rp)";; esac
    # the most terms any output has (the fit's "terms x N y N ... dz N")
    nt=$(sed -n 's/.*; terms \([^;]*\);.*/\1/p' "$m.log" | head -1 | tr ' ' '\n' | grep '^[0-9][0-9]*$' | sort -n | tail -1)
    while read -r k y a; do
      "$rtf" eval "$m" "$work/$L.h/$k.txt" --json >"$work/$L.h/$k.$name.eval" 2>/dev/null || continue
      e=$work/$L.h/$k.$name.eval
      rays=$(sed -n 's/.*"rays": *\([0-9]*\).*/\1/p' "$e" | head -1)
      bp=$(sed -n 's/.*"both_pass": *\([0-9]*\).*/\1/p' "$e" | head -1)
      fp=$(sed -n 's/.*"fp": *\([0-9]*\).*/\1/p' "$e"); fn=$(sed -n 's/.*"fn": *\([0-9]*\).*/\1/p' "$e")
      pos=$(num position_um "$e"); dir=$(num direction_mrad "$e")
      dis=$(awk -v a="$fp" -v b="$fn" -v n="$rays" 'BEGIN { printf "%.6g", (a + b) / n }')
      echo "$L,$name,$y,$a,$rays,$bp,$(echo $pos | tr ' ' ','),$(echo $dir | tr ' ' ','),$dis,$rp" >>"$f"
    done <"$work/$L.h/angles"
    "$rtf" relillum --model "$m" --max-height "$maxh" -o "$work/$L.$name.ri.csv" \
      --reference "$work/$L.ri.csv" 2>"$work/$L.$name.ri.log" || true
    grep -v '^#' "$work/$L.$name.ri.csv" | tail -n +2 | sed "s/^/$L,$name,/" >>"$r"
    rirmse=$(sed -n 's/.*RMSE against .*: \([0-9.e+-]*\) .*/\1/p' "$work/$L.$name.ri.log" | head -1)
    grep "^$L,$name," "$f" | awk -F, -v L="$L" -v name="$name" -v rp="$rp" -v nt="$nt" -v ri="$rirmse" '
      { n += $5; b += $6; dis += $11 * $5
        if ($6 > 0 && $7 != "nan") { p += $6 * $7 * $7; d += $6 * $9 * $9
          if ($8 > pm) pm = $8; if ($10 > dm) dm = $10; if ($9 > 0.2 && first == "") first = $4 } }
      END { printf "%s,%s,%s,%s,%.3g,%.3g,%.3g,%.3g,%s,%.4f,%s\n", L, name, rp, nt, sqrt(p / b), pm, sqrt(d / b), dm,
              first == "" ? "" : sprintf("%.1f", first), dis / n, ri }' >>"$sm"
  done
done
echo "# $(($(date +%s) - start)) s" >>"$f"
;; esac
( cd "$here" && gnuplot -e "res='results'" plot.gp )
