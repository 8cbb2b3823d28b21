#!/bin/sh
# cli_wide.sh: wide fields from the command line: the output surface chosen
# and said by trace and fit, the absurd-fit stop and its way out, the
# direction parametrisation's flag and what the file keeps; a wide-angle
# prescription written here (not shipped) gets a sane output surface from
# trace, fit and choose, judged against its exact trace. Speaks TAP.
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

# A wide-angle lens none of the shipped files is: a retrofocus written for
# this test (a strong negative front meniscus, a positive group, the stop, a
# cemented-like pair and a field lens; f = 5.6 mm, back focus 9.6 mm, rays
# leave up to 71 deg from the axis). Its output surface must be chosen for it
# and the models judged against its exact trace (rtf eval --lens).
cat >"$dir/retro.dat" <<'LENS'
# retrofocus for cli_wide.sh, pbrt "realistic" format, scene -> film:
# radius thickness ior aperture-diameter (mm)
28	2	1.62	50
8	10	1	15.5
-40	2	1.62	13
20	3	1	12
22	5	1.75	12
-30	4	1	12
0	2	0	5
18	4	1.62	8
-8	1.2	1.8	8
-30	1	1	8
40	3	1.62	10
-15	0	1	10
LENS
rms() { # rms KEY FILE: the rms of KEY in rtf eval --json output
  sed -n "s/.*\"$1\": *{\"rms\": *\([^,}]*\).*/\1/p" "$2" | head -1
}
plan="--heights 11 --rings 8"
check "retrofocus traced on the default surface" 0 "$rtf" trace "$dir/retro.dat" $plan -o "$dir/rf.txt"
grep_err "the front surface, said" "output surface: front"
check "retrofocus traced to a plane on request" 0 "$rtf" trace "$dir/retro.dat" $plan --output-surface plane -o "$dir/rp.txt"
check "dense 7 on the front-surface data" 0 "$rtf" fit "$dir/rf.txt" --dense 7 -o "$dir/rf7.json"
check "judged against the exact lens" 0 "$rtf" eval "$dir/rf7.json" --lens "$dir/retro.dat" --eval-rays 4000 --json
cp "$dir/out" "$dir/rf7.eval"
# Measured 0.82 um and 0.025 mrad RMS on these 4000 held-out rays (seed 1);
# the limits allow 2.5 and 4 times that for other builds' rounding in the
# fit, and are far below what a plane gives (below).
below "front: position RMS against the exact trace (um)" "$(rms position_um "$dir/rf7.eval")" 2
below "front: direction RMS against the exact trace (mrad)" "$(rms direction_mrad "$dir/rf7.eval")" 0.1
check "dense 7 on the plane data" 0 "$rtf" fit "$dir/rp.txt" --dense 7 -o "$dir/rp7.json"
grep_err "moves them to a sphere about the entrance pupil" "output surface: sphere of radius .* about the entrance pupil"
check "the sphere model judged against the exact lens" 0 "$rtf" eval "$dir/rp7.json" --lens "$dir/retro.dat" --eval-rays 4000 --json
cp "$dir/out" "$dir/rp7.eval"
# Measured 1.07 um: the sphere is as good a place to end rays as the front
# surface (same limit).
below "sphere: position RMS against the exact trace (um)" "$(rms position_um "$dir/rp7.eval")" 2
check "dense 7 kept on the plane" 0 "$rtf" fit "$dir/rp.txt" --dense 7 --output-surface data --no-check -o "$dir/rq7.json"
check "the plane model judged against the exact lens" 0 "$rtf" eval "$dir/rq7.json" --lens "$dir/retro.dat" --eval-rays 4000 --json
cp "$dir/out" "$dir/rq7.eval"
# Measured 25.8 um: the same fit on the plane is 25 times worse, so the
# automatic choice is what makes the two above pass (at least 5 times).
pq=$(rms position_um "$dir/rq7.eval"); pp=$(rms position_um "$dir/rp7.eval")
below "the plane is worse than the chosen sphere (5 x sphere <= plane, um)" "$(awk -v a="$pp" 'BEGIN { print 5 * a }')" "$pq"
# rtf choose on it: the same surface, and the chosen model within the
# tolerance it claims when judged by the exact lens.
coarse="--heights 8 --rings 8 --rays-per-pixel 200 --esf-points 41 --eval-rays 2000 --no-sparse --max-dense 8"
check "rtf choose on the retrofocus" 0 "$rtf" choose "$dir/retro.dat" --sensor-mm 8,6 --pixel-um 10 $coarse -o "$dir/rc.json"
grep_err "chooses the front surface too" "output surface: front"
grep_file "and records it" "output-surface=front" "$dir/rc.json"
# On the rays the sensor sends, as choose fitted and judged it (the film
# focused at 1 m, choose's default).
check "the chosen model judged against the exact lens" 0 "$rtf" eval "$dir/rc.json" --lens "$dir/retro.dat" --sensor-mm 8,6 --eval-rays 4000 --json
cp "$dir/out" "$dir/rc.eval"
# choose held its position RMS to 0.25 px = 2.5 um on its own 2000 held-out
# rays from the sensor; twice that allows for the other draw of rays.
below "chosen: position RMS against the exact trace (um)" "$(rms position_um "$dir/rc.eval")" 5
finish
