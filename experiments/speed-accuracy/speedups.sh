#!/bin/sh
# speedups.sh RESULTS MODE OPTS: at equal accuracy, the cheapest dense and the
# cheapest sparse model of each lens's sweep (RESULTS/LENS.sweep.csv and
# .timings.csv) and how their costs compare, as CSV on stdout. Two criteria:
# output-ray position RMS (held out) at most 100, 10 and 1 um, and the worse of
# the two ESF RMSEs against the exact lens at most 0.05, 0.02 and 1.1 times the
# least any model of the sweep reaches (edge height 1; the ESFs level off where
# the ray-pass function, shared by all models, decides them; the sampling noise
# of one ESF is in LENS.reference.csv). Nothing is fitted or timed here.
set -e
res=$1
mode=$2
opts=$3
echo "# raytransfer speed-accuracy experiment, mode $mode; sweep options: $opts"
echo "# cheapest models (by operations per ray) meeting the criterion: pos = output-ray position RMS (held out, um) <= threshold,"
echo "# esf = max(esf_rmse_1, esf_rmse_2) <= threshold (the last: 1.1 x the least any model of the sweep reaches); ns per ray from timings.csv (batched, one thread); exact_ns the mean"
echo "# of the exact trace timed beside every model"
echo "lens,criterion,threshold,dense,dense_ops,dense_ns,sparse,sparse_ops,sparse_ns,exact_ns,ops_dense_over_sparse,ns_dense_over_sparse,ns_exact_over_sparse"
for lens in dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg; do
  [ -f "$res/$lens.sweep.csv" ] || continue
  floor=$(grep -v '^#' "$res/$lens.sweep.csv" | tail -n +2 | awk -F, '$8 != "" && $9 != "" {
    e = $8 + 0 > $9 + 0 ? $8 + 0 : $9 + 0; if (b == "" || e < b) b = e } END { printf "%.3g", 1.1 * b }')
  for crit in "pos 100" "pos 10" "pos 1" "esf 0.05" "esf 0.02" "esf $floor"; do
    set -- $crit
    grep -v '^#' "$res/$lens.sweep.csv" | tail -n +2 >"$res/.s"
    grep -v '^#' "$res/$lens.timings.csv" | tail -n +2 | cut -d, -f5,6 >"$res/.t"
    paste -d, "$res/.s" "$res/.t" | awk -F, -v lens="$lens" -v crit="$1" -v thr="$2" '
      { es += $13; ne++
        if (crit == "pos") { if ($6 == "" || $6 + 0 > thr) next }
        else { if ($8 == "" || $9 == "" || $8 + 0 > thr || $9 + 0 > thr) next }
        if ($1 == "dense") { if (dops == "" || $5 + 0 < dops) { dops = $5 + 0; dns = $12; dname = "dense " $2 } }
        else if (sops == "" || $5 + 0 < sops) { sops = $5 + 0; sns = $12; sname = $1 " " $3 } }
      END {
        exact = ne ? sprintf("%.4g", es / ne) : ""
        printf "%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,", lens, crit, thr, dname, dops, dns, sname, sops, sns, exact
        if (dops != "" && sops != "") printf "%.3g,%.3g,%.3g\n", dops / sops, dns / sns, exact / sns
        else if (sops != "") printf ",,%.3g\n", exact / sns
        else print ",," }'
  done
done
rm -f "$res/.s" "$res/.t"
