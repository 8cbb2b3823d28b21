#!/bin/sh
# cli_choose.sh: `rtf choose`: usage errors, and the property the command is
# for: on the same lens and sensor, larger pixels give a model that costs no
# more, and here strictly less (coarse data set, dense candidates only, so it
# runs in seconds). Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"
OMP_NUM_THREADS=1
export OMP_NUM_THREADS
check "--help exits 0" 0 "$rtf" choose --help
check "no sensor is a usage error" 2 "$rtf" choose dgauss28deg --pixel-um 4 -o "$dir/m.json"
check "one sensor size is a usage error" 2 "$rtf" choose dgauss28deg --sensor-mm 36 --pixel-um 4 -o "$dir/m.json"
check "no pixel is a usage error" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 -o "$dir/m.json"
check "no output is a usage error" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 4
# The output's folder is checked before the data set is traced, not after
# minutes of fitting.
check "missing output folder fails at once" 1 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 4 -o "$dir/no/such/m.json"
grep_err "names the folder" "folder $dir/no/such: No such file"
absent "nothing traced first" "$dir/err" "data set"
# 8 x 8 data set (5192 rays), 200 rays per pixel, 41 ESF positions.
coarse="--heights 8 --rings 8 --rays-per-pixel 200 --esf-points 41 --eval-rays 2000 --no-sparse"
ops() { sed -n 's/^chose .*): \([0-9]*\) operations per ray.*/\1/p' "$1"; }
# shellcheck disable=SC2086
check "24 um pixels: a model is chosen" 0 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 $coarse -o "$dir/m24.json"
cp "$dir/out" "$dir/c24"
cp "$dir/err" "$dir/c24.err"
# shellcheck disable=SC2086
check "64 um pixels: a model is chosen" 0 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 64 $coarse -o "$dir/m64.json"
cp "$dir/out" "$dir/c64"
o24=$(ops "$dir/c24"); o64=$(ops "$dir/c64")
if [ -n "$o24" ] && [ -n "$o64" ] && [ "$o64" -lt "$o24" ]; then pass "larger pixels, smaller model ($o64 < $o24 ops per ray)"
else fail "larger pixels, smaller model (64 um: '$o64', 24 um: '$o24' ops)"; sed 's/^/# /' "$dir/c24" "$dir/c64"; fi
if grep -q '^why: ' "$dir/c24" && grep -q 'too coarse' "$dir/c24"; then pass "says why and lists the runners-up"; else fail "says why"; fi
# Every candidate shares the data set's planes, output surface and fitted
# height, so the held-out rays are traced once for all of them (evaluate.h).
nc=$(grep -c -e ' too coarse$' -e ' chosen$' "$dir/c24"); nh=$(grep -c 'held-out rays from the sensor: .* traced once' "$dir/c24.err")
if [ "$nc" -gt 1 ] && [ "$nh" -eq 1 ] && ! grep -q 'held-out rays from the sensor: .* traced again' "$dir/c24.err"; then
  pass "held-out rays traced once for $nc candidates"
else fail "held-out rays: $nh sets for $nc candidates"; sed 's/^/# /' "$dir/c24.err"; fi
if [ -s "$dir/m24.json" ] && grep -q '"raypass"' "$dir/m24.json"; then pass "model written"; else fail "model written"; fi
# A tolerance nothing can meet: a runtime failure that says how close it came
# (or, here, that the ESF cannot be made quiet enough to judge at all).
# shellcheck disable=SC2086
check "impossible tolerance fails" 1 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --tolerance 0.0001 --max-dense 3 $coarse -o "$dir/none.json"
if grep -q 'no model meets\|no model can be judged' "$dir/err" && [ ! -e "$dir/none.json" ]; then pass "no file, message says why"; else fail "no file, message"; fi
if grep -q 'choose: choose:' "$dir/err"; then fail "command name doubled"; sed 's/^/# /' "$dir/err"; else pass "command name said once"; fi
# The ESF judge is never noisier than a quarter of the tolerance: the shifts
# the verdicts rested on move by at most 0.25 x 0.25 px between seeds, and so
# does every ESF noise in the table of a candidate within the position
# tolerance (the chosen one is).
floor=$(sed -n 's/.*move by at most \([0-9.e+-]*\) px with other seeds.*/\1/p' "$dir/c24")
if [ -n "$floor" ] && awk -v f="$floor" 'BEGIN { exit !(f <= 0.0625) }'; then pass "ESF noise $floor px <= tolerance / 4"
else fail "ESF noise '$floor' px <= tolerance / 4"; sed 's/^/# /' "$dir/c24"; fi
cn=$(awk '$NF == "chosen" { print $5 }' "$dir/c24")
if [ -n "$cn" ] && awk -v f="$cn" 'BEGIN { exit !(f <= 0.0625) }'; then pass "chosen model's ESF noise $cn px <= tolerance / 4"
else fail "chosen model's ESF noise '$cn' px"; sed 's/^/# /' "$dir/c24"; fi
# auto (the default) records its choice and the runners-up in the provenance.
if grep -q '"raypass_auto"' "$dir/m24.json" && grep -q '"heldout_misclassified"' "$dir/m24.json"; then pass "auto choice in the provenance"
else fail "auto choice in the provenance"; fi
# --tolerance is the old spelling of --tol-pixels: it works and says so; the
# library's own "choose:" is not repeated after "rtf choose:".
if grep -q 'old spelling of --tol-pixels' "$dir/err"; then pass "--tolerance names what replaces it"; else fail "--tolerance note"; sed 's/^/# /' "$dir/err"; fi
check "--tol-pixels takes the tolerance" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --tol-pixels x -o "$dir/x.json"
if grep -q -- "--tol-pixels: 'x' is not a finite number" "$dir/err"; then pass "--tol-pixels message"; else fail "--tol-pixels message"; fi
check "--sparse takes registry names" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --sparse lars -o "$dir/x.json"
if grep -q -- "--sparse: 'lars' is not ols or omp" "$dir/err"; then pass "--sparse message"; else fail "--sparse message"; sed 's/^/# /' "$dir/err"; fi
# Several ray-pass functions: each is tried, the cheapest model over all wins.
check "unknown ray-pass is a usage error" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --raypass circles,squares -o "$dir/x.json"
check "a ray-pass named twice is a usage error" 2 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --raypass circles,circles -o "$dir/x.json"
# shellcheck disable=SC2086
check "two ray-pass functions" 0 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --raypass minimalellipse,circles $coarse -o "$dir/m2.json"
o2=$(ops "$dir/out")
if grep -q ',circles ' "$dir/out" && grep -q ',minimalellipse ' "$dir/out" && [ -n "$o2" ]; then
  pass "both tried"
else fail "both tried ('$o2' ops)"; sed 's/^/# /' "$dir/out"; fi
# A sensor larger than the lens's image circle is judged over the circle and
# said so (the Petzval's light ends 31.9 mm from the axis at a 1 m focus; an
# 80 x 60 mm sensor reaches 50 mm), not refused.
# shellcheck disable=SC2086
check "sensor beyond the image circle: judged over the circle" 0 "$rtf" choose petzval --sensor-mm 80,60 --pixel-um 64 $coarse -o "$dir/pz.json"
if grep -q "the 80 x 60 mm sensor (half-diagonal 50 mm) is larger than the lens's image circle (radius 3[0-9.]* mm" "$dir/err" &&
   grep -q "^note: the sensor's half-diagonal 50 mm exceeds the lens's image circle; judged over its radius 3[0-9.]* mm" "$dir/out"; then
  pass "image circle named on stderr and in the summary"
else fail "image circle message"; sed 's/^/# /' "$dir/err" "$dir/out"; fi
if grep -q 'film position' "$dir/err"; then fail "no message about film positions"; else pass "no message about film positions"; fi
# The Tessar on a 76.55 x 51.03 mm sensor at 2 um pixels: the data set holds
# only the rays the sensor sends (its whole pupil also holds rays that leave
# its second element near grazing, which no polynomial of these degrees
# follows: 14 px position RMS at dense 11 before), and a dense model of degree
# 9 or less meets 0.25 px (8 x 8 data set; dense 7 here, 0.12 px).
# shellcheck disable=SC2086
check "tessar at 2 um: a model on the sensor's rays" 0 "$rtf" choose tessar --sensor-mm 76.55,51.03 --pixel-um 2 $coarse --max-dense 11 -o "$dir/ts.json"
d=$(sed -n 's/^chose .*(dense,\([0-9]*\),.*/\1/p' "$dir/out")
if [ -n "$d" ] && [ "$d" -le 9 ] && [ -s "$dir/ts.json" ]; then pass "tessar: dense degree $d <= 9"
else fail "tessar: dense degree '$d'"; sed 's/^/# /' "$dir/out" "$dir/err"; fi
# rtf eval --sensor-mm judges as choose did: rays from the sensor (film
# focused at 1 m), as many passing ones, the same seed: the same position
# RMS as choose's table. Over the whole direction box the same model is
# asked for rays no film point sends, where it never was fitted.
pos_px=$(awk '$NF == "chosen" { print $3 }' "$dir/out")
check "eval --sensor-mm" 0 "$rtf" eval "$dir/ts.json" --lens tessar --sensor-mm 76.55,51.03 --eval-rays 2000 --json
sens=$(sed -n 's/^  "position_um": {"rms": \([0-9.e+-]*\).*/\1/p' "$dir/out")
check "eval over the box" 0 "$rtf" eval "$dir/ts.json" --lens tessar --eval-rays 2000 --json
box=$(sed -n 's/^  "position_um": {"rms": \([0-9.e+-]*\).*/\1/p' "$dir/out")
# choose prints 3 significant digits of the RMS in 2 um pixels
if [ -n "$sens" ] && [ -n "$pos_px" ] && awk -v s="$sens" -v p="$pos_px" 'BEGIN { d = s / 2 - p; exit !(d < 0.0051 * p && d > -0.0051 * p) }'; then
  pass "eval --sensor-mm gives choose's held-out RMS ($sens um = $pos_px px)"
else fail "eval --sensor-mm '$sens' um against choose's '$pos_px' px"; fi
if [ -n "$box" ] && awk -v s="$sens" -v b="$box" 'BEGIN { exit !(b > 10 * s) }'; then pass "the box holds rays the sensor does not send ($box um)"
else fail "box '$box' um against sensor '$sens' um"; fi
check "eval --sensor-mm needs --lens" 2 "$rtf" eval "$dir/ts.json" "$dir/none.bin" --sensor-mm 36,24
check "eval --film-distance needs --sensor-mm" 2 "$rtf" eval "$dir/ts.json" --lens tessar --film-distance 100
check "eval --sensor-mm excludes --domain-scale" 2 "$rtf" eval "$dir/ts.json" --lens tessar --sensor-mm 36,24 --domain-scale 2
check "eval --sensor-mm takes two sizes" 2 "$rtf" eval "$dir/ts.json" --lens tessar --sensor-mm 36
# The same by hand: rtf trace --sensor-mm samples the rays the sensor sends
# (recorded in the file's plan), and a dense 9 fit to them is within 1 um on
# those rays (measured 0.06 um at dense 11 on the full plan), where the same
# fit to the whole pupil up to the same height is off by more than 5 um
# (measured 17.8 um at dense 11): the whole pupil holds the near-grazing rays.
check "trace --sensor-mm" 0 "$rtf" trace tessar --sensor-mm 86.53,57.69 --heights 11 --rings 10 -o "$dir/tsens.txt"
grep_file "the film disc in the plan" "film_distance_mm 102.28[0-9]* film_radius_mm 51.99[0-9]*" "$dir/tsens.txt"
hmax=$(sed -n 's/.*max_height_mm \([0-9.e+-]*\).*/\1/p' "$dir/tsens.txt")
check "trace the whole pupil" 0 "$rtf" trace tessar --heights 11 --rings 10 --max-height "$hmax" -o "$dir/twhole.txt"
check "fit the sensor's rays" 0 "$rtf" fit "$dir/tsens.txt" --dense 9 -o "$dir/tsens.json"
check "fit the whole pupil" 0 "$rtf" fit "$dir/twhole.txt" --dense 9 -o "$dir/twhole.json"
check "eval the sensor's fit" 0 "$rtf" eval "$dir/tsens.json" --lens tessar --sensor-mm 86.53,57.69 --eval-rays 4000 --json
es=$(sed -n 's/^  "position_um": {"rms": \([0-9.e+-]*\).*/\1/p' "$dir/out")
check "eval the whole pupil's fit" 0 "$rtf" eval "$dir/twhole.json" --lens tessar --sensor-mm 86.53,57.69 --eval-rays 4000 --json
ew=$(sed -n 's/^  "position_um": {"rms": \([0-9.e+-]*\).*/\1/p' "$dir/out")
if [ -n "$es" ] && [ -n "$ew" ] && awk -v s="$es" -v w="$ew" 'BEGIN { exit !(s < 1 && w > 5) }'; then
  pass "on the sensor's rays: fit to them $es um, fit to the whole pupil $ew um"
else fail "sensor fit '$es' um < 1, whole-pupil fit '$ew' um > 5"; fi
check "trace --film-distance needs --sensor-mm" 2 "$rtf" trace tessar --film-distance 100 -o "$dir/x.txt"
check "trace --sensor-mm takes two sizes" 2 "$rtf" trace tessar --sensor-mm 36 -o "$dir/x.txt"
# A lens limited by the polynomials over this (coarse) data set: the phone
# test lens, whose outer field leaves its rear element's front face up to 83
# degrees from the normal, falls from 4.9 to 4.7 px position RMS between
# dense 9 and 11 at 2 um pixels (8 x 8 data set); choose says the rate will
# not get there, names the best, the pixel that would do, exits 1 and writes
# nothing.
# shellcheck disable=SC2086
check "phone-asph-test dense only at 2 um: no model, exit 1" 1 "$rtf" choose phone-asph-test --sensor-mm 4.493,2.995 --pixel-um 2 $coarse --max-dense 11 -o "$dir/ph.json"
if grep -q 'no model meets 0.25 px on 2 um pixels: the position RMS \(stops falling\|falls too slowly to get there, [0-9]* more such steps\) (dense,9,[0-9]*,auto [0-9.]* px, dense,11,[0-9]*,auto [0-9.]* px; best [0-9.]* px = [0-9.]* um)' "$dir/err" &&
   grep -q 'more terms will not do; pixels of [0-9.]* um or more would' "$dir/err" && [ ! -e "$dir/ph.json" ]; then
  pass "says the lens is beyond the polynomials, the best and the pixel that would do; no file"
else fail "lens-limit message"; sed 's/^/# /' "$dir/err"; fi
# The sparse models plateau over the degree-15 dictionary (phone test lens,
# budgets 30 and 40): choose raises the dictionary to degree 21, tries the
# budgets again, finds a model there and says so; with --max-raised-degree 15
# it does not, and the message points to --max-degree.
sparse="--heights 8 --rings 8 --rays-per-pixel 200 --esf-points 41 --eval-rays 2000 --max-dense 1"
# shellcheck disable=SC2086
check "plateau: dictionary raised to degree 21, a model" 0 "$rtf" choose phone-asph-test --sensor-mm 4.493,2.995 --pixel-um 2 --tol-pixels 0.6 $sparse --terms 30,40 -o "$dir/r21.json"
if grep -q '^chose .*(ols,21,' "$dir/out" && grep -q '^note: nothing met the tolerance over the degree-15 dictionary .* tried again over a degree-21 one' "$dir/out" &&
   grep -q 'stopped falling above 0.6 px with a degree-15 dictionary: trying a degree-21 one' "$dir/err"; then
  pass "raised degree chosen and said"
else fail "raised degree"; sed 's/^/# /' "$dir/out" "$dir/err"; fi
# shellcheck disable=SC2086
check "plateau, --max-raised-degree 15: no model" 1 "$rtf" choose phone-asph-test --sensor-mm 4.493,2.995 --pixel-um 2 --tol-pixels 0.6 $sparse --terms 30,40 --max-raised-degree 15 -o "$dir/r15.json"
if grep -q '(a --max-degree above 15 may)' "$dir/err" && ! grep -q 'trying a degree' "$dir/err"; then pass "not raised, points to --max-degree"
else fail "not raised"; sed 's/^/# /' "$dir/err"; fi
# Held-out error that grows with the budget over a data set this small is
# said to be the data set's, not the lens's.
# shellcheck disable=SC2086
check "more terms, worse: no model" 1 "$rtf" choose phone-asph-test --sensor-mm 4.493,2.995 --pixel-um 2 $sparse --terms 40,60 -o "$dir/rise.json"
if grep -q 'the position RMS rises with more terms (ols,21,40,auto [0-9.]* px, ols,21,60,auto [0-9.]* px; best [0-9.]* px = [0-9.]* um, not even over a dictionary raised from degree 15 to 21): they fit the data set.s samples, not the lens, so a data set of more --heights and --rings may reach it' "$dir/err"; then
  pass "says the data set is too small"
else fail "rising message"; sed 's/^/# /' "$dir/err"; fi
# Stopped by the search, not the lens: dense 1 to 3 falls fifteenfold, and
# the message says more terms may reach it.
# shellcheck disable=SC2086
check "search too short: exit 1" 1 "$rtf" choose dgauss28deg --sensor-mm 36,24 --pixel-um 24 --max-dense 3 $coarse -o "$dir/sh.json"
if grep -q 'no model meets 0.25 px on 24 um pixels: the best position RMS was [0-9.]* px ([0-9.]* um, dense,3,[0-9]*,auto), still falling with more terms: a larger --max-dense or --terms may reach it' "$dir/err"; then
  pass "says a longer search may do"
else fail "search-limit message"; sed 's/^/# /' "$dir/err"; fi
finish
