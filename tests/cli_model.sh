#!/bin/sh
# cli_model.sh: `rtf fit`, `rtf eval`, `rtf model`, `rtf relillum` from the
# command line: usage errors (exit 2), missing metadata named (exit 1), the
# eval JSON keys of DESIGN.md §2, the paper's files against the exact lens and
# the relative illumination against Zemax's curves. Speaks TAP.
rtf="${top_builddir:-.}/tools/rtf"
src="${top_srcdir:-.}"
ref="$src/tests/reference"
dir=$(mktemp -d /tmp/rtf-cli-model-XXXXXX) || exit 99
trap 'rm -rf "$dir"' EXIT
n=0
fails=0
check() { # check DESCRIPTION EXPECTED-STATUS COMMAND...
  desc=$1; want=$2; shift 2
  n=$((n + 1))
  "$@" >"$dir/out" 2>"$dir/err"; got=$?
  if [ "$got" -eq "$want" ]; then echo "ok $n - $desc"
  else echo "not ok $n - $desc (exit $got, wanted $want)"; sed 's/^/# /' "$dir/err"; fails=$((fails + 1)); fi
}
expect() { # expect DESCRIPTION FILE PATTERN
  n=$((n + 1))
  if grep -q -- "$3" "$2"; then echo "ok $n - $1"
  else echo "not ok $n - $1"; sed 's/^/# /' "$2"; fails=$((fails + 1)); fi
}
below() { # below DESCRIPTION VALUE BOUND
  n=$((n + 1))
  if awk -v v="$2" -v b="$3" 'BEGIN {exit !(v != "" && v + 0 <= b + 0)}'; then echo "ok $n - $1 ($2 <= $3)"
  else echo "not ok $n - $1 ($2 > $3)"; fails=$((fails + 1)); fi
}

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

echo "1..$n"
[ "$fails" -eq 0 ]
