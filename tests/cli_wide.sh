#!/bin/sh
# cli_wide.sh: wide fields from the command line: the output surface chosen
# and said by trace and fit, the absurd-fit stop and its way out, the
# direction parametrisation's flag and what the file keeps. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"

small="--heights 9 --rings 6"
check "fisheye traced on the default surface" 0 "$rtf" trace fisheye10mm $small -o "$dir/front.txt"
grep_err "says it chose the front surface" "output surface: front"
grep_file "the data set records it" "^# output: front" "$dir/front.txt"
check "an ordinary lens keeps its plane" 0 "$rtf" trace dgauss28deg $small -o "$dir/dg.txt"
n=$((n + 1)); if grep -q "output surface" "$dir/err"; then echo "not ok $n - and says nothing"; fails=$((fails + 1)); else echo "ok $n - and says nothing"; fi
check "plane kept when asked" 0 "$rtf" trace fisheye10mm $small --output-surface plane -o "$dir/plane.bin"
check "bad surface is a usage error" 2 "$rtf" trace fisheye10mm --output-surface cube
check "fit of plane data moves them to a sphere" 0 "$rtf" fit "$dir/plane.bin" --dense 5 -o "$dir/s.json"
grep_err "and says so" "output surface: sphere of radius"
grep_file "the model records the sphere" '"sphere"' "$dir/s.json"
check "a linear fit kept on the plane is absurd" 1 "$rtf" fit "$dir/plane.bin" --dense 1 --output-surface data -o "$dir/a.json"
grep_err "the message names the way out" "output-surface front"
n=$((n + 1)); if [ -e "$dir/a.json" ]; then echo "not ok $n - nothing written"; fails=$((fails + 1)); else echo "ok $n - nothing written"; fi
check "--no-check keeps it" 0 "$rtf" fit "$dir/plane.bin" --dense 1 --output-surface data --no-check -o "$dir/a.json"
check "bad --output-surface for fit" 2 "$rtf" fit "$dir/plane.bin" --dense 3 --output-surface cube -o "$dir/x.json"
check "bad --direction" 2 "$rtf" fit "$dir/front.txt" --dense 3 --direction polar -o "$dir/x.json"
grep_err "names the choices" "stereographic or equal-area"
check "equal-area direction" 0 "$rtf" fit "$dir/front.txt" --dense 5 --direction equal-area -o "$dir/ea.json"
grep_err "prints both direction errors" "pbrt-v4 reads them"
grep_file "the file keeps the parametrisation" '"equal-area"' "$dir/ea.json"
grep_file "and pbrt-v4's outdz" '"outdz"' "$dir/ea.json"
check "the model evaluates" 0 "$rtf" eval "$dir/ea.json" --lens fisheye10mm --rays 2000 --json
grep_file "eval reports a direction error" '"direction_mrad"' "$dir/out"
check "the nearest pbrt-v4 form" 0 "$rtf" model pbrt "$dir/ea.json" -o "$dir/pb.json"
grep_err "says what it costs" "direction dropped: on the training rays"
n=$((n + 1)); if grep -q '"outu"' "$dir/pb.json"; then echo "not ok $n - no (u, v) left"; fails=$((fails + 1)); else echo "ok $n - no (u, v) left"; fi
grep_file "and the cost recorded" '"direction_exported"' "$dir/pb.json"
check "the export evaluates" 0 "$rtf" eval "$dir/pb.json" --lens fisheye10mm --rays 2000 --json
check "refine does not combine with a parametrised direction" 1 "$rtf" fit "$dir/front.txt" --dense 3 --direction stereographic --refine 1000 -o "$dir/x.json"
check "choose takes an output surface" 2 "$rtf" choose fisheye10mm --sensor-mm 4,4 --pixel-um 4 --output-surface cube -o "$dir/c.json"
grep_err "and checks it" "output-surface: .cube. is not"
finish
