#!/bin/sh
# demo.sh: the first thing to run (`make demo`): a quick speed-accuracy sweep of
# the Double Gauss lens (dense degrees 2-9, sparse OLS and OMP models of 10-40
# terms per output, minimal-ellipse ray-pass), a table of the models, the
# charts, and the demo scene rendered through the exact lens and the most
# accurate sparse model side by side. A few minutes on 2 cores.
# Usage: experiments/demo.sh [OUTDIR]   (RTF names the rtf binary; default tools/rtf)
set -e
rtf=${RTF:-tools/rtf}
srcdir=${srcdir:-$(dirname "$0")/..}
out=${1:-demo-out}
start=$(date +%s)
echo "raytransfer demo: sweeping dgauss28deg into $out/ (progress below, table at the end)" >&2
# Quick settings: a 29,505-ray data set (21 field heights x 12 pupil rings),
# ESF at 500 rays per pixel, the paper's object distances 1 m and 1.2 m.
set -- dgauss28deg --quick --dense 2,3,5,7,9 --sparse ols,omp --terms 10,20,40 \
  --raypass minimalellipse --distances 1000,1200
# A folder left by an older demo (other parameters, or an older way of
# measuring) is started afresh; an interrupted demo of this one resumes.
if [ -d "$out" ] && ! "$rtf" sweep "$@" -o "$out" --list-jobs >/dev/null 2>"$out.err"; then
  if grep -q 'other parameters' "$out.err"; then rm -rf "$out"; else cat "$out.err" >&2; exit 1; fi
fi
rm -f "$out.err"
"$rtf" sweep "$@" --render "$srcdir/experiments/scenes/demo.pbrt" -o "$out" >"$out.table.txt" || {
  cat "$out.table.txt"; exit 1; }
mv "$out.table.txt" "$out/table.txt"
end=$(date +%s)
echo
echo "Models of dgauss28deg (ns per ray: batched, one thread; the exact row is the batched exact trace,"
echo "rtf_tracer_trace_batch, timed on the same rays beside each model, its median; ESF RMSE on axis at"
echo "1 m and 1.2 m, film focused at 1 m; RI = relative illumination; errors against the exact lens):"
echo
cat "$out/table.txt"
# Against the batched exact trace (the table's last row), timed beside every model.
awk '$1 == "exact" { ex = $6 } $1 != "method" && $1 != "exact" && $6 + 0 > 0 {
    if (fast == "" || $6 + 0 < fast) { fast = $6 + 0; fm = $1 " " ($1 == "dense" ? $2 : $3) }
    if ($7 != "" && (acc == "" || $7 + 0 < acc)) { acc = $7 + 0; an = $6 + 0; am = $1 " " ($1 == "dense" ? $2 : $3) } }
  function ratio(r) { return r >= 1 ? sprintf("%.3gx faster", r) : sprintf("%.3gx slower", 1 / r) }
  END { if (ex > 0 && fast > 0)
    printf "\nAgainst the batched exact trace (%s ns per ray): the fastest model (%s) is %s, the most accurate (%s, %s um) %s.\n", ex, fm, ratio(ex / fast), am, acc, ratio(ex / an) }' "$out/table.txt"
echo
echo "Sampling noise of one ESF (exact lens against itself, another seed; the models share the exact lens's rays, so most of it cancels in the RMSE): $(sed -n 's/.*another seed: //p' "$out/reference.csv")"
echo "Files:"
echo "  $out/sweep.csv, $out/timings.csv, $out/pareto.csv   the numbers"
echo "  $out/speed_accuracy.png                             error against ns per ray, Pareto front, exact trace"
echo "  $out/error_vs_degree.png, $out/error_vs_terms.png"
echo "  $out/render.png                                     exact | sparse RTF | 4 x difference (demo scene, preview)"
echo "  $out/models/*.json                                  the models (pbrt-v4 raytransfer JSON)"
echo "Done in $((end - start)) s."
