#!/bin/sh
# cli_vocab.sh: the command-line vocabulary: rtf --help documents the shared
# flags and lists every registered method; each old spelling gives exactly
# what its replacement gives and says what replaces it; a fitted model records
# its recipe; recipe flags are refused by name where they mean nothing.
# Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
# same DESCRIPTION A B: equal once lines naming the command or the run time go
same() {
  grep -v -e '^# command' -e '"seconds"' "$2" >"$dir/sa"; grep -v -e '^# command' -e '"seconds"' "$3" >"$dir/sb"
  if [ -s "$dir/sa" ] && cmp -s "$dir/sa" "$dir/sb"; then pass "$1"; else fail "$1"; diff "$dir/sa" "$dir/sb" | head -5 | sed 's/^/# /'; fi
}
OMP_NUM_THREADS=1
export OMP_NUM_THREADS

check "rtf --help" 0 "$rtf" --help
for word in --output-surface --eval-rays --distances "--tol-position UM" "--tol-direction MRAD" --tol-pixels \
            --rays-per-pixel --ri-grid "--job N" minimalellipse circles nnmask " ols " " omp "; do
  if grep -q -- "$word" "$dir/out"; then pass "rtf --help documents '$word'"; else fail "rtf --help lacks '$word'"; fi
done

# One default each for the ESF and RI sampling: rtf --help, rtf esf, rtf
# relillum and rtf sweep state the same number (all printed from the library).
top_rpp=$(sed -n 's/.*ESF rays per pixel, default \([0-9]*\).*/\1/p' "$dir/out")
top_grid=$(sed -n 's/^ *default \([0-9]*\) \[relillum.*/\1/p' "$dir/out")
esf_rpp=$("$rtf" esf --help | sed -n 's/.*--rays-per-pixel N *default \([0-9]*\).*/\1/p')
ri_grid=$("$rtf" relillum --help | sed -n 's/.*sampling disc (default \([0-9]*\);.*/\1/p')
"$rtf" sweep --help >"$dir/sweep_help"
sweep_rpp=$(sed -n 's/.*ESF rays per pixel (default \([0-9]*\);.*/\1/p' "$dir/sweep_help")
sweep_grid=$(tr -s ' \n' ' ' <"$dir/sweep_help" | sed -n 's/.*relative illumination (default [0-9]*, [0-9]*, \([0-9]*\);.*/\1/p')
assert "one ESF rays-per-pixel default ($top_rpp, esf $esf_rpp, sweep $sweep_rpp)" \
  "[ -n '$top_rpp' ] && [ '$top_rpp' = '$esf_rpp' ] && [ '$top_rpp' = '$sweep_rpp' ]"
assert "one RI grid default ($top_grid, relillum $ri_grid, sweep $sweep_grid)" \
  "[ -n '$top_grid' ] && [ '$top_grid' = '$ri_grid' ] && [ '$top_grid' = '$sweep_grid' ]"

# Old spelling against new, on small jobs.
check "trace, --output-sphere" 0 "$rtf" trace wideangle200deg --heights 2 --rings 1 --output-sphere 20,1 --max-height 0.3 --format text -o "$dir/s1.txt"
grep_err "--output-sphere names its replacement" "old spelling of --output-surface sphere:R\[,C\]"
check "trace, --output-surface sphere:" 0 "$rtf" trace wideangle200deg --heights 2 --rings 1 --output-surface sphere:20,1 --max-height 0.3 --format text -o "$dir/s2.txt"
if [ -s "$dir/err" ]; then fail "the new spelling is quiet"; sed 's/^/# /' "$dir/err"; else pass "the new spelling is quiet"; fi
same "same rays either way" "$dir/s1.txt" "$dir/s2.txt"
check "trace: a bad surface names the flag" 2 "$rtf" trace dgauss28deg --output-surface cone
grep_err "message names flag and value" "--output-surface: 'cone' is not plane, front or sphere"

check "trace a small data set" 0 "$rtf" trace dgauss28deg --heights 6 --rings 4 --format bin -o "$dir/r.bin"
check "fit, --tol" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 20 --max-degree 7 --tol 0.003 -o "$dir/t1.json"
grep_err "--tol names its replacement" "old spelling of --tol-position 1000E --tol-direction 1000E"
check "fit, --tol-position --tol-direction" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 20 --max-degree 7 --tol-position 3 --tol-direction 3 -o "$dir/t2.json"
same "--tol E fits what --tol-position 1000E --tol-direction 1000E fits" "$dir/t1.json" "$dir/t2.json"
if grep -q '"recipe": "sparse=ols max-degree=7 terms=20 tol-position=3 tol-direction=3 holdout-every=5 parity=on raypass=auto raypass-distance=17 output-surface=plane"' "$dir/t2.json"; then
  pass "the model records its recipe"; else fail "recipe in the model"; grep recipe "$dir/t2.json" | sed 's/^/# /'; fi
if grep -q '"method": "sparse-ols"' "$dir/t2.json"; then pass "and the method word older readers know"; else fail "method word"; fi
check "fit: unknown ray-pass" 2 "$rtf" fit "$dir/r.bin" --dense 3 --raypass square -o "$dir/x.json"
grep_err "lists the registered methods" "rtf fit: --raypass: 'square' is not minimalellipse, circles, nnmask, radial or none"
check "fit: the ellipse alias" 0 "$rtf" fit "$dir/r.bin" --dense 3 --raypass ellipse -o "$dir/e.json"
if grep -q '"method": "minimalellipse"' "$dir/e.json"; then pass "the alias writes the canonical name"; else fail "alias"; fi
check "fit: the output surface is the data's" 2 "$rtf" fit "$dir/r.bin" --dense 3 --output-surface front -o "$dir/x.json"
grep_err "refused: a fit reads its surface from the data" "is not auto or data (a fit reads the surface its data end on from the data)"
check "fit: --prune needs a tolerance" 2 "$rtf" fit "$dir/r.bin" --sparse ols --prune 0.5 -o "$dir/x.json"
check "fit: --dense 0" 2 "$rtf" fit "$dir/r.bin" --dense 0 -o "$dir/x.json"
grep_err "names the flag" "rtf fit: --dense: 0 is outside"

check "eval, --rays" 0 "$rtf" eval "$dir/t2.json" --lens dgauss28deg --json --rays 300
cp "$dir/out" "$dir/v1"
grep_err "--rays names its replacement" "old spelling of --eval-rays"
check "eval, --eval-rays" 0 "$rtf" eval "$dir/t2.json" --lens dgauss28deg --json --eval-rays 300
same "same judgement either way" "$dir/v1" "$dir/out"
if grep -q '"rays": 300' "$dir/out"; then pass "300 rays judged"; else fail "rays judged"; fi

check "relillum, --grid" 0 "$rtf" relillum --lens dgauss28deg --points 3 --grid 16 -o "$dir/ri1.csv"
grep_err "--grid names its replacement" "old spelling of --ri-grid"
check "relillum, --ri-grid" 0 "$rtf" relillum --lens dgauss28deg --points 3 --ri-grid 16 -o "$dir/ri2.csv"
same "same curve either way" "$dir/ri1.csv" "$dir/ri2.csv"

check "esf, --object-distance" 0 "$rtf" esf --lens dgauss28deg --object-distance 1000 --half-width-mm 0.02 --rays-per-pixel 64 -o "$dir/e1.csv"
grep_err "--object-distance names its replacement" "old spelling of --distances"
check "esf, --distances" 0 "$rtf" esf --lens dgauss28deg --distances 1000 --half-width-mm 0.02 --rays-per-pixel 64 -o "$dir/e2.csv"
same "same ESF either way" "$dir/e1.csv" "$dir/e2.csv"

# Degrees that parity makes equal are said by sweep as by fit, and not
# without parity (--list-jobs: the data set only, no fit).
check "sweep --list-jobs, dense 3-5" 0 "$rtf" sweep dgauss28deg --dense 3-5 --heights 3 --rings 2 --list-jobs -o "$dir/par"
grep_err "sweep says degree 4 is degree 3 again" "dense degree 4 holds the same terms as the degree below"
check "sweep --list-jobs, --no-parity" 0 "$rtf" sweep dgauss28deg --dense 3-5 --no-parity --heights 3 --rings 2 --list-jobs -o "$dir/nopar"
absent "and says nothing without parity" "$dir/err" "same terms"
finish
