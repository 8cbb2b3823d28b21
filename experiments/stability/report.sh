#!/bin/sh
# stability/report.sh MODE: the stability section of REPORT.md, as Markdown on
# stdout, from what run.sh left in results/ (nothing here computes a fit).
# Charts are named stability/results/*.png (REPORT.md sits in experiments/).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
res=$here/results
lenses=$(for f in "$res"/*.cond.csv; do basename "$f" .cond.csv; done | tr '\n' ' ')
csv2md() { # csv2md: a CSV on stdin (no # lines) as a Markdown table
  awk -F, 'NR == 1 { h = "|"; s = "|"; for (i = 1; i <= NF; i++) { h = h " " $i " |"; s = s " --- |" }
    print h; print s; next } { r = "|"; for (i = 1; i <= NF; i++) r = r " " $i " |"; print r }'
}
data() { grep -v '^#' "$1"; }
t() { sed -n "s/^$1 //p" "$res/times-$mode.txt"; }

echo "## Stability (experiments/stability)"
echo
echo "Where fits and models stop being trustworthy: conditioning of the dense least squares, greedy"
echo "OLS against OMP, rays outside the fitted domain, and small or noisy data sets. Mode **$mode**,"
echo "lenses: $lenses. Run time $(t total) s (conditioning $(t conditioning) s, OLS/OMP $(t ols-omp) s,"
echo "out of domain $(t extrapolation) s, small and noisy data $(t small-noisy) s). Commands and seeds are in"
echo "the \`#\` lines of each CSV in \`stability/results/\`."
echo

echo "### Conditioning against degree"
echo
echo "\`rtf cond DATA --degrees 1-16\` fits every dense degree as \`rtf fit --dense\` does and prints the"
echo "1-norm condition estimate of each least-squares problem (out y with out dy shown), both as the"
echo "solver sees it (columns normalised: what it checks against its limit of 1e14) and with the columns"
echo "as they are. Configurations: raw monomials (\`--scale raw --no-mirror\`), monomials scaled by the"
echo "half-ranges (\`--no-mirror\`), scaled on the mirrored symmetric domain (the default fit) and Legendre"
echo "products (\`--basis legendre\`), each on the symmetry-allowed terms (the default) and on every monomial"
echo "(\`--no-parity\`). Data: \`rtf trace LENS --heights 11 --rings 8\` (the wide-angle lens ending on its"
echo "front surface, as in every study here)."
echo
for lens in $lenses; do
  echo "![$lens conditioning](stability/results/$lens.cond.png)"
  echo
done
echo "Condition estimates of problem y at degrees 8 and 16 (every term: 8 and the top degree run; normalised columns; in brackets the"
echo "estimate with the columns as they are; \`refused\`: the solver refused the fit, with the estimate it had):"
echo
# the every-term study's top degree (quick mode stops below 16)
dall=$(for lens in $lenses; do data "$res/$lens.cond.csv"; done | awk -F, '$2 == "all" && $3 + 0 > d { d = $3 + 0 } END { print d }')
{
  echo "lens,configuration,parity terms deg 8,parity terms deg 16,every term deg 8,every term deg $dall"
  for lens in $lenses; do
    data "$res/$lens.cond.csv" | awk -F, -v lens="$lens" -v dall="$dall" '
      NR > 1 && $4 != "x" && ($3 == 8 || $3 == 16 || ($2 == "all" && $3 == dall)) {
        v[$1 "," $2 "," $3] = sprintf("%s (%s)%s", $7, $8, $10 == "refused" ? " refused" : ($10 == "ok" ? "" : " " $10)) }
      END { n = split("raw scaled mirrored legendre", c, " ")
            for (i = 1; i <= n; i++) printf "%s,%s,%s,%s,%s,%s\n", lens, c[i], v[c[i] ",parity,8"], v[c[i] ",parity,16"],
              v[c[i] ",all,8"], v[c[i] ",all," dall] }'
  done
} | csv2md
echo
for lens in $lenses; do
  data "$res/$lens.cond.csv" | awk -F, -v lens="$lens" '
    NR > 1 && $2 == "parity" && $7 != "" { k = $3 "," $4; v[$1, k] = $7; u[$1, k] = $8; ks[k] = 1 }
    NR > 1 && $10 == "refused" && first[$1 "," $2] == "" { first[$1 "," $2] = $3 }
    NR > 1 && $2 == "all" && $3 + 0 > dall { dall = $3 + 0 }
    END {
      rmax = 0; lmax = 0; lmin = 1e300; umax = 0
      for (k in ks) {
        r = v["raw", k] / v["mirrored", k]; if (r < 1) r = 1 / r; if (r > rmax) rmax = r
        l = v["legendre", k] / v["mirrored", k]; if (l > lmax) lmax = l; if (l < lmin) lmin = l
        x = u["raw", k] / u["mirrored", k]; if (x > umax) umax = x }
      printf "- %s: on the symmetry-allowed terms the solver sees the same problem whatever the scaling and mirroring (normalised estimates of raw, scaled and mirrored monomials differ by at most a factor %.6f over degrees 1-16; column normalisation undoes input scaling, and the parity-allowed terms are all odd or all even under the mirror, so mirroring only doubles the rows); with the columns as they are, raw monomials are up to %.3g times worse. Legendre products give %.3g to %.3g times the monomial estimate (they are orthogonal for a uniform density on the cube, which a pupil is not).", lens, rmax, umax, lmin, lmax
      printf " On every monomial (degrees 1-%d), refused from degree: raw %s, scaled without mirroring %s, mirrored %s, Legendre %s.\n", dall,
        f(first["raw,all"]), f(first["scaled,all"]), f(first["mirrored,all"]), f(first["legendre,all"]) }
    function f(d) { return d == "" ? "never" : d }'
done
echo
ex=$(for lens in $lenses; do data "$res/$lens.cond.csv" | awk -F, '$10 == "refused" { print $0; exit }'; done | head -1)
if [ -n "$ex" ]; then
  echo "A refusal, as \`rtf cond\` (and \`rtf fit\`, whose solver it is) reports it (\`$(echo "$ex" | cut -d, -f1-4 | tr , ' ')\`):"
  echo
  echo "    $(echo "$ex" | cut -d, -f11-)"
  echo
fi

echo "### OLS against OMP on correlated dictionaries"
echo
echo "\`rtf fit DATA --sparse ols|omp --terms K --log FILE\` (dictionary degree 15, parity-allowed terms,"
echo "every 5th field height held out of the selection): the log has every step's training and"
echo "held-out-height RMS. \`final_pos_rms_um\`: the finished model against the exact lens (\`rtf eval --lens\`)."
echo
echo "![OLS against OMP](stability/results/select.png)"
echo
data "$res/select.csv" | csv2md
echo
for lens in $lenses; do
  for m in ols omp; do data "$res/$lens.select-$m.csv" | awk -F, -v m="$m" 'NR > 1 && $2 == "x" { print m "," $3 "," $8 }'; done |
    awk -F, -v lens="$lens" '
      $1 == "ols" { o[$2] = $3 } $1 == "omp" { p[$2] = $3; if ($2 > nmax) nmax = $2 }
      END {
        need = ""; for (k = 1; k <= nmax; k++) if (p[k] != "" && p[k] <= o[20]) { need = k; break }
        worse = 0; for (k = 1; k <= nmax; k++) if (o[k] != "" && p[k] != "" && p[k] > o[k]) worse++
        printf "- %s, out x: OMP is behind OLS at %d of %d steps; at 20 terms its held-out RMS is %.3g um against %.3g um (%.3gx)", lens, worse, nmax, 1e3 * p[20], 1e3 * o[20], p[20] / o[20]
        if (need != "") printf "; OMP needs %d terms to reach what OLS has at 20.\n", need
        else printf "; OMP does not reach what OLS has at 20 within %d terms.\n", nmax }'
done
echo
echo "OMP picks the term most correlated with the residual; in these dictionaries neighbouring"
echo "monomials are nearly parallel, so that term is often one whose useful part the chosen ones"
echo "already explain. OLS scores each term by the residual it would leave after"
echo "orthogonalisation, which is what a term budget wants."
echo

echo "### Rays outside the fitted domain"
echo
echo "A dense degree-8 model of the inner 60 % of the field (\`rtf trace LENS --max-height H\`, H = 0.6 x the"
echo "largest passing height) with each ray-pass function, judged by \`rtf eval MODEL --lens LENS"
echo "--domain-scale S\`: heights over S times the fitted maximum and directions over S times the fitted"
echo "box, so the lens passes many rays the model never saw. \`check on\`: librtf's model applies its domain"
echo "check (the fitted box is in the model file); \`off\` (\`--raypass-only\`): only the ray-pass function"
echo "refuses, as pbrt-v4's raytransfer camera would apply the same file (the fitted box is under librtf's"
echo "own extension key, which pbrt-v4 does not read)."
echo
echo "![out of domain](stability/results/extrapolation.png)"
echo
{
  echo "lens,raypass,S,lens passes %,model passes % (check on / off),disagree % (on / off),outside: rays / lens passes / model passes (on / off),outside error rms / max um (off)"
  data "$res/extrapolation.csv" | awk -F, 'NR > 1 { k = $1 "," $2 "," $3; if (!(k in seen)) { seen[k] = 1; order[++n] = k }
      lp[k] = 100 * $6; mp[k, $4] = 100 * $7; dis[k, $4] = 100 * ($9 + $10) / $5
      out[k] = $13; olp[k] = $14; omp[k, $4] = $15; if ($4 == "off") { ob[k] = $16; orms[k] = $17; omax[k] = $18 } }
    END { for (i = 1; i <= n; i++) { k = order[i]
      printf "%s,%.1f,%.1f / %.1f,%.2f / %.2f,%s / %s / %s / %s,%s\n", k, lp[k], mp[k, "on"], mp[k, "off"], dis[k, "on"], dis[k, "off"],
        out[k], olp[k], omp[k, "on"], omp[k, "off"], (ob[k] > 0 ? sprintf("%.3g / %.3g", orms[k], omax[k]) : "-") } }'
} | csv2md
echo
data "$res/extrapolation.csv" | awk -F, 'NR > 1 { k = $1 " with " $2; if (!(k in seen)) { seen[k] = 1; order[++n] = k }
    if ($4 == "on" && $15 > on[k]) on[k] = $15
    if ($4 == "off" && $15 > off[k]) { off[k] = $15; offS[k] = $3 }
    if ($4 == "off" && $18 > emax[k]) emax[k] = $18
    if ($4 == "off" && $16 > both[k]) both[k] = $16 }
  END { for (i = 1; i <= n; i++) { k = order[i]
    printf "- %s: with the domain check the model passes %d rays outside its domain at any S", k, on[k]
    if (off[k] > 0 && both[k] > 0) printf "; through the ray-pass alone it passes up to %d (S = %s), with position errors up to %.3g um where the lens passes them too.\n", off[k], offS[k], emax[k]
    else if (off[k] > 0) printf "; through the ray-pass alone it passes up to %d (S = %s), all of them rays the lens stops.\n", off[k], offS[k]
    else printf "; through the ray-pass alone none either.\n" } }'
echo
echo "Beyond the fitted heights the minimal ellipses pass nothing (the last sampled height closes the"
echo "table) and the nearest-neighbour mask refuses queries far from every sample, so both refuse through the"
echo "ray-pass, but for a few rays at the margin (counts and errors above). The circle intersections are a model of the apertures, not of"
echo "the samples: they go on past the fitted field, and without the domain check the polynomial is"
echo "evaluated there."
echo

echo "### Small and noisy data"
echo
echo "Dense degree 8 and sparse OLS with 20 terms per output (dictionary degree 15, the default, and 8) on"
echo "shrinking data sets (\`rtf trace LENS --heights H --rings R --angle-factor A\`), judged against the exact"
echo "lens over each model's fitted domain (\`rtf eval --lens\`, 20,000 rays). A failed fit gives its message."
echo
echo "![small data](stability/results/smalldata.png)"
echo
data "$res/smalldata.csv" | cut -d, -f1-4,6- | csv2md
echo
echo "With noise on the outputs (\`rtf trace ... --noise-um SIGMA --seed 7\`: Gaussian, on out x and y of"
echo "every passing ray), judged against the noise-free lens:"
echo
echo "![noisy data](stability/results/noise.png)"
echo
{
  echo "lens,plan (heights x rings),rays,sigma um,dense 8 pos RMS um,OLS 20 pos RMS um"
  data "$res/noise.csv" | awk -F, 'NR > 1 { k = $1 "," $2 "," $3 "," $4; if (!(k in seen)) { seen[k] = 1; order[++n] = k }; v[k, $5] = $6 }
    END { for (i = 1; i <= n; i++) printf "%s,%s,%s\n", order[i], v[order[i], "dense8"], v[order[i], "ols20"] }'
} | csv2md
echo
# "wrong": ten times the error of the same kind of model on the lens's largest
# data set (the first row of each lens and model: rows are by lens, model, plan)
data "$res/smalldata.csv" | awk -F, 'NR > 1 && !(($1, $7) in ref) { ref[$1, $7] = $8 }
  NR > 1 && $9 == "ok" && $8 + 0 > 10 * ref[$1, $7] {
    printf "- **Not refused, yet wrong**: %s, %s heights x %s rings (%s passing rays), %s: the fit succeeded and the model is %.4g um RMS off the lens (the same fit on the largest data set: %.3g um).\n", $1, $2, $3, $6, $7, $8, ref[$1, $7] }'
data "$res/noise.csv" | awk -F, 'NR > 1 && $5 == "dense8" && $6 != "" { k = $1 ", " $3 " rays"; if ($4 + 0 >= smax[k]) { smax[k] = $4 + 0; e[k] = $6 } ; if (!(k in seen)) { seen[k] = 1; order[++n] = k } }
  END { for (i = 1; i <= n; i++) { k = order[i]; printf "- Dense 8, %s: at sigma %g um the model is %.3g um off the lens, %.2f times the noise on a single ray.\n", k, smax[k], e[k], e[k] / smax[k] } }'
data "$res/smalldata.csv" | awk -F, 'NR > 1 && $9 != "ok" { n++ } END { printf "- %d fits of the small-data study were refused with a message.\n", n }'
echo
echo "Too few rays for the terms is refused before any solve (\`N terms but only M samples: the dictionary is"
echo "larger than the data\`); a sparse selection needs at least as many training rows as its whole"
echo "dictionary, not its budget, because it compresses the dictionary by one QR first. Rays at few field"
echo "heights give a rank-deficient problem that the condition limit refuses, and a sparse dictionary of"
echo "a higher degree in y than the training heights determine (m heights give at most 2m values of y once"
echo "mirrored) is refused with the degree that would do (\`fit: N training field heights ...\`). What no"
echo "check catches is a fit within that limit on few heights that still interpolates badly between them"
echo "(the rows marked \"not refused, yet wrong\"): only an error on held-out heights or against the lens"
echo "shows it."
echo
