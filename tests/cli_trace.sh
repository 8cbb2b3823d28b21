#!/bin/sh
# cli_trace.sh: `rtf trace` from the command line: help, usage errors (exit 2),
# runtime failures (exit 1), and a small data set in both formats that reads
# back with the counts the plan gives. Speaks TAP.
. "${top_srcdir:-.}/tests/cli_common.sh"

check "--help exits 0" 0 "$rtf" trace --help
grep_file "help names the options" "--output-surface" "$dir/out"
check "no lens is a usage error" 2 "$rtf" trace
check "unknown option is a usage error" 2 "$rtf" trace dgauss28deg --frobnicate
grep_err "message names the option" "rtf trace: unknown option '--frobnicate'"
check "bad number is a usage error" 2 "$rtf" trace dgauss28deg --heights 2x
grep_err "message names the value" "'2x'"
check "bad format is a usage error" 2 "$rtf" trace dgauss28deg --format csv
check "sphere and front exclude each other" 2 "$rtf" trace dgauss28deg --output-sphere 20 --output-surface front
check "missing lens is a runtime failure" 1 "$rtf" trace no-such-lens -o "$dir/x.txt"
check "unwritable output is a runtime failure" 1 "$rtf" trace dgauss28deg --heights 2 --rings 1 -o "$dir/no/such/x.txt"
# Checked before the work: the paper's full plan with --progress reports no
# tracing at all, only the missing folder; a folder as the output likewise.
check "output checked before tracing" 1 "$rtf" trace dgauss28deg --progress -o "$dir/no/such/x.txt"
grep_err "names the missing folder" "folder $dir/no/such: No such file"
n=$((n + 1))
if grep -q "tracing\|pupil" "$dir/err"; then echo "not ok $n - traced before failing"; sed 's/^/# /' "$dir/err"; fails=$((fails + 1))
else echo "ok $n - nothing traced before the output check"; fi
check "a folder is no output file" 1 "$rtf" trace dgauss28deg --progress -o "$dir"
grep_err "says it is a folder" "is a folder, not a file"
check "small text set" 0 "$rtf" trace dgauss28deg --heights 3 --rings 2 -o "$dir/r.txt"
# 3 heights x (centre + 18 + 36 rays on rings 1, 2) = 165 rows.
n=$((n + 1))
rows=$(grep -c -v -e '^#' -e '^Count' "$dir/r.txt")
if [ "$rows" -eq 165 ]; then echo "ok $n - 165 rows"; else echo "not ok $n - $rows rows, wanted 165"; fails=$((fails + 1)); fi
check "small binary set" 0 "$rtf" trace dgauss28deg --heights 3 --rings 2 -o "$dir/r.bin"
n=$((n + 1))
size=$(wc -c <"$dir/r.bin")
# header 136 + name "Dgauss.28deg.zemax" (18) + 165 rays x 101 bytes
if [ "$size" -eq $((136 + 18 + 165 * 101)) ]; then echo "ok $n - binary size"; else echo "not ok $n - binary size $size"; fails=$((fails + 1)); fi
check "sphere output and offsets" 0 "$rtf" trace wideangle200deg --heights 2 --rings 1 --output-surface sphere:20,1 --input-offset 0.5 --max-height 0.3 --format text -o "$dir/s.txt"
n=$((n + 1))
if grep -q '^# output: sphere 20 1$' "$dir/s.txt" && grep -q '^# planeoffsetinput_mm: 0.5$' "$dir/s.txt"; then
  echo "ok $n - metadata lines"; else echo "not ok $n - metadata lines"; fails=$((fails + 1)); fi
finish
