#!/bin/sh
# cli_compile.sh: --compile (and RTF_COMPILE=1) of the commands that load a
# model. rtf eval on a compiled model gives the built-in evaluator's numbers
# to rounding and caches one object in RTF_CACHE_DIR, found again on the
# next load; without a compiler it says so on stderr and gives the built-in
# evaluator's output to the byte. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
OMP_NUM_THREADS=1
export OMP_NUM_THREADS
unset RTF_COMPILE RTF_CACHE_DIR RTF_CC

check "trace a small data set" 0 "$rtf" trace dgauss28deg --heights 6 --rings 4 --format bin -o "$dir/r.bin"
check "fit a sparse model" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 20 --max-degree 7 -o "$dir/m.json"
check "eval, built-in evaluator" 0 "$rtf" eval "$dir/m.json" --lens dgauss28deg --json
cp "$dir/out" "$dir/e0.json"
absent "no compile line without --compile" "$dir/err" "compiled\|--compile"

# The numbers of two reports in order (comment lines aside): the counts equal, every other
# value within 1e-5 relative (the JSON has 6 significant digits; generated C
# with fused multiply-adds differs from the built-in evaluator by a few units
# in the 16th, so a printed digit may round the other way, never more).
close_to() {
  grep -v '^#' "$2" | tr -c '0-9.eE+-' '\n' | grep -E '^[-+]?[0-9]' >"$dir/na"
  grep -v '^#' "$3" | tr -c '0-9.eE+-' '\n' | grep -E '^[-+]?[0-9]' >"$dir/nb"
  if [ -s "$dir/na" ] && paste "$dir/na" "$dir/nb" | awk -F'\t' '
      { d = $1 - $2; if (d < 0) d = -d; m = $1 < 0 ? -$1 : $1
        if ($2 == "" || d > 1e-5 * m + 1e-12) { print "# " NR ": " $1 " against " $2; bad = 1 } }
      END { exit bad }'; then pass "$1"; else fail "$1"; fi
}

cc_found=0
command -v "${CC:-cc}" >/dev/null 2>&1 && cc_found=1
if [ $cc_found -eq 1 ]; then
  check "eval --compile" 0 env RTF_CACHE_DIR="$dir/cache" "$rtf" eval "$dir/m.json" --lens dgauss28deg --json --compile
  cp "$dir/out" "$dir/e1.json"
  grep_err "says the polynomials were compiled and where they are cached" \
    "rtf eval: .*m.json: polynomials compiled (1 wavelength), cached in $dir/cache"
  objs=$(ls "$dir/cache" 2>/dev/null | grep -c '^rtf-.*\.so$')
  assert "one object in the cache ($objs)" "[ '$objs' = 1 ]"
  close_to "compiled eval gives the built-in numbers to rounding" "$dir/e0.json" "$dir/e1.json"
  check "RTF_COMPILE=1 does what --compile does" 0 env RTF_COMPILE=1 RTF_CACHE_DIR="$dir/cache" "$rtf" eval "$dir/m.json" --lens dgauss28deg --json
  grep_err "compiled through the environment" "polynomials compiled (1 wavelength)"
  same "and gives the same report" "$dir/e1.json" "$dir/out"
  objs=$(ls "$dir/cache" | grep -c '^rtf-.*\.so$')
  assert "the second load is a cache hit: still one object ($objs)" "[ '$objs' = 1 ]"
  check "relillum --model --compile" 0 env RTF_CACHE_DIR="$dir/cache" "$rtf" relillum --model "$dir/m.json" --points 5 --ri-grid 32 --compile -o "$dir/ri1.csv"
  grep_err "relillum says it compiled" "rtf relillum: .*polynomials compiled"
  check "relillum --model, built-in" 0 "$rtf" relillum --model "$dir/m.json" --points 5 --ri-grid 32 -o "$dir/ri0.csv"
  close_to "relillum: the same curve to rounding" "$dir/ri0.csv" "$dir/ri1.csv"
  check "esf --model --compile" 0 env RTF_CACHE_DIR="$dir/cache" "$rtf" esf --model "$dir/m.json" --distances 1000 --half-width-mm 0.05 --pixel-um 10 --rays-per-pixel 200 --compile -o "$dir/esf1.csv"
  grep_err "esf says it compiled" "rtf esf: .*polynomials compiled"
else
  echo "# no C compiler (${CC:-cc}): the compiled runs are skipped"
fi

# No compiler: RTF_CC unset, CC names none (the compiler is looked up as
# $RTF_CC, else $CC, else cc).
check "eval --compile without a compiler still runs" 0 env -u RTF_CC CC=/nonexistent/cc RTF_CACHE_DIR="$dir/cache2" "$rtf" eval "$dir/m.json" --lens dgauss28deg --json --compile
grep_err "and says the built-in evaluator is used" \
  "rtf eval: --compile: model .*: the C compiler '/nonexistent/cc' could not build the polynomials (no compiler, or it failed); the built-in evaluator is used"
same "with the built-in evaluator's report to the byte" "$dir/e0.json" "$dir/out"
check "RTF_COMPILE=1 without a compiler" 0 env RTF_COMPILE=1 RTF_CC=/nonexistent/cc RTF_CACHE_DIR="$dir/cache2" "$rtf" eval "$dir/m.json" --lens dgauss28deg --json
grep_err "says so too" "the built-in evaluator is used"
same "the same report" "$dir/e0.json" "$dir/out"
check "RTF_COMPILE=0 asks for nothing" 0 env RTF_COMPILE=0 RTF_CC=/nonexistent/cc "$rtf" eval "$dir/m.json" --lens dgauss28deg --json
absent "and says nothing about compiling" "$dir/err" "compile"
# the help texts say it
check "eval --help" 0 "$rtf" eval --help
expect "eval --help documents --compile and the cache" "$dir/out" "RTF_CACHE_DIR"
check "rtf --help" 0 "$rtf" --help
expect "rtf --help lists --compile for the commands that load a model" "$dir/out" "\[eval esf relillum render\]"
finish
