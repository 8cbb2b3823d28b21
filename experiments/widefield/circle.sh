#!/bin/sh
# widefield/circle.sh MODE: the paper's Appendix B case. A white world
# (experiments/scenes/white.pbrt: an infinite light, no geometry) rendered
# through the exact wide-angle lens and through models of it, on a square
# film of 512 x 512 pixels whose width is 2.2 times the height out to which
# rtf relillum finds light at the paper's film distance (2.010 mm), a generous
# bound on the image circle; the image circle's radius is
# read off the middle row (rtf compare --csv): half the distance between the
# outermost pixels brighter than half the exact lens's centre value (its
# relative illumination stays near 1 out to the edge, so this is the edge at
# half maximum). Renders and fits already in WORK are reused. The
# models: dense degree 9 on the front surface with the equal-area direction,
# one per ray-pass function (minimal ellipses, circles, radial, the mask) and
# one with --raypass auto (rtf fit's default; its choice is named).
# results/circle.csv.
# MODE quick: 16 spp; full: 64. Environment: RTF, WORK.
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/widefield-circle-$mode
res=$here/results
mkdir -p "$work" "$res"
OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
export OPENBLAS_NUM_THREADS
[ "$mode" = quick ] && spp=16 || spp=64
L=wideangle200deg
film=2.010
px=512
lensdir=$(cd "$here/../../lenses" && pwd)
start=$(date +%s)
data() { grep -v '^#' "$1" | tail -n +2; }
# the exact lens's image circle at this film distance (relillum's last height)
"$rtf" relillum --lens $L --film-distance $film --points 2 --grid 32 -o "$work/circle.csv" 2>/dev/null
radius=$(data "$work/circle.csv" | tail -1 | cut -d, -f1)
width=$(awk -v r="$radius" 'BEGIN { printf "%.6f", 2.2 * r }')
diag=$(awk -v w="$width" 'BEGIN { printf "%.6f", w * sqrt(2) }')
sed -e "s/\"integer xresolution\" [0-9]*/\"integer xresolution\" $px/" \
    -e "s/\"integer yresolution\" [0-9]*/\"integer yresolution\" $px/" \
    -e "s/\"float diagonal\" [0-9.]*/\"float diagonal\" $diag/" \
    -e "s|\"string lensfile\" \"[^\"]*\"|\"string lensfile\" \"$lensdir/$L.json\"|" \
    "$here/../scenes/white.pbrt" >"$work/white.pbrt"
[ -f "$work/rays.bin" ] || "$rtf" trace $L --heights 31 --rings 20 --output-surface front -o "$work/rays.bin" 2>/dev/null
[ -f "$work/exact.pfm" ] || "$rtf" render "$work/white.pbrt" --camera-lens $L --film-distance $film --spp $spp -o - \
  --pfm "$work/exact.pfm" 2>/dev/null
[ -f "$work/exact2.pfm" ] || "$rtf" render "$work/white.pbrt" --camera-lens $L --film-distance $film --spp $spp --seed 2 -o - \
  --pfm "$work/exact2.pfm" 2>/dev/null
# radius_px PROFILE THRESHOLD: half the span of the pixels above the threshold
radius_px() {
  data "$1" | awk -F, -v t="$2" -v col="$3" '$col > t { if (lo == "") lo = $1; hi = $1 }
    END { printf "%.1f", (hi - lo + 1) / 2 }'
}
"$rtf" compare "$work/exact.pfm" "$work/exact2.pfm" --csv "$work/exact.prof.csv" >/dev/null
centre=$(data "$work/exact.prof.csv" | awk -F, -v m=$((px / 2)) '$1 == m { print $2 }')
thr=$(awk -v c="$centre" 'BEGIN { print 0.5 * c }')
rexact=$(radius_px "$work/exact.prof.csv" "$thr" 2)
rnoise=$(radius_px "$work/exact.prof.csv" "$thr" 3)
{
  echo "# widefield circle, mode $mode: white.pbrt, ${px}x$px px over $width mm (2.2 x the height out to which rtf relillum finds light, $radius mm), film $film mm, $spp spp; threshold half the exact centre value"
  echo "model,raypass,radius_px,exact_radius_px,difference_px,profile_rmse"
  echo "exact (seed 2),-,$rnoise,$rexact,$(awk -v a="$rnoise" -v b="$rexact" 'BEGIN { print a - b }'),-"
} >"$res/circle.csv"
for rp in minimalellipse circles radial nnmask auto; do
  m=$work/d9-$rp.json
  [ -f "$m" ] || "$rtf" fit "$work/rays.bin" --dense 9 --direction equal-area --raypass $rp -o "$m" 2>"$m.log"
  chosen=$(grep -o '"raypass": *"[a-z]*"' "$m" | head -1 | sed 's/.*"\([a-z]*\)"$/\1/')
  # auto's model is the chosen function's, fitted the same way: its render too
  [ "$rp" = auto ] && [ ! -f "$work/$rp.pfm" ] && [ -f "$work/$chosen.pfm" ] && cp "$work/$chosen.pfm" "$work/$rp.pfm"
  [ -f "$work/$rp.pfm" ] || "$rtf" render "$work/white.pbrt" --camera-rtf "$m" --film-distance $film --spp $spp \
    -o "$work/$rp.png" --pfm "$work/$rp.pfm" 2>/dev/null
  out=$("$rtf" compare "$work/exact.pfm" "$work/$rp.pfm" --csv "$work/$rp.prof.csv")
  rmse=$(echo "$out" | sed -n 's/.*profile_rmse[^0-9]*\([0-9.e+-]*\).*/\1/p' | head -1)
  r=$(radius_px "$work/$rp.prof.csv" "$thr" 3)
  name=$rp
  [ "$rp" = auto ] && name="auto ($chosen)"
  echo "dense9-equal-area,$name,$r,$rexact,$(awk -v a="$r" -v b="$rexact" 'BEGIN { print a - b }'),$rmse" >>"$res/circle.csv"
done
echo "# $(($(date +%s) - start)) s" >>"$res/circle.csv"
