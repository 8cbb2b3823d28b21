#!/bin/sh
# cli_nothing_lost.sh: nothing half-written, nothing lost. A sweep killed
# (SIGKILL) in the middle resumes and gives the same sweep.csv as a run that
# was never interrupted; a write that fails (a full device, a folder that is
# not there) leaves the previous file as it was and says so. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"

tiny="dgauss28deg --dense 2-6 --sparse ols --terms 3,4,5,6,7,8 --max-degree 5 --heights 5 --rings 3 --rays-per-pixel 50 --eval-rays 8000 --esf-points 21 --ri-heights 9 --ri-grid 16 --timing-rays 256 --timing-seconds 0 --no-plot --no-table"
# shellcheck disable=SC2086
if "$rtf" sweep $tiny -o "$dir/straight" >/dev/null 2>"$dir/err"; then pass "uninterrupted sweep"; else fail "uninterrupted sweep"; sed 's/^/# /' "$dir/err"; fi

# Start the same sweep, kill it once two jobs have finished but before all
# have. Each of the 11 jobs takes about 0.2 s on a loaded 2-core machine and
# the poll is every 0.02 s, so the kill lands with most jobs still to run; a
# sweep that finished anyway, or no job within two minutes, is a failure, not
# a skip: the resume below would then prove nothing.
# shellcheck disable=SC2086
"$rtf" sweep $tiny -o "$dir/killed" >/dev/null 2>&1 &
pid=$!
i=0
while [ $i -lt 6000 ] && [ ! -e "$dir/killed/jobs/001.csv" ] && kill -0 "$pid" 2>/dev/null; do
  sleep 0.02; i=$((i + 1))
done
kill -9 "$pid" 2>/dev/null
wait "$pid" 2>/dev/null
killed=$?
done_jobs=$(ls "$dir/killed/jobs" 2>/dev/null | grep -c '\.csv$')
if [ "$killed" -ne 137 ]; then fail "killed part way: the sweep was not killed (exit $killed, $done_jobs of 11 jobs done)"
elif [ -e "$dir/killed/sweep.csv" ] || [ "$done_jobs" -ge 11 ]; then fail "killed part way: all 11 jobs done before the kill"
elif [ "$done_jobs" -lt 2 ]; then fail "killed part way: no second job within 120 s ($done_jobs done)"
else pass "killed part way ($done_jobs of 11 jobs done)"; fi
# No temporary file may be mistaken for a finished job.
stray=$(ls "$dir/killed/jobs" 2>/dev/null | grep -v '^[0-9]*\.csv$' | grep -vc 'tmp' )
if [ "$stray" -eq 0 ]; then pass "only whole job files (and temporaries) in jobs/"; else fail "stray files in jobs/"; fi
# shellcheck disable=SC2086
if "$rtf" sweep $tiny -o "$dir/killed" >/dev/null 2>"$dir/err"; then pass "resumed sweep"; else fail "resumed sweep"; sed 's/^/# /' "$dir/err"; fi
if cmp -s "$dir/straight/sweep.csv" "$dir/killed/sweep.csv"; then pass "resumed sweep.csv identical to the uninterrupted one"
else fail "resumed sweep.csv differs"; diff "$dir/straight/sweep.csv" "$dir/killed/sweep.csv" | sed 's/^/# /' | head -20; fi

# A failed write leaves the previous file intact.
ref="$src/tests/reference/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"
mkdir -p "$dir/out"
"$rtf" model set-stop "$src/tests/reference/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json" --scale 1 -o "$dir/out/m.json" 2>/dev/null
cp "$dir/out/m.json" "$dir/m.before"
# Standard output to a full device: exit 1 and a message, never silence.
if "$rtf" model info "$ref" --json >/dev/full 2>"$dir/err"; then fail "write to /dev/full reported"; else
  if grep -q "write" "$dir/err"; then pass "write to /dev/full fails with a message"; else fail "no message for /dev/full"; sed 's/^/# /' "$dir/err"; fi
fi
if "$rtf" relillum --lens dgauss28deg --points 4 --ri-grid 16 -o - >/dev/full 2>"$dir/err"; then fail "relillum to /dev/full reported"; else pass "relillum to /dev/full fails"; fi
# A target in a folder that does not exist: nothing created, the message names it.
if "$rtf" model set-stop "$src/tests/reference/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json" --scale 0.5 -o "$dir/out/no/such/m.json" 2>"$dir/err"; then
  fail "write into a missing folder reported"; else
  if grep -q "no/such/m.json" "$dir/err"; then pass "missing folder named"; else fail "missing folder not named"; fi
fi
# A failed save over an existing file (the path is a folder: rename fails)
# leaves no temporary file behind and the folder as it was.
mkdir -p "$dir/out/adir"
if "$rtf" model set-stop "$src/tests/reference/rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json" --scale 0.5 -o "$dir/out/adir" 2>"$dir/err"; then
  fail "saving onto a folder reported"; else pass "saving onto a folder fails"; fi
if [ -z "$(ls "$dir/out" | grep tmp)" ]; then pass "no temporary file left behind"; else fail "temporary files left: $(ls "$dir/out")"; fi
if cmp -s "$dir/out/m.json" "$dir/m.before"; then pass "the previous file is intact"; else fail "the previous file changed"; fi

finish
