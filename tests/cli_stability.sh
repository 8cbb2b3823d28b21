#!/bin/sh
# cli_stability.sh: the options of the stability experiment: `rtf cond`
# (condition estimates per degree, raw against scaled inputs, mirrored or not,
# monomial or Legendre, and the solver's refusal), `rtf eval --domain-scale`
# and `--raypass-only` (rays outside the fitted domain), and `rtf trace
# --noise-um` (seeded Gaussian noise on the outputs). Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
# field FILE DEGREE PROBLEM COLUMN: one cell of an `rtf cond` CSV
field() { grep -v '^#' "$1" | awk -F, -v d="$2" -v p="$3" -v c="$4" '$1 == d && $2 == p { print $c }'; }

check "cond --help exits 0" 0 "$rtf" cond --help
assert "cond help names --scale and --no-mirror" "grep -q -- '--scale KIND' '$dir/out' && grep -q -- '--no-mirror' '$dir/out'"
check "cond: bad --scale is a usage error" 2 "$rtf" cond x.bin --scale unit
check "cond: Legendre of raw inputs is a usage error" 2 "$rtf" cond x.bin --scale raw --basis legendre
check "cond: missing data set is a runtime failure" 1 "$rtf" cond "$dir/none.bin"

check "trace a small data set" 0 "$rtf" trace dgauss28deg --heights 11 --rings 8 -o "$dir/r.bin"
check "cond, scaled, mirrored" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 8,12 >'$dir/scaled.csv'"
check "cond, raw" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 8 --scale raw >'$dir/raw.csv'"
check "cond, Legendre" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 8 --basis legendre >'$dir/leg.csv'"
# Progress on stderr, the CSV on stdout unchanged by it.
check "cond with --progress" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 8,12 --progress >'$dir/prog.csv' 2>'$dir/prog.err'"
assert "progress names each degree" "tr '\\r' '\\n' <'$dir/prog.err' | grep -q 'degree 12 (2 of 2)' && grep -q '2 degrees done' '$dir/prog.err'"
assert "progress leaves the CSV as it was" "grep -v '^# command' '$dir/prog.csv' >'$dir/a' && grep -v '^# command' '$dir/scaled.csv' >'$dir/b' && cmp -s '$dir/a' '$dir/b'"
# Raw inputs (heights to 23 mm, direction components below 0.5) spread the
# column norms of degree-8 monomials over many decades: the unnormalised
# estimate must be far (1e6 times) above the scaled one (measured 9e15 vs 6e4).
ru=$(field "$dir/raw.csv" 8 y 6); su=$(field "$dir/scaled.csv" 8 y 6)
assert "raw unnormalised condition at degree 8 ($ru) far above scaled ($su)" \
  "awk -v a='$ru' -v b='$su' 'BEGIN { exit !(a > 1e6 * b) }'"
# The solver normalises its columns, which undoes any scaling of the inputs:
# the estimate it checks must agree to rounding (1 %: dtrcon is an estimate
# whose path may differ in the last digits).
rc=$(field "$dir/raw.csv" 8 y 5); sc=$(field "$dir/scaled.csv" 8 y 5)
assert "normalised condition: raw ($rc) equals scaled ($sc)" \
  "awk -v a='$rc' -v b='$sc' 'BEGIN { r = a / b; exit !(r > 0.99 && r < 1.01) }'"
# Legendre products span the same functions as the monomials: same fit.
lr=$(field "$dir/leg.csv" 8 x 7); mr=$(field "$dir/scaled.csv" 8 x 7)
assert "Legendre fits as the monomials do ($lr vs $mr um)" \
  "awk -v a='$lr' -v b='$mr' 'BEGIN { r = a / b; exit !(r > 0.999 && r < 1.001) }'"
# Every monomial on the unmirrored domain (y >= 0): y^a and y^(a+2) are
# nearly parallel there and the degree-12 solve must be refused with the
# library's message; mirrored, the same dictionary is accepted.
check "cond, every term, unmirrored" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 12 --no-parity --no-mirror >'$dir/um.csv'"
check "cond, every term, mirrored" 0 sh -c "'$rtf' cond '$dir/r.bin' --degrees 12 --no-parity >'$dir/m.csv'"
assert "unmirrored degree 12 refused" "[ \"\$(field '$dir/um.csv' 12 all 8)\" = refused ]"
assert "refusal names the condition limit" "grep -q 'rank deficient: condition estimate .* above 1e+14' '$dir/um.csv'"
assert "mirrored degree 12 accepted" "[ \"\$(field '$dir/m.csv' 12 all 8)\" = ok ]"

# Rays outside the fitted domain: a model of the inner 60 % of the field
# with circle intersections, whose circles go on past the fitted heights.
check "trace the inner field" 0 "$rtf" trace dgauss28deg --heights 11 --rings 8 --max-height 13.75 -o "$dir/p.bin"
check "fit it with circles" 0 "$rtf" fit "$dir/p.bin" --dense 4 --raypass circles -o "$dir/p.json"
check "--domain-scale below 1 is a usage error" 2 "$rtf" eval "$dir/p.json" --lens dgauss28deg --domain-scale 0.5
check "--domain-scale needs --lens" 2 "$rtf" eval "$dir/p.json" "$dir/p.bin" --domain-scale 2
check "eval at S = 1" 0 "$rtf" eval "$dir/p.json" --lens dgauss28deg --json --eval-rays 4000
assert "no ray outside the domain at S = 1" "grep -q '\"outside\": {\"rays\": 0,' '$dir/out'"
check "eval at S = 2 with the domain check" 0 "$rtf" eval "$dir/p.json" --lens dgauss28deg --json --eval-rays 4000 --domain-scale 2
cp "$dir/out" "$dir/s2.json"
# The lens passes rays beyond the fitted 13.75 mm (it covers 22.9 mm); the
# model must refuse every ray outside its box.
assert "the lens passes rays outside the domain" "grep -q '\"outside\": {\"rays\": [1-9][0-9]*, \"lens_pass\": [1-9]' '$dir/s2.json'"
assert "the model passes none of them" "grep -q '\"model_pass\": 0,' '$dir/s2.json'"
check "eval at S = 2, ray-pass only" 0 "$rtf" eval "$dir/p.json" --lens dgauss28deg --json --eval-rays 4000 --domain-scale 2 --raypass-only
# Without the check (pbrt-v4) the circles pass rays beyond the fitted field.
assert "ray-pass only: circles pass rays outside the domain" "grep -q '\"model_pass\": [1-9]' '$dir/out'"

# Noise: seeded, repeatable, of the size asked.
check "--noise-um needs a number" 2 "$rtf" trace dgauss28deg --noise-um x
check "trace without noise" 0 "$rtf" trace dgauss28deg --heights 5 --rings 3 -o "$dir/a.txt"
check "trace with 1 um noise" 0 "$rtf" trace dgauss28deg --heights 5 --rings 3 --noise-um 1 -o "$dir/b.txt"
check "again, same seed" 0 "$rtf" trace dgauss28deg --heights 5 --rings 3 --noise-um 1 -o "$dir/c.txt"
check "again, seed 2" 0 "$rtf" trace dgauss28deg --heights 5 --rings 3 --noise-um 1 --seed 2 -o "$dir/d.txt"
assert "same seed, same data set" "cmp -s '$dir/b.txt' '$dir/c.txt'"
assert "another seed, another data set" "! cmp -s '$dir/b.txt' '$dir/d.txt'"
rows() { grep -v -e '^#' -e '^Count' "$1"; }
rows "$dir/a.txt" >"$dir/a.rows"; rows "$dir/b.txt" >"$dir/b.rows"
# RMS of the change in out x over 255 passing rays: 1 um within 15 % (the
# sample standard deviation of 255 normal draws has a spread of 4.4 %).
rms=$(paste -d' ' "$dir/a.rows" "$dir/b.rows" | awk 'NF == 28 { d = ($22 - $8) * 1e3; s += d * d; k++ } END { print sqrt(s / k) }')
assert "noise RMS on out x is 1 um ($rms)" "awk -v r='$rms' 'BEGIN { exit !(r > 0.85 && r < 1.15) }'"
same=$(paste -d' ' "$dir/a.rows" "$dir/b.rows" | awk 'NF == 28 && ($2 != $16 || $5 != $19 || $11 != $25) { k++ } END { print k + 0 }')
assert "inputs and directions untouched ($same rows differ)" "[ '$same' -eq 0 ]"

# Few field heights: a sparse dictionary whose powers of y the mirrored heights
# cannot determine is refused with what would do (11 heights, 2 held out: 9
# training heights, 17 values of y, so degree 16 is the most).
check "sparse fit beyond what the heights determine is refused" 1 "$rtf" fit "$dir/r.bin" --sparse ols --terms 10 --max-degree 20 -o "$dir/few.json"
assert "the refusal says how far the heights go" "grep -q 'lower --max-degree to 16 or less' '$dir/err'"
assert "and writes no model" "[ ! -e '$dir/few.json' ]"
check "the same fit at degree 16 runs" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 10 --max-degree 16 -o "$dir/few.json"
# --prune: the tolerance still met, with fewer terms than forward selection
# alone reaches it with on this data set (deterministic; in general both are
# greedy and nothing guarantees it, but a pruned fit larger than the forward
# one here would mean the elimination or the exchanges went wrong).
check "--prune out of range is a usage error" 2 "$rtf" fit "$dir/r.bin" --sparse ols --tol-position 2 --prune 1.5 -o "$dir/p.json"
check "forward fit to 2 um" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 100 --holdout-every 0 --tol-position 2 --tol-direction 0.02 -o "$dir/f.json"
fw=$(sed -n 's/.*terms x \([0-9]*\) y \([0-9]*\) dx \([0-9]*\) dy \([0-9]*\);.*/\1 \2 \3 \4/p' "$dir/err")
check "pruned fit to 2 um" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 100 --holdout-every 0 --tol-position 2 --tol-direction 0.02 --prune 0.5 -o "$dir/pr.json"
pr=$(sed -n 's/.*terms x \([0-9]*\) y \([0-9]*\) dx \([0-9]*\) dy \([0-9]*\);.*/\1 \2 \3 \4/p' "$dir/err")
rms=$(sed -n 's/.*train RMS x \([0-9.e+-]*\) um, y \([0-9.e+-]*\) um.*/\1 \2/p' "$dir/err")
assert "pruned terms ($pr) <= forward ($fw), fewer in total" "echo $fw $pr | awk '{ exit !(\$5 <= \$1 && \$6 <= \$2 && \$7 <= \$3 && \$8 <= \$4 && \$5 + \$6 + \$7 + \$8 < \$1 + \$2 + \$3 + \$4) }'"
assert "pruned training RMS ($rms um) within 2 um" "echo $rms | awk '{ exit !(\$1 <= 2 * 1.000001 && \$2 <= 2 * 1.000001) }'"
finish
