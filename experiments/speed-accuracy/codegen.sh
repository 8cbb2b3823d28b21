#!/bin/sh
# codegen.sh RESULTS WORK EVAL_POLY: the model pairs of speedups.csv (the
# cheapest dense and sparse model at equal accuracy) timed again with their
# polynomials alone, by the built-in evaluator and as generated C (rtf model
# codegen, compiled by `EVAL_POLY --codegen`, i.e. bench/eval_poly, at its
# fastest build), as CSV on stdout. The models are the sweeps' own
# (WORK/LENS/models/NNN.json, NNN the row of LENS.sweep.csv). A pair that
# meets several criteria is timed once.
set -e
res=$1
work=$2
bench=$3
echo "# raytransfer speed-accuracy experiment: the pairs of speedups.csv, polynomials only (no ray-pass,"
echo "# rotation or direction), ns per ray on 20,000 rays, best of 40 alternating passes (bench/eval_poly --codegen)"
echo "lens,dense,sparse,builtin_dense_ns,builtin_sparse_ns,builtin_dense_over_sparse,generated_flags,generated_dense_ns,generated_sparse_ns,generated_dense_over_sparse"
grep -v '^#' "$res/speedups.csv" | tail -n +2 | awk -F, '$4 != "" && $7 != "" { print $1 "," $4 "," $7 }' | sort -u |
  while IFS=, read -r lens dense sparse; do
    # row index of a model in the sweep: "dense 7" by degree, "ols 40" by terms
    idx() {
      grep -v '^#' "$res/$lens.sweep.csv" | tail -n +2 | awk -F, -v m="${1% *}" -v k="${1#* }" '
        $1 == m && ((m == "dense" && $2 == k) || (m != "dense" && $3 == k)) { printf "%03d", NR - 1; exit }'
    }
    d=$(idx "$dense")
    s=$(idx "$sparse")
    [ -n "$d" ] && [ -n "$s" ] && [ -f "$work/$lens/models/$d.json" ] && [ -f "$work/$lens/models/$s.json" ] ||
      { echo "codegen.sh: $lens: no model files for $dense / $sparse" >&2; exit 1; }
    "$bench" --codegen "$work/$lens/models/$s.json" "$work/$lens/models/$d.json" | awk -F'  +' \
      -v lens="$lens" -v dense="$dense" -v sparse="$sparse" '
      /^built-in/ { bs = $2; bd = $3 }
      /^generated C/ { f = $1; sub(/^generated C /, "", f); gs = $2; gd = $3 }
      END { if (bs == "" || gs == "") exit 1
            printf "%s,%s,%s,%s,%s,%.3g,%s,%s,%s,%.3g\n", lens, dense, sparse, bd, bs, bd / bs, f, gd, gs, gd / gs }'
  done
