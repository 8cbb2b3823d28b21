#!/bin/sh
# cli_model.sh: `rtf fit`, `rtf eval`, `rtf model`, `rtf relillum` from the
# command line: usage errors (exit 2), missing metadata named (exit 1), the
# eval JSON keys of DESIGN.md §2, the paper's files against the exact lens and
# the relative illumination against Zemax's curves. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"

check "fit --help" 0 "$rtf" fit --help
check "fit without a method" 2 "$rtf" fit x.txt -o "$dir/m.json"
expect "names the choice" "$dir/err" "give exactly one of --dense DEG or --sparse ols|omp"
check "fit with a bad degree" 2 "$rtf" fit x.txt --dense 99 -o "$dir/m.json"
check "fit with a bad method" 2 "$rtf" fit x.txt --sparse lasso -o "$dir/m.json"
# A bare Zemax dump has no metadata: the fit must stop and name the flag.
check "bare Zemax dump lacks metadata" 1 "$rtf" fit "$src/tests/data/rays/zemax-crlf.txt" --dense 1 --raypass none -o "$dir/m.json"
expect "names --thickness" "$dir/err" "give --thickness"
n=$((n + 1)); if [ ! -e "$dir/m.json" ]; then echo "ok $n - nothing written on failure"; else echo "not ok $n - a model was written"; fails=$((fails + 1)); fi

check "small data set" 0 "$rtf" trace dgauss28deg --heights 11 --rings 8 -o "$dir/r.bin"
check "dense fit" 0 "$rtf" fit "$dir/r.bin" --dense 5 -o "$dir/d5.json"
# Output paths are checked before the fit (a sparse fit of the paper's data
# runs for minutes): no fit summary, the missing folder named.
check "fit to a missing folder" 1 "$rtf" fit "$dir/r.bin" --sparse ols --terms 30 -o "$dir/no/such/m.json"
expect "names the folder" "$dir/err" "folder $dir/no/such: No such file"
n=$((n + 1)); if grep -q "fitted" "$dir/err"; then echo "not ok $n - fitted before failing"; fails=$((fails + 1)); else echo "ok $n - nothing fitted before the output check"; fi
# Under parity x, y, dx, dy take odd degrees only: on this plane output
# --dense 6 is --dense 5, which is said; an odd degree, or no parity, is not.
check "dense 6 under parity" 0 "$rtf" fit "$dir/r.bin" --dense 6 -o "$dir/d6.json"
expect "says dense 6 equals dense 5" "$dir/err" "under parity --dense 6 holds the same terms as --dense 5"
check "dense 5 under parity" 0 "$rtf" fit "$dir/r.bin" --dense 5 -o "$dir/d5b.json"
n=$((n + 1)); if grep -q "same terms" "$dir/err"; then echo "not ok $n - note on an odd degree"; fails=$((fails + 1)); else echo "ok $n - no note on an odd degree"; fi
check "dense 6 without parity" 0 "$rtf" fit "$dir/r.bin" --dense 6 --no-parity -o "$dir/d6n.json"
n=$((n + 1)); if grep -q "same terms" "$dir/err"; then echo "not ok $n - note without parity"; fails=$((fails + 1)); else echo "ok $n - no note without parity"; fi
# A tolerance the selection cannot reach in 3 terms: exit 1, every output
# reported (x, y, dx, dy), the model still written; one easily met: exit 0.
check "tolerance missed" 1 "$rtf" fit "$dir/r.bin" --sparse ols --terms 3 --max-degree 5 --tol-position 0.01 --tol-direction 0.0001 -o "$dir/miss.json"
for k in x y dx dy; do expect "out $k reported as missed" "$dir/err" "out $k: 3 terms, train RMS .* MISSED"; done
expect "says why and what to do" "$dir/err" "tolerances missed: the selection stopped first"
n=$((n + 1)); if [ -s "$dir/miss.json" ]; then echo "ok $n - model written anyway"; else echo "not ok $n - no model"; fails=$((fails + 1)); fi
check "sparse fit with --progress" 0 "$rtf" fit "$dir/r.bin" --sparse omp --terms 6 --max-degree 5 --progress -o "$dir/prog.json"
for k in x y dx dy; do expect "progress shows out $k" "$dir/err" "out $k  *[1-6] of 6 terms, train RMS"; done
check "tolerance met" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 40 --max-degree 5 --tol-position 100 --tol-direction 5 -o "$dir/met.json"
for k in x y dx dy; do expect "out $k reported as met" "$dir/err" "out $k: .* terms, train RMS .*: met"; done
check "sparse fit" 0 "$rtf" fit "$dir/r.bin" --sparse ols --terms 12 --max-degree 9 --holdout-every 0 -o "$dir/s12.json"
check "model info --json" 0 "$rtf" model info "$dir/s12.json" --json
expect "12 terms for out x" "$dir/out" '"x": 12'
check "eval --json" 0 "$rtf" eval "$dir/d5.json" --lens dgauss28deg --json --eval-rays 2000
for key in '"rays"' '"both_pass"' '"position_um"' '"direction_mrad"' '"outputs"' '"confusion"' '"tp"' '"float32_position_um"'; do
  expect "eval JSON has $key" "$dir/out" "$key"
done
check "eval needs a lens or rays" 2 "$rtf" eval "$dir/d5.json"

# The paper's own files against the exact lens (test_model.c holds the bounds'
# reasons: about 5 um and 0.6 um by independent computations).
check "eval the paper's Double Gauss file" 0 "$rtf" eval "$ref/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json" --lens dgauss28deg --json
rms=$(sed -n 's/.*"position_um": {"rms": \([0-9.e+-]*\).*/\1/p' "$dir/out")
below "its position RMS (um)" "$rms" 7.5
check "set-stop on an ellipse model fails" 1 "$rtf" model set-stop "$ref/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json" --scale 0.5 -o "$dir/x.json"
expect "says why" "$dir/err" "not circles"
check "set-stop on a circle model" 0 "$rtf" model set-stop "$ref/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json" --scale 0.5 -o "$dir/p.json"
expect "the stop circle halved" "$dir/p.json" "2.87"

# Relative illumination of the exact lens against Zemax: RMSE <= 0.02 for the
# Double Gauss (film at the file's 57.315 mm) and the Petzval (paraxial focus);
# independent computations of the same definition get 0.018 and 0.015.
zri="$ref/zemax-relative-illumination"
check "relillum Double Gauss" 0 "$rtf" relillum --lens dgauss28deg --film-distance 57.315 --reference "$zri/dgauss28deg-relativeillum-zemax.csv" --ri-grid 128 -o "$dir/ri.csv"
rmse=$(sed -n 's/.*RMSE against .*: \([0-9.]*\) .*/\1/p' "$dir/err")
below "Double Gauss RI RMSE vs Zemax" "$rmse" 0.02
expect "CSV header" "$dir/ri.csv" "^image_height_mm,relative_illumination"
check "relillum Petzval" 0 "$rtf" relillum --lens petzval --reference "$zri/petzval-relativeillum-zemax.csv" --ri-grid 128 -o "$dir/ri.csv"
rmse=$(sed -n 's/.*RMSE against .*: \([0-9.]*\) .*/\1/p' "$dir/err")
below "Petzval RI RMSE vs Zemax" "$rmse" 0.02
# The Tessar's image circle reaches 89 mm (Zemax) while its rear semi-aperture
# is small: the default range must follow the light out to its edge, not stop
# at a first guess (cut at 25.5 mm, where the curve is still 0.8, the RMSE was
# 0.41). The exact trace is 0.05 from Zemax there; 0.1 leaves room for the grid.
check "relillum Tessar: whole image circle" 0 "$rtf" relillum --lens tessar --reference "$zri/tessar-relativeillum-zemax.csv" --ri-grid 128 -o "$dir/ri.csv"
rmse=$(sed -n 's/.*RMSE against .*: \([0-9.]*\) .*/\1/p' "$dir/err")
below "Tessar RI RMSE vs Zemax" "$rmse" 0.1
check "relillum of a model" 0 "$rtf" relillum --model "$ref/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json" --ri-grid 128 -o "$dir/ri.csv"
check "relillum needs one source" 2 "$rtf" relillum -o "$dir/ri.csv"

# rtf model codegen: the paper's Petzval file (written by other software) as
# C that a strict build compiles; bad names and missing -o refused, nothing
# written on failure. (test_poly checks the generated values bit for bit.)
pz="$ref/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"
check "codegen of the paper's Petzval file" 0 "$rtf" model codegen "$pz" --name petzval_rtf -o "$dir/pz.c"
expect "names its outputs" "$dir/pz.c" "Outputs: 0 x, 1 y, 2 z, 3 dx, 4 dy, 5 dz."
check "generated C compiles with -Wall -Werror" 0 ${CC:-cc} -std=c99 -Wall -Wextra -Werror -c "$dir/pz.c" -o "$dir/pz.o"
check "codegen --float" 0 "$rtf" model codegen "$pz" --float --name petzval_rtf_f -o "$dir/pzf.c"
expect "in float" "$dir/pzf.c" "const float \*restrict y"
check "float C compiles with -Wall -Werror" 0 ${CC:-cc} -std=c99 -Wall -Wextra -Werror -c "$dir/pzf.c" -o "$dir/pzf.o"
check "codegen with a bad name" 1 "$rtf" model codegen "$pz" --name "9lives" -o "$dir/bad.c"
expect "names the bad name" "$dir/err" "'9lives' is not a C identifier"
n=$((n + 1)); if [ ! -e "$dir/bad.c" ]; then echo "ok $n - nothing written on failure"; else echo "not ok $n - a file was written"; fails=$((fails + 1)); fi
check "codegen without -o" 2 "$rtf" model codegen "$pz"
check "codegen of a missing model" 1 "$rtf" model codegen "$dir/none.json" -o "$dir/none.c"

finish
