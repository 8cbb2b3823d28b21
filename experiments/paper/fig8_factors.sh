#!/bin/sh
# paper/fig8_factors.sh MODE [LENS]: what limits a lens's Fig. 8 profile
# (default wideangle200deg). After run.sh MODE (which leaves the sweep's data
# set, the film strip and the exact lens's two renders in WORK), the dense
# model of run.sh's recipe (the sweep's dense job) is fitted again with one
# factor changed at a time and rendered on the same strip with the same seed:
#   ray-pass: each ray-pass function (minimalellipse, circles, radial,
#     nnmask) and auto;
#   polynomial: the direction as equal-area (u, v) instead of dx, dy, and the
#     sweep's most accurate sparse job (lowest held-out position RMS);
#   output surface: the rays traced to the plane instead of the front surface,
#     then fitted where they are (rtf fit --output-surface data --no-check)
#     and moved to a sphere about the entrance pupil (rtf fit's default);
# each with the ray-pass function auto chooses, unless the ray-pass is the
# factor. Profile RMSE against the exact lens as run.sh computes it (mean of
# the strip's rows, over the exact lens's maximum), and the seed-to-seed
# noise (the exact lens against itself with seed 2).
# results/LENS.fig8_factors.csv. Environment: RTF, WORK.
set -e
mode=${1:-quick}
lens=${2:-wideangle200deg}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
top=${WORK:-work}
w=$top/paper-$mode/$lens
sw=$top/speed-accuracy-$mode/$lens
res=$here/results
[ -f "$w/exact.pfm" ] && [ -f "$w/strip.pbrt" ] && [ -f "$w/models.txt" ] && [ -f "$sw/rays.bin" ] ||
  { echo "fig8_factors: run paper/run.sh $mode $lens first (no $w/exact.pfm or $sw/rays.bin)" >&2; exit 1; }
[ "$mode" = quick ] && spp=512 || spp=4096
f=$w/factors
mkdir -p "$f"
start=$(date +%s)
data() { grep -v '^#' "$1" | tail -n +2; }
line() { grep "^$lens " "$here/run.sh" | head -1; }
film=$(line | awk '{ print $4 }')
surface=$(line | awk '{ print $5 }')
# run.sh's choice of jobs (its models.txt: lens,dense job,...,sparse job,...)
dj=$(cut -d, -f2 "$w/models.txt")
sj=$(cut -d, -f6 "$w/models.txt")
# recipe JOB RAYPASS: the sweep job's recipe as rtf fit flags (as run.sh)
recipe() {
  sed -n "s/^job $1: //p" "$sw/sweep.conf" | tr ' ' '\n' | awk -F= -v rp="$2" '
    $1 == "raypass" { printf " --raypass %s", rp; next }
    $1 == "output-surface" || $0 == "parity=on" { next }
    $0 == "parity=off" { printf " --no-parity"; next }
    NF == 2 { printf " --%s %s", $1, $2 }'
}
# profile NAME: run.sh's profile RMSE of NAME.pfm against the exact lens
profile() {
  files=""
  k=0
  while [ $k -lt 5 ]; do
    "$rtf" compare "$w/exact.pfm" "$1" --row $k --csv "$f/p.$k.csv" >/dev/null
    files="$files $f/p.$k.csv"
    k=$((k + 1))
  done
  # shellcheck disable=SC2086
  awk -F, -v rows=5 '/^#/ || $1 == "x" { next }
    { i = $1 + 1; a[i] += $2 / rows; v[i] += $3 / rows; if (i > nx) nx = i }
    END { for (i = 1; i <= nx; i++) if (a[i] > top) top = a[i]
          for (i = 1; i <= nx; i++) { d = (a[i] - v[i]) / top; s += d * d }
          printf "%.4g", sqrt(s / nx) }' $files
}
chosen() { grep -o '"raypass": *"[a-z]*"' "$1" | head -1 | sed 's/.*"\([a-z]*\)"$/\1/'; }
# one MODEL-NAME FACTOR WHAT DATA FLAGS...: fit, render, one row
one() {
  name=$1; factor=$2; what=$3; rays=$4; shift 4
  m=$f/$name.json
  # shellcheck disable=SC2068
  [ -f "$m" ] || "$rtf" fit "$rays" $@ -o "$m" 2>"$m.log" || { tail -3 "$m.log" >&2; exit 1; }
  [ -f "$f/$name.pfm" ] || fresh=$((fresh + 1))
  [ -f "$f/$name.pfm" ] || "$rtf" render "$w/strip.pbrt" -o - --spp $spp --film-distance "$film" \
    --camera-rtf "$m" --pfm "$f/$name.pfm" 2>>"$f/render.log"
  train=$(sed -n 's/.*train RMS x \([0-9.e+-]*\) um y \([0-9.e+-]*\) um.*/\1 \2/p' "$m.log" | awk '{ printf "%.3g", sqrt(($1 * $1 + $2 * $2) / 2) }')
  echo "$factor,$what,$(chosen "$m"),$train,$(profile "$f/$name.pfm")" >>"$out"
}
fresh=0; total=9
out=$res/$lens.fig8_factors.csv
{
  echo "# raytransfer paper reproduction, mode $mode: $lens Fig. 8 profile (run.sh's strip, film $film mm, $spp spp, seed 1) with one factor of the dense model (sweep job $dj) changed at a time"
  echo "# data: the sweep's rays.bin ($surface surface) unless said; train_pos_um: RMS of the fit's x and y training RMS; noise: the exact lens against itself, seed 2"
  echo "factor,model,raypass,train_pos_um,profile_rmse"
  echo "noise,exact lens (seed 2),-,-,$(profile "$w/exact2.pfm")"
} >"$out"
base=$(recipe "$dj" auto)
for rp in minimalellipse circles radial nnmask auto; do
  # shellcheck disable=SC2086
  one "d-$rp" ray-pass "dense job $dj with --raypass $rp" "$sw/rays.bin" $(recipe "$dj" $rp)
done
# shellcheck disable=SC2086
one d-ea polynomial "dense job $dj with the equal-area direction" "$sw/rays.bin" $base --direction equal-area
# shellcheck disable=SC2086
one s-auto polynomial "sparse job $sj" "$sw/rays.bin" $(recipe "$sj" auto)
# The same plan traced to the plane (the sweep's plan line in sweep.conf).
plan=$(sed -n 's/^plan: //p' "$sw/sweep.conf")
h=$(echo "$plan" | awk '{ for (i = 1; i < NF; i++) if ($i == "heights") print $(i + 1) }')
r=$(echo "$plan" | awk '{ for (i = 1; i < NF; i++) if ($i == "rings") print $(i + 1) }')
[ -f "$f/plane.bin" ] || "$rtf" trace "$lens" --heights "$h" --rings "$r" --output-surface plane -o "$f/plane.bin" 2>/dev/null
# shellcheck disable=SC2086
one d-plane "output surface" "dense job $dj on plane data kept on the plane" "$f/plane.bin" $base --output-surface data --no-check
# shellcheck disable=SC2086
one d-sphere "output surface" "dense job $dj on plane data moved to a sphere about the pupil" "$f/plane.bin" $base
echo "# $(($(date +%s) - start)) s; $fresh of $total models rendered here, the others' renders reused from WORK" >>"$out"
