#!/bin/sh
# test_render_cli.sh: golden tests of rtf render, rtf compare and rtf esf:
# exit codes, messages, CSV shape, the ESF against Zemax through the command
# line, and thread-count invariance of rendered files. Speaks TAP.
set -u
. "${top_srcdir:-.}/tests/cli_common.sh"
tmp=$dir

"$rtf" esf --help >"$tmp/h" 2>&1; assert "esf --help exits 0" "[ $? -eq 0 ] && grep -q 'object-distance' '$tmp/h'"
"$rtf" esf --distances 1000 2>"$tmp/e"; assert "esf without a lens is a usage error" "[ $? -eq 2 ] && grep -q 'rtf esf: give exactly one' '$tmp/e'"
"$rtf" esf --lens dgauss28deg 2>"$tmp/e"; assert "esf needs --distances" "[ $? -eq 2 ]"
"$rtf" esf --lens dgauss28deg --distances x 2>"$tmp/e"; assert "esf rejects a bad number" "[ $? -eq 2 ] && grep -q \"'x' is not a finite number\" '$tmp/e'"
"$rtf" esf --lens nosuchlens --distances 1000 2>"$tmp/e"; assert "esf: a missing lens is a runtime failure" "[ $? -eq 1 ]"

z=$src/tests/reference/zemax-esf/esf-dgauss28deg-c2.csv
"$rtf" esf --lens dgauss28deg --distances 1200 --film-distance 67.768 --positions-from "$z" \
  --rays-per-pixel 4000 -o "$tmp/esf.csv"
assert "esf writes a CSV" "[ $? -eq 0 ] && grep -q '^position_mm,esf$' '$tmp/esf.csv' && [ \$(grep -c '^[-0-9]' '$tmp/esf.csv') -eq 101 ]"
# RMSE against Zemax's esf_x: an independent computation gets 0.005; allow
# 0.003 more for noise at 4000 rays per pixel.
rmse=$(grep '^[-0-9]' "$tmp/esf.csv" > "$tmp/a"; tail -n +2 "$z" > "$tmp/b"; paste -d, "$tmp/a" "$tmp/b" | \
  awk -F, '{d = $2 - $5; s += d * d; k++} END {printf "%.5f", sqrt(s / k)}')
assert "esf through the CLI matches Zemax (RMSE $rmse)" "awk 'BEGIN {exit !($rmse < 0.008)}'"
"$rtf" esf --lens dgauss28deg --object-distance 1000 --half-width-mm 0.05 --pixel-um 5 --rays-per-pixel 100 -o "$tmp/e2.csv"
assert "esf --half-width-mm with --pixel-um gives 2W/P + 1 rows" "[ \$(grep -c '^[-0-9]' '$tmp/e2.csv') -eq 21 ]"

m=$src/tests/reference/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json
"$rtf" esf --model "$m" --object-distance 1000 --half-width-mm 0.1 --pixel-um 10 --rays-per-pixel 500 -o "$tmp/m.csv"
assert "esf --model focuses the model by its rays" "[ $? -eq 0 ] && grep -q 'film distance 67.7' '$tmp/m.csv'"
"$rtf" render "$src/experiments/scenes/white.pbrt" -o - --pfm "$tmp/wr.pfm" --spp 2 --camera-rtf "$m" --film-distance 57.5
assert "render --camera-rtf" "[ $? -eq 0 ] && [ -s '$tmp/wr.pfm' ]"
# --compile: without a compiler the built-in evaluator renders the same file
# to the bit; with one, generated C differs from it only by rounding (a ray
# at a pass/fail edge may flip, so allow a little rmse, far below the two
# seeds' 0.1-level difference checked below).
RTF_CC=/nonexistent/cc RTF_CACHE_DIR="$tmp/cache" "$rtf" render "$src/experiments/scenes/white.pbrt" -o - \
  --pfm "$tmp/wn.pfm" --spp 2 --camera-rtf "$m" --film-distance 57.5 --compile 2>"$tmp/e"
assert "render --compile without a compiler: built-in evaluator, same image" \
  "[ $? -eq 0 ] && grep -q 'built-in evaluator is used' '$tmp/e' && cmp -s '$tmp/wr.pfm' '$tmp/wn.pfm'"
if command -v "${CC:-cc}" >/dev/null 2>&1; then
  RTF_CACHE_DIR="$tmp/cache" "$rtf" render "$src/experiments/scenes/white.pbrt" -o - \
    --pfm "$tmp/wc.pfm" --spp 2 --camera-rtf "$m" --film-distance 57.5 --compile 2>"$tmp/e"
  st=$?
  "$rtf" compare "$tmp/wr.pfm" "$tmp/wc.pfm" >"$tmp/c" 2>&1
  r=$(sed -n 's/^rmse //p' "$tmp/c")
  assert "render --compile with a compiler: compiled, rmse ${r:-?} against the built-in evaluator" \
    "[ $st -eq 0 ] && grep -q 'polynomials compiled (1 wavelength)' '$tmp/e' && awk 'BEGIN {exit !(${r:-1} < 1e-3)}'"
fi

printf 'WorldBegin\nShape "sphere"\nShape "cone"\n' >"$tmp/bad.pbrt"
"$rtf" render "$tmp/bad.pbrt" -o "$tmp/x.png" 2>"$tmp/e"
assert "render names file, line and directive" "[ $? -eq 1 ] && grep -q 'bad.pbrt:3: Shape: shape \"cone\"' '$tmp/e'"
"$rtf" render 2>"$tmp/e"; assert "render without a scene is a usage error" "[ $? -eq 2 ]"
"$rtf" render "$src/experiments/scenes/white.pbrt" -o - --camera-lens a --camera-rtf b 2>"$tmp/e"
assert "render: --camera-lens and --camera-rtf exclude each other" "[ $? -eq 2 ]"

"$rtf" render "$src/experiments/scenes/demo.pbrt" -o "$tmp/d1.png" --pfm "$tmp/d1.pfm" --spp 2 --threads 1
assert "render the demo scene" "[ $? -eq 0 ] && [ -s '$tmp/d1.png' ] && [ -s '$tmp/d1.pfm' ]"
"$rtf" render "$src/experiments/scenes/demo.pbrt" -o - --pfm "$tmp/d2.pfm" --spp 2 --threads 2
assert "render: same file for 1 and 2 threads" "cmp -s '$tmp/d1.pfm' '$tmp/d2.pfm'"
"$rtf" render "$src/experiments/scenes/demo.pbrt" -o - --pfm "$tmp/d3.pfm" --spp 2 --seed 7
"$rtf" compare "$tmp/d1.pfm" "$tmp/d3.pfm" --csv "$tmp/p.csv" --diff "$tmp/diff.png" >"$tmp/c"
assert "compare two seeds: nonzero rmse, finite psnr, a profile row per column" \
  "[ $? -eq 0 ] && grep -q '^rmse 0\\.' '$tmp/c' && grep -q '^psnr_db [0-9]' '$tmp/c' && [ \$(grep -c '^[0-9]' '$tmp/p.csv') -eq 240 ] && [ -s '$tmp/diff.png' ]"
"$rtf" compare "$tmp/d1.pfm" "$tmp/d2.pfm" >"$tmp/c"
assert "compare identical renders: rmse 0" "grep -q '^rmse 0$' '$tmp/c'"
"$rtf" render "$src/experiments/scenes/white.pbrt" -o - --pfm "$tmp/w.pfm" --spp 1
"$rtf" compare "$tmp/d1.pfm" "$tmp/w.pfm" 2>"$tmp/e"; assert "compare: sizes differ is a usage error" "[ $? -eq 2 ] && grep -q 'sizes differ' '$tmp/e'"
"$rtf" compare "$tmp/d1.pfm" "$tmp/d1.pfm" --row 1000 2>"$tmp/e"; assert "compare: a row outside the image" "[ $? -eq 2 ]"

finish
