#!/bin/sh
# widefield/report.sh: the wide-field section of REPORT.md, on stdout, from
# the CSVs and charts run.sh and circle.sh left in results/ (nothing here
# computes; the mode and sizes are read from the CSVs' # lines).
set -e
here=$(cd "$(dirname "$0")" && pwd)
res=$here/results
csv2md() { # csv2md FILE: a CSV (after its # lines) as a Markdown table
  grep -v '^#' "$1" | awk -F, 'NR == 1 { h = "|"; s = "|"; for (i = 1; i <= NF; i++) { h = h " " $i " |"; s = s " --- |" }
    print h; print s; next } { r = "|"; for (i = 1; i <= NF; i++) r = r " " $i " |"; print r }'
}
rows() { grep -v '^#' "$1" | tail -n +2; } # rows FILE: a CSV's rows
deg=$(rows "$res/params.csv" | head -1 | cut -d, -f5)
cat <<EOF
## Wide fields: fisheyes and the 200° lens (experiments/widefield)

Two wide lenses: \`wideangle200deg\` (rays leave up to 85° from the axis on the paper's plan) and
\`fisheye10mm\`, the Muller 16 mm f/4 155.9° fisheye of Smith's *Modern Lens Design* p. 164 as pbrt
ships it scaled to 10 mm (rays up to 77°). Scripts: \`experiments/widefield/run.sh MODE [1|2]\`
(study 1 and 2; full mode: study 2 alone took about 10 min on 2 lightly loaded cores, 58 min when they were shared with other work),
\`circle.sh MODE\` (Appendix B, 9 min);
not part of \`make experiments\`; \`report.sh\` writes this section.

**Output surface.** When the widest passing ray leaves more than 60° from the axis a plane is
not used (\`lib/outsurf.h\`): \`rtf trace\`, \`sweep\` and \`choose\` end the rays on the front lens
surface, \`rtf fit\` carries plane data along their lines to a sphere about the entrance pupil the
data show; each says which. The five ordinary lenses (15-45°) keep their plane. Fisheye traced to
the default plane (paper plan), dense 6: 227 µm held-out position RMS before, 2.53 µm after (sphere
of radius 19.9 mm about the pupil found at −9.95 mm); dense 9: 0.084 µm. On a plane 100 mm out
(kept with \`--output-surface data\`) dense 1, 3 and 5 are off by 17x, 4.5x and 1.2x the field
height and stop (\`RTF_ENOCONV\`, naming \`--output-surface front\`); the ordinary lenses' dense-1
fits leave at most 18 % of the landing spread and 16 % of the field, below the 25 % / 50 % limits.
\`tests/cli_wide.sh\` holds a retrofocus none of the shipped files is (f = 5.6 mm, rays to 71°):
trace and choose put it on its front surface, fit moves its plane data to a sphere, and dense 7
is 0.82 µm (front) and 1.07 µm (sphere) from its exact trace against 25.8 µm kept on the plane.

**Direction parametrisation** (study 1, \`results/params.csv\`): dense $deg on
31 heights x 20 rings, held-out \`rtf eval --lens\` on 20,000 rays, direction RMS / max in mrad.
*cartesian* is the file's dx, dy with pbrt-v4's dz = sign(outdz)·sqrt(|1 − dx² − dy²|), which
raytransfer applies too; the other two fit (u, v) and keep it under the \`raytransfer\` key.

EOF
{
  echo "lens,surface,widest ray (deg),cartesian,stereographic,equal-area"
  rows "$res/params.csv" | awk -F, -v OFS=, '
    { k = $1; if (!(k in s)) { o[++n] = k; s[k] = $2; a[k] = $3 } v[k, $4] = sprintf("%.3g / %.3g", $8, $9) }
    END { for (i = 1; i <= n; i++) { k = o[i]; print k, s[k], a[k], v[k, "cartesian"], v[k, "stereographic"], v[k, "equal-area"] } }'
} >"$res/.params.md.csv"
csv2md "$res/.params.md.csv"
rm -f "$res/.params.md.csv"
cat <<EOF

Equal-area is the one that helps at grazing angles: on the 200° lens it cuts the worst ray about
3.5 times and on the fisheye the RMS about 2 times; on the ordinary lenses it is 0-25 % worse than
cartesian, which therefore stays the default (\`rtf fit --direction equal-area\` selects it).
Stereographic is worse everywhere (its u, v grow as tan(θ/2) and its least squares weights the
axis least). A file with (u, v) stays valid for pbrt-v4: its \`polynomials\` are the direct fit,
whose cost \`rtf fit\` prints and records (training rays, columns \`pbrt_train_mrad_*\` of
params.csv); \`rtf model pbrt\` writes the file without (u, v).

**Over field angle** (study 2, \`results/fieldangle.csv\`, summed up in
\`results/fieldangle_summary.csv\`): the models judged height by height on 40 held-out field
heights (12 rings each, the pupil grid of \`rtf trace\`, so rays crowd the pupil's edge); the angle
is the exact chief ray's as it leaves the lens, up to the last height where any ray passes. The
polynomial models take rtf fit's default ray-pass function (\`auto\`, its choice in brackets); the
equal-area dense model is fitted once more with each ray-pass function, which alone decides the
pass/fail disagreement and the relative illumination (RMSE against the exact lens's curve,
\`rtf relillum --reference\`). Terms: the most any output of the model has.

![error over field angle](widefield/results/fieldangle.png)

EOF
{
  echo "lens,model,ray-pass,terms,position µm RMS / max,direction mrad RMS / max,first angle over 0.2 mrad,pass/fail disagreement,RI RMSE"
  rows "$res/fieldangle_summary.csv" | awk -F, -v OFS=, '{ print $1, $2, $3, $4, $5 " / " $6, $7 " / " $8, ($9 == "" ? "none" : $9 "°"), sprintf("%.2f %%", 100 * $10), $11 }'
} >"$res/.fa.md.csv"
csv2md "$res/.fa.md.csv"
rm -f "$res/.fa.md.csv"
echo
rows "$res/fieldangle_summary.csv" | awk -F, '
  $2 !~ /-(minimalellipse|circles|radial|nnmask)$/ && $4 + 0 <= 200 {
    ok = ($5 <= 1 && $7 <= 0.2) ? "meets" : "misses"
    printf "- %s, %s (%s terms at most per output): %s the position and direction targets (%s µm, %s mrad RMS; ≤ 1 µm, ≤ 0.2 mrad); RI RMSE %s against the exact lens (target ≤ 0.01).\n", $1, $2, $4, ok, $5, $7, $11 }'
rows "$res/fieldangle_summary.csv" | awk -F, '
  $2 ~ /-(minimalellipse|circles|radial|nnmask)$/ { if (!($1 in b) || $11 + 0 < b[$1]) { b[$1] = $11 + 0; m[$1] = $3; d[$1] = $10 } }
  END { for (l in b) printf "- %s: the ray-pass function with the lowest RI RMSE is %s, %.4g (pass/fail disagreement %.2f %%).\n", l, m[l], b[l], 100 * d[l] }'
cat <<EOF

![relative illumination](widefield/results/ri.png)

**Appendix B, the image circle** (\`circle.sh\`, \`results/circle.csv\`): a white world
(\`experiments/scenes/white.pbrt\`) rendered at 512 x 512 px through the exact lens and through
dense-9 equal-area models of the front-surface data with each ray-pass function and with
\`--raypass auto\`; $(sed -n 's/^# widefield circle, mode \([a-z]*\): white.pbrt, \(.*\); threshold.*/mode \1: \2/p' "$res/circle.csv").
Radius of the lit disc on the middle row, at half the exact lens's centre value (the
illumination stays near 1 to the edge, then falls over about 12 px); the row's RMSE (linear units,
the centre being about 0.2) measures the edge of the disc, not its radius.

EOF
csv2md "$res/circle.csv"
echo
rows "$res/circle.csv" | awk -F, '$2 != "-" { d = $5 < 0 ? -$5 : $5
  printf "- %s: image circle radius %s px against the exact %s px: %s (target: within 1 px).\n", $2, $3, $4, d <= 1 ? "within one pixel" : "off by " d " px" }'
echo
