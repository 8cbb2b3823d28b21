#!/bin/sh
# cli_sweep.sh: `rtf sweep` from the command line: usage errors, a tiny sweep
# (a few hundred rays, two dense degrees, two sparse budgets) writes the CSV
# header exactly; resuming after a job file is deleted, and spreading the jobs
# with --list-jobs / --job / --merge, give a sweep.csv identical to the straight
# run's; a folder refuses other parameters. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"

# A tiny sweep: 4 heights x 3 rings (436 rays), dictionary degree 5, coarse
# metrics, no timing loop. One thread keeps it fast on a loaded machine; the
# rows do not depend on it.
OMP_NUM_THREADS=1
export OMP_NUM_THREADS
tiny="dgauss28deg --dense 2,3 --sparse omp --terms 4,8 --max-degree 5 --heights 5 --rings 3
  --rays-per-pixel 50 --eval-rays 500 --esf-points 21 --ri-heights 9 --ri-grid 16
  --timing-rays 256 --timing-seconds 0 --no-plot --no-table"

check "--help exits 0" 0 "$rtf" sweep --help
if grep -q -- "--list-jobs" "$dir/out"; then pass "help names the options"; else fail "help names the options"; fi
check "no lens is a usage error" 2 "$rtf" sweep -o "$dir/x"
check "no folder is a usage error" 2 "$rtf" sweep dgauss28deg
check "bad range is a usage error" 2 "$rtf" sweep dgauss28deg --terms 5-x -o "$dir/x"
grep_err "message names the option" "--terms"
check "bad ray-pass is a usage error" 2 "$rtf" sweep dgauss28deg --raypass squares -o "$dir/x"
check "--job and --merge exclude each other" 2 "$rtf" sweep dgauss28deg --job 1 --merge -o "$dir/x"
check "bad output surface is a usage error" 2 "$rtf" sweep dgauss28deg --output-surface cube -o "$dir/x"
check "sphere needs a positive radius" 2 "$rtf" sweep dgauss28deg --output-surface sphere:-3 -o "$dir/x"
grep_err "message names the radius" "radius"
check "missing lens is a runtime failure" 1 "$rtf" sweep no-such-lens --dense 2 -o "$dir/x"

# shellcheck disable=SC2086
check "straight run" 0 "$rtf" sweep $tiny -o "$dir/a"
grep_err "progress numbers jobs from 0, as --job does" "job 0 (of 0..3) dense degree 2"
grep_err "progress names the last job" "job 3 (of 0..3) omp"
# shellcheck disable=SC2086
check "sweep ending on a sphere" 0 "$rtf" sweep $tiny --output-surface sphere:30,5 --no-plot --no-table -o "$dir/sph"
if grep -q -- '--output-surface sphere:30,5' "$dir/sph/sweep.csv" && grep -q '"sphere"' "$dir/sph/models/000.json"; then
  pass "sphere recorded in the command and the models"; else fail "sphere not recorded"; fi
# sweep.conf, which decides whether a folder may be resumed, holds the
# parameters in the library's words (no command line) and each job's recipe
# in its text form, the output surface with it.
if grep -q '^lens: dgauss28deg$' "$dir/sph/sweep.conf" && ! grep -q -- '--' "$dir/sph/sweep.conf" &&
   grep -q '^job 0: dense=2 basis=monomial parity=on raypass=auto raypass-distance=17 output-surface=sphere:30,5$' "$dir/sph/sweep.conf" &&
   grep -q '^job 3: sparse=omp max-degree=5 terms=8 ' "$dir/sph/sweep.conf"; then
  pass "sweep.conf: output surface and recipes"; else fail "sweep.conf"; sed 's/^/# /' "$dir/sph/sweep.conf"; fi
header='method,degree,terms,raypass,ops_per_ray,pos_rms_um,dir_rms_mrad,esf_rmse_1,esf_rmse_2,ri_rmse,size_bytes'
if [ "$(grep -v '^#' "$dir/a/sweep.csv" | head -1)" = "$header" ]; then pass "sweep.csv header"; else fail "sweep.csv header"; fi
if grep -q '^# command: rtf sweep dgauss28deg' "$dir/a/sweep.csv" && grep -q '^# seed: 1$' "$dir/a/sweep.csv" &&
   grep -q '^# raytransfer ' "$dir/a/sweep.csv"; then pass "comment lines: version, command, seed"; else fail "comment lines"; fi
if [ "$(grep -v '^#' "$dir/a/timings.csv" | head -1)" = "method,degree,terms,raypass,ns_per_ray,exact_ns_per_ray" ]; then
  pass "timings.csv header"; else fail "timings.csv header"; fi
rows=$(grep -c -v -e '^#' -e '^method' "$dir/a/sweep.csv")
if [ "$rows" -eq 4 ]; then pass "4 rows (2 degrees + 2 budgets)"; else fail "$rows rows, wanted 4"; fi
# Every row has 11 fields, the first four naming the job in order.
jobs=$(grep -v -e '^#' -e '^method' "$dir/a/sweep.csv" | cut -d, -f1,2,4 | tr '\n' ' ')
if [ "$jobs" = "dense,2,auto dense,3,auto omp,5,auto omp,5,auto " ]; then
  pass "job order"; else fail "job order: $jobs"; fi
bad=$(grep -v -e '^#' -e '^method' "$dir/a/sweep.csv" | awk -F, 'NF != 11' | wc -l)
if [ "$bad" -eq 0 ]; then pass "11 fields per row"; else fail "$bad rows without 11 fields"; fi
# A higher dense degree fits these rays better (the lens is smooth; cubic
# terms matter at f/2): the sweep measures what it fitted.
p2=$(grep '^dense,2,' "$dir/a/sweep.csv" | cut -d, -f6); p3=$(grep '^dense,3,' "$dir/a/sweep.csv" | cut -d, -f6)
if awk -v a="$p2" -v b="$p3" 'BEGIN { exit !(b < a) }'; then pass "degree 3 beats degree 2 ($p3 < $p2 um)"; else fail "degree 3 ($p3) vs 2 ($p2)"; fi
if [ -s "$dir/a/models/003.json" ]; then pass "models kept"; else fail "models kept"; fi
cp "$dir/a/sweep.csv" "$dir/a.csv"

rm "$dir/a/jobs/002.csv" "$dir/a/sweep.csv"
# shellcheck disable=SC2086
check "resumed run" 0 "$rtf" sweep $tiny -o "$dir/a/"
grep_err "resume says what it found" "3 of 4 jobs already done"
if grep -q '//' "$dir/err"; then fail "a folder given as DIR/ prints DIR//"; sed 's/^/# /' "$dir/err"; else pass "no DIR// in messages"; fi
same "resumed sweep.csv is identical" "$dir/a.csv" "$dir/a/sweep.csv"

# shellcheck disable=SC2086
check "list jobs" 0 "$rtf" sweep $tiny -o "$dir/b" --list-jobs
if [ "$(wc -l <"$dir/out")" -eq 4 ] && [ "$(cut -f1 "$dir/out" | tr '\n' ' ')" = "0 1 2 3 " ]; then
  pass "four jobs listed"; else fail "jobs listed:"; sed 's/^/# /' "$dir/out"; fi
# shellcheck disable=SC2086
check "merge before the jobs ran fails" 1 "$rtf" sweep $tiny -o "$dir/b" --merge
grep_err "merge names what is missing" "4 of 4 jobs not run yet"
for j in 3 1 0 2; do
  # shellcheck disable=SC2086
  check "job $j" 0 "$rtf" sweep $tiny -o "$dir/b" --job $j
done
# shellcheck disable=SC2086
check "job out of range" 2 "$rtf" sweep $tiny -o "$dir/b" --job 4
# shellcheck disable=SC2086
check "merge" 0 "$rtf" sweep $tiny -o "$dir/b" --merge
same "spread sweep.csv is identical" "$dir/a.csv" "$dir/b/sweep.csv"

check "other parameters in the same folder are refused" 1 "$rtf" sweep dgauss28deg --dense 2 -o "$dir/a"
grep_err "message says why" "other parameters"
finish
