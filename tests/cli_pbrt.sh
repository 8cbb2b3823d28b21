#!/bin/sh
# cli_pbrt.sh: what pbrt-v4's raytransfer camera makes of the files rtf
# writes, from the command line: `rtf model info` compares its view with
# rtf's for every ray-pass function, offsets, curved outputs, several
# wavelengths, the Legendre basis and set-stop; `rtf eval --as pbrt` judges a
# file as pbrt-v4 renders it and refuses one pbrt-v4 cannot load. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
# `rtf model info --json` of FILE: pbrt-v4 loads it and both views agree on
# every wavelength (the command's own rule: within the fit error and on
# pass/fail for all but 0.1 % of rays), with no warning on stderr.
agree() { # agree DESCRIPTION FILE
  check "$1: model info" 0 "$rtf" model info "$2" --json
  expect "$1: pbrt-v4 loads it" "$dir/out" '"loads": true'
  expect "$1: views compared" "$dir/out" '"position_um"'
  absent "$1: views agree" "$dir/out" '"differs": true'
  absent "$1: no warning" "$dir/err" 'warning'
}

opts="--heights 9 --rings 8 --angle-factor 10"
check "trace, offsets 3 / 7 mm" 0 "$rtf" trace dgauss28deg $opts --input-offset 3 --output-offset 7 -o "$dir/off.bin"
check "trace, plane" 0 "$rtf" trace dgauss28deg $opts -o "$dir/plane.bin"
check "trace, front surface" 0 "$rtf" trace wideangle200deg $opts --output-surface front -o "$dir/front.bin"
check "trace, sphere" 0 "$rtf" trace petzval $opts --output-sphere 30 -o "$dir/sphere.bin"
check "trace, 486 nm" 0 "$rtf" trace dgauss28deg $opts --wavelength 486 -o "$dir/w486.bin"
check "trace, 656 nm" 0 "$rtf" trace dgauss28deg $opts --wavelength 656 -o "$dir/w656.bin"

for rp in minimalellipse circles nnmask none; do
  check "fit with offsets, $rp" 0 "$rtf" fit "$dir/off.bin" --dense 5 --raypass $rp -o "$dir/off-$rp.json"
done
# A plane output with an offset carries it as a constant outz.
expect "offset as a constant outz" "$dir/off-minimalellipse.json" '"outz"'
for rp in minimalellipse circles none; do agree "offsets, $rp" "$dir/off-$rp.json"; done
# The mask: pbrt-v4 gets minimal ellipses around what it passes, rtf the mask.
check "mask model info" 0 "$rtf" model info "$dir/off-nnmask.json" --json
expect "mask: pbrt-v4 loads it" "$dir/out" '"loads": true'
expect "mask: pbrt-v4 gets ellipses" "$dir/out" '"raypass": "minimalellipse"'
expect "mask: rtf keeps the mask" "$dir/out" '"raypass": "nnmask"'
check "fit, front surface" 0 "$rtf" fit "$dir/front.bin" --dense 6 --raypass minimalellipse -o "$dir/front.json"
agree "front surface (dz)" "$dir/front.json"
check "fit, sphere" 0 "$rtf" fit "$dir/sphere.bin" --dense 5 --raypass minimalellipse -o "$dir/sphere.json"
agree "sphere (dz)" "$dir/sphere.json"
# These two check the polynomials' views: fit ellipses, which pbrt-v4 reads
# (auto may choose radial, whose stand-in pbrt-v4 reads instead).
check "fit, three wavelengths" 0 "$rtf" fit "$dir/w486.bin" "$dir/plane.bin" "$dir/w656.bin" --dense 5 \
  --raypass minimalellipse -o "$dir/wl.json"
agree "three wavelengths" "$dir/wl.json"
check "fit, Legendre" 0 "$rtf" fit "$dir/plane.bin" --dense 6 --basis legendre --raypass minimalellipse -o "$dir/leg.json"
agree "Legendre basis" "$dir/leg.json"
check "fit, circles" 0 "$rtf" fit "$dir/plane.bin" --dense 5 --raypass circles -o "$dir/c.json"
check "set-stop" 0 "$rtf" model set-stop "$dir/c.json" --scale 0.7 -o "$dir/stop.json"
agree "after set-stop" "$dir/stop.json"
agree "the paper's Double Gauss file" "$ref/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"
agree "the paper's Petzval file" "$ref/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"

# rtf eval --as pbrt: the usual report, from pbrt-v4's view.
check "eval --as pbrt" 0 "$rtf" eval "$dir/off-minimalellipse.json" --lens dgauss28deg --json --rays 2000 --as pbrt
for key in '"view": "pbrt"' '"problematic"' '"rays"' '"both_pass"' '"position_um"' '"direction_mrad"' '"confusion"' '"float32_position_um"'; do
  expect "eval --as pbrt JSON has $key" "$dir/out" "$key"
done
check "eval --as nonsense" 2 "$rtf" eval "$dir/c.json" --lens dgauss28deg --as blender
check "eval --help explains --as" 0 "$rtf" eval --help
expect "help names --as pbrt" "$dir/out" "--as pbrt"

# Files written the old way: no "raypass" key for a model without one
# (pbrt-v4 cannot load it), and a 7 mm output offset without outz (pbrt-v4
# lands 7 mm off). Drop the pass-everything circles the writer put there.
tr -d '\n' <"$dir/off-none.json" | sed 's/"raypass": *{ *"method": *"circles"[^}]*},//' >"$dir/noraypass.json"
absent "circles removed" "$dir/noraypass.json" '"circles"'
check "eval --as pbrt of a file pbrt-v4 cannot load" 1 "$rtf" eval "$dir/noraypass.json" --lens dgauss28deg --as pbrt
expect "names the key" "$dir/err" 'no "raypass"'
check "rtf's view still loads it" 0 "$rtf" eval "$dir/noraypass.json" --lens dgauss28deg --rays 1000
check "model info of that file" 0 "$rtf" model info "$dir/noraypass.json"
expect "warns that pbrt-v4 cannot load it" "$dir/err" "warning: pbrt-v4 cannot load"
# Drop the constant outz the writer added: the polynomial object that names it.
tr -d '\n' <"$dir/off-minimalellipse.json" | sed 's/{ *"outputname": "outz"[^}]*},//' >"$dir/nooutz.json"
absent "outz removed" "$dir/nooutz.json" '"outz"'
check "model info of a file without outz" 0 "$rtf" model info "$dir/nooutz.json"
expect "warns about the difference" "$dir/err" "pbrt-v4 renders this file differently"

finish
