#!/bin/sh
# paper/report.sh MODE: the paper-reproduction section of REPORT.md, on stdout,
# from the CSVs and charts run.sh left in results/ (nothing here computes).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
res=$here/results
csv2md() { # csv2md FILE: a CSV (after its # lines) as a Markdown table
  grep -v '^#' "$1" | awk -F, 'NR == 1 { h = "|"; s = "|"; for (i = 1; i <= NF; i++) { h = h " " $i " |"; s = s " --- |" }
    print h; print s; next } { r = "|"; for (i = 1; i <= NF; i++) r = r " " $i " |"; print r }'
}
cat <<EOF
## Paper reproduction: Figs. 8-11 (experiments/paper)

The paper's evaluation for its six lenses, from the models of the speed-accuracy sweeps (next section)
(the same data sets, recipes and distances). Per lens, the **dense model** is
the degree nearest 8 that the sweep has (ties to the higher degree) and the **sparse model** the
sweep's sparse model with the lowest held-out position RMS. Both are fitted again from the sweep's
data set and traced pupil boundary with the job's recipe but \`--raypass auto\` (rtf fit's and rtf
choose's default; the sweeps keep minimal ellipses): the polynomials are the sweep's (its ops and
position RMS below), the ray-pass function, named in the last column, is auto's choice. The dense fits keep only the
symmetry-allowed terms, and out x, y, dx, dy have only odd total degree: an even degree adds no
term to them, so dense degree 2k is the degree 2k-1 model (same operation count) except where out z
and dz are fitted too (the wide-angle lens's front-surface output).

EOF
csv2md "$res/models.csv"
cat <<EOF

Run time (s, per lens and total; a \`sweep-LENS\` line is a sweep this experiment had to run itself, left out of the total): $(tr '\n' ';' <"$res/times-$mode.txt" | sed 's/;$//; s/;/; /g').
Mode **$mode**: $(grep -m1 'spp' "$res/profiles.csv" | sed 's/.*strip, //; s/;.*//') for the renders, $(grep -m1 'rays per pixel' "$res/esf.csv" | sed 's/.*), //; s/,.*//') for the ESFs.

### Fig. 8: a line through the demo scene

\`rtf render experiments/scenes/demo.pbrt\` through the exact lens (\`--camera-lens\`, full aperture)
and each model (\`--camera-rtf\`), all at the lens's Fig. 10 film distance, on a film strip 400 x 5
pixels whose width is 1.1 times the exact lens's image circle there (so the line shows the circle's
edges); the profile is the mean of the strip's five rows (\`rtf compare --row\`), normalised to the
exact lens's maximum. RMSE of each model's profile against the exact lens's; *noise* is the exact
lens against itself rendered with another seed (the model renders use the exact lens's seed and
share its random numbers as far as their paths agree, so a model can come out below it).

![Fig. 8](paper/results/fig8_profiles.png)

EOF
csv2md "$res/profiles.csv"
for f in "$res"/*.fig8_factors.csv; do
  [ -f "$f" ] || continue
  lens=$(basename "$f" .fig8_factors.csv)
  cat <<EOF

What limits the profile of $lens (\`paper/fig8_factors.sh $mode\`, \`results/$lens.fig8_factors.csv\`): the
dense model fitted again with one factor changed at a time, rendered on the same strip with the same
seed. The ray-pass function decides the profile; the polynomial's accuracy and the output surface do
not show (the scene is 0.3 m and more away, where a pixel of this strip spans about 10 mrad of field), and the
model has no object distance of its own to disagree with the scene's (its rays start on the lens's
surface and go on in air).

EOF
  csv2md "$f"
done
cat <<EOF

### Fig. 9: relative illumination against Zemax

\`rtf relillum\` of the exact lens and of each model, film at the exact lens's paraxial focus for
infinity (\`rtf lens info\` bfl_mm; Zemax's curves match a lens focused at infinity: at the Fig. 10
film distance the exact Double Gauss is 0.091 from Zemax instead of 0.018), grid 256; RMSE against
Zemax from \`--reference\` (at Zemax's heights). The exact trace's own gap to Zemax for the inverse
telephoto and the Cooke (about 0.12) is the unexplained one noted in DESIGN.md §3, not the models'. A model's relative illumination is decided by its ray-pass
function (auto's choice here, the models table's last column) alone, so the dense and the sparse
model of one lens agree.
Petzval: \`petzval-relativeillum-zemax.csv\` and \`petzval-5mminput-relativeillum-zemax.csv\` hold
the same numbers; the second is named for the paper's RTF with 5 mm plane offsets, which do not
change the lens's illumination, and our sweeps use no offsets, so the first is used. Wide angle:
the one Zemax curve there is (\`wideangle200deg-circle-...\`).

![Fig. 9](paper/results/fig9_relillum.png)

EOF
csv2md "$res/relillum.csv"
cat <<EOF

### Fig. 10: edge-spread functions

\`rtf esf\` on axis at the paper's two object distances (from the scene-side vertex) and its film
distance (from the sensor-side vertex); where \`tests/reference/zemax-esf/\` has Zemax's curves
(c1 = first distance, c2 = second) the exact lens is sampled at Zemax's positions
(\`--positions-from\`), and the models always at the exact lens's. RMSE against Zemax (empty: no
Zemax curve) and against the exact lens.

![Fig. 10](paper/results/fig10_esf.png)

EOF
csv2md "$res/esf.csv"
cat <<EOF

### Fig. 11: ESF RMSE against dense degree

Against the exact lens: the sweep's own ESF RMSE (\`esf_rmse_1\`, \`esf_rmse_2\`, common random
numbers); against Zemax (Double Gauss, Petzval, Cooke): every dense model of the sweep through
\`rtf esf --positions-from\` the Zemax file. Only the degrees the $mode sweep fitted appear.

![Fig. 11](paper/results/fig11_esf_rmse_degree.png)

EOF
csv2md "$res/degree.csv"
echo
echo "Headline numbers ($mode):"
echo
# Headline lines, from the tables above.
grep -v '^#' "$res/relillum.csv" | awk -F, 'NR > 1 { printf "- %s: relative-illumination RMSE against Zemax %s (exact lens), %s (models; %s from the exact lens).\n", $1, $4, $5, $7 }'
grep -v '^#' "$res/esf.csv" | awk -F, 'NR > 1 && $4 != "" { printf "- %s at %s mm: ESF RMSE against Zemax %s (exact lens), %s (dense), %s (sparse).\n", $1, $2, $4, $5, $6 }'
