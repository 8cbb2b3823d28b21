#!/bin/sh
# model-choice/report.sh MODE: the REPORT.md part for results/lenses.csv
# (model-choice/lenses.sh); nothing here computes.
here=$(cd "$(dirname "$0")" && pwd)
res=$here/results
[ -f "$res/lenses.csv" ] || exit 0
echo "### Every shipped lens at 2 um pixels (experiments/model-choice/lenses.sh)"
echo
echo "\`rtf choose LENS --sensor-mm W,H --pixel-um 2\` with its defaults (tolerance 0.25 px, ESF at 1 m, \`--raypass"
echo "auto\`), each lens on a 3:2 sensor whose half-diagonal is the image height where the exact lens's"
echo "relative illumination has fallen to 50 % (rounded down to two digits): the well-lit part of its image"
echo "circle. Then dgauss28deg on 36 x 24 mm at 1, 2 and 4 um. \`esf_noise_px\` is how far the ESF shifts the"
echo "verdicts rested on move between seeds, model and lens on the same random numbers (at most a quarter"
echo "of the tolerance, 0.0625 px, by construction); \`esf_rays_per_pixel\` the rays per pixel that took."
echo "\`none\`: no candidate met the tolerance; the row gives the best position RMS and ESF shift reached,"
echo "and the reason rtf choose gave follows the table. Times are wall clock on a machine shared with"
echo "other work."
echo
grep -v '^#' "$res/lenses.csv" | awk -F, 'NR == 1 { h = "|"; s = "|"; for (i = 1; i <= NF; i++) { h = h " " $i " |"; s = s " --- |" }
  print h; print s; next } { r = "|"; for (i = 1; i <= NF; i++) r = r " " $i " |"; print r }'
echo
for f in "$res"/lens-*.stderr.txt; do
  [ -f "$f" ] || continue
  m=$(grep 'no model meets' "$f" | sed 's/^rtf choose: choose: //; s/^rtf choose: //')
  [ -n "$m" ] && echo "- $(basename "$f" .stderr.txt | sed 's/^lens-//'): $m"
done
for f in "$res"/lens-*.txt; do
  case $f in *.stderr.txt) continue ;; esac
  m=$(grep '^note: nothing met' "$f")
  [ -n "$m" ] && echo "- $(basename "$f" .txt | sed 's/^lens-//'): ${m#note: }"
done
[ -f "$res/lenses-times-$1.txt" ] && { echo; echo "Run time: $(sed 's/total //' "$res/lenses-times-$1.txt") s."; }
exit 0
