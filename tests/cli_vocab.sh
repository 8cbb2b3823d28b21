#!/bin/sh
# cli_vocab.sh: the command-line vocabulary: rtf --help documents the shared
# flags and lists every registered method; each old spelling gives exactly
# what its replacement gives and says what replaces it; a fitted model records
# its recipe; recipe flags are refused by name where they mean nothing.
# Speaks TAP.
rtf="${top_builddir:-.}/tools/rtf"
dir=$(mktemp -d /tmp/rtf-cli-vocab-XXXXXX) || exit 99
trap 'rm -rf "$dir"' EXIT
n=0
fails=0
pass() { n=$((n + 1)); echo "ok $n - $1"; }
fail() { n=$((n + 1)); echo "not ok $n - $1"; fails=$((fails + 1)); }
check() { # check DESCRIPTION EXPECTED-STATUS COMMAND...
  desc=$1; want=$2; shift 2
  "$@" >"$dir/out" 2>"$dir/err"; got=$?
  if [ "$got" -eq "$want" ]; then pass "$desc"
  else fail "$desc (exit $got, wanted $want)"; sed 's/^/# /' "$dir/err"; fi
}
grep_err() { # grep_err DESCRIPTION PATTERN: the last command's stderr matches
  if grep -q -- "$2" "$dir/err"; then pass "$1"; else fail "$1"; sed 's/^/# /' "$dir/err"; fi
}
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
echo "1..$n"
[ "$fails" -eq 0 ]
