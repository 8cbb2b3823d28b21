#!/bin/sh
# aspheric/run.sh MODE: aspheric lenses through the pipeline: raytransfer's
# even-asphere test design lenses/phone-asph-test (LENSES overrides the list)
# and, through pipeline.sh, the published odd-asphere phone lens
# lenses/us7535658. Per lens one `rtf sweep` (dense and sparse OLS models, their operation
# counts, held-out error, ESF and relative-illumination RMSE, and the batched
# ns per ray of every model beside the exact trace's, timed in the same
# process), and bench/asphere (the exact trace of the aspheric lens against its
# spherical twin). MODE quick: --quick data set (21 heights x 12 rings), dense
# 1-9 odd, OLS 10/20/40 terms; full: 25 x 16 rays, dense 1-13 odd, OLS
# 10/20/40/80. Environment: RTF (the rtf binary), BENCH_ASPHERE (the bench
# binary; optional), WORK (default ./work), LENSES.
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/aspheric-$mode
res=$here/results
mkdir -p "$work" "$res"
# bench/asphere next to the rtf binary's build tree when it was built (make bench).
[ -z "${BENCH_ASPHERE:-}" ] && [ -x "$(dirname "$rtf")/../bench/asphere" ] &&
  BENCH_ASPHERE=$(dirname "$rtf")/../bench/asphere
for lens in ${LENSES:-phone-asph-test}; do
if [ "$mode" = quick ]; then
  opts="--quick --dense 1,3,5,7,9 --sparse ols --terms 10,20,40"
else
  opts="--heights 25 --rings 16 --dense 1,3,5,7,9,11,13 --sparse ols --terms 10,20,40,80"
fi
t0=$(date +%s)
# Objects at 1 m and 3 m from the scene-side vertex, film focused at 1 m.
# shellcheck disable=SC2086
"$rtf" sweep "$lens" $opts --distances 1000,3000 --no-table -o "$work/$lens" 2>"$work/$lens.log" ||
  { tail -5 "$work/$lens.log" >&2; exit 1; }
for f in sweep.csv timings.csv pareto.csv; do cp "$work/$lens/$f" "$res/$lens.$f"; done
cp "$work/$lens/speed_accuracy.png" "$res/$lens.speed_accuracy.png"
echo "$mode $(( $(date +%s) - t0 ))" >"$res/$lens.times.txt"
# rtf choose (a smaller data set than the default; dictionary degree 13 for
# its 17 heights), at 2 px and at 0.25 px. phone-asph-test: a 4.3 x 3.2 mm
# sensor of 4 um pixels; us7535658 (image height 3.5 mm): a 4.8 x 3.6 mm
# sensor (6.0 mm diagonal, inside its 7 mm image circle) of 1.12 um pixels,
# a typical phone pitch.
case $lens in
us7535658) sensor="--sensor-mm 4.8,3.6 --pixel-um 1.12" ;;
*) sensor="--sensor-mm 4.3,3.2 --pixel-um 4" ;;
esac
copts="$sensor --heights 17 --rings 12 --rays-per-pixel 1000 --esf-points 41 --eval-rays 5000 --max-dense 12 --max-degree 13 --terms 10,20,40,80"
{
  echo "# rtf choose $lens $copts --tolerance 2 -o $lens.chosen.json"
  # shellcheck disable=SC2086
  "$rtf" choose "$lens" $copts --tolerance 2 -o "$work/$lens.chosen.json" 2>"$work/$lens.choose.log" |
    sed "s|$work/||g"
  echo "# the same with the default --tolerance 0.25:"
  # shellcheck disable=SC2086
  "$rtf" choose "$lens" $copts -o "$work/$lens.chosen-strict.json" 2>&1 >/dev/null | grep 'no model meets' |
    sed 's/^rtf choose: //' || true
} >"$res/$lens.choose.txt"
# (a lens whose aspheres have no spherical twin, a sphere of the vertex
# curvature not reaching the clear aperture, has no such comparison: said
# on stderr, no file)
if [ -n "${BENCH_ASPHERE:-}" ]; then
  "$BENCH_ASPHERE" "$lens" >"$work/$lens.bench-asphere.txt" 2>"$work/$lens.bench-asphere.log" &&
    cp "$work/$lens.bench-asphere.txt" "$res/$lens.bench-asphere.txt" ||
    { echo "aspheric: $lens: no bench/asphere comparison: $(cat "$work/$lens.bench-asphere.log")" >&2
      rm -f "$res/$lens.bench-asphere.txt"; }
fi
done
# The single commands, at small sizes, on the published lens. Its sweep is not
# run here yet (rtf sweep runs on it since its ESF rays aim at the part of the
# input disc the axial beam uses, which is ~3e-4 of this lens's 3.4 mm rear
# disc), nor its rtf choose (which runs on it too).
RTF=$rtf sh "$here/pipeline.sh" us7535658 "$res" "$work/us7535658-pipeline"
