# cli_common.sh: what the command-line tests share, sourced first by each:
#   . "${top_srcdir:-.}/tests/cli_common.sh"
# `make check` sets top_srcdir and top_builddir (relative to the build folder,
# where the tests run; in a VPATH build the source tree is elsewhere), so a
# test run by hand from the source tree works too. Not a test itself.
#
# Sets:
#   rtf   the built tool, as an absolute path (tests may cd)
#   src   the source tree; ref its tests/reference
#   dir   a scratch folder /tmp/rtf-NAME-XXXXXX (NAME: the test's file name),
#         removed on exit
#   n, fails   TAP counters
# Defines the TAP helpers below; each prints one "ok N - ..." or
# "not ok N - ..." line and counts a failure. A test ends with `finish`,
# which prints the plan and gives the exit status.
src=${top_srcdir:-.}
ref=$src/tests/reference
rtf=$(cd "${top_builddir:-.}" && pwd)/tools/rtf
dir=$(mktemp -d "/tmp/rtf-$(basename "$0" .sh)-XXXXXX") || exit 99
trap 'rm -rf "$dir"' EXIT
n=0
fails=0

pass() { n=$((n + 1)); echo "ok $n - $1"; }
fail() { n=$((n + 1)); echo "not ok $n - $1"; fails=$((fails + 1)); }

# check DESCRIPTION EXPECTED-STATUS COMMAND...: run COMMAND with stdout in
# $dir/out and stderr in $dir/err; on a wrong status, show the stderr.
check() {
  desc=$1; want=$2; shift 2
  "$@" >"$dir/out" 2>"$dir/err"; got=$?
  if [ "$got" -eq "$want" ]; then pass "$desc"
  else fail "$desc (exit $got, wanted $want)"; sed 's/^/# /' "$dir/err"; fi
}
# ok_if DESCRIPTION COMMAND...: COMMAND (output untouched) succeeds.
ok_if() {
  desc=$1; shift
  if "$@"; then pass "$desc"; else fail "$desc"; fi
}
# assert DESCRIPTION SHELL-CONDITION: the condition, evaluated, holds.
assert() {
  if eval "$2"; then pass "$1"; else fail "$1"; fi
}
# grep_err DESCRIPTION PATTERN: the last check's stderr matches PATTERN.
grep_err() {
  if grep -q -- "$2" "$dir/err"; then pass "$1"; else fail "$1"; sed 's/^/# /' "$dir/err"; fi
}
# grep_file DESCRIPTION PATTERN FILE: FILE has a line matching PATTERN.
grep_file() {
  if grep -q -- "$2" "$3"; then pass "$1"; else fail "$1"; fi
}
# expect DESCRIPTION FILE PATTERN: the same, showing FILE when it has none.
expect() {
  if grep -q -- "$3" "$2"; then pass "$1"; else fail "$1"; sed 's/^/# /' "$2"; fi
}
# absent DESCRIPTION FILE PATTERN: FILE has no line matching PATTERN.
absent() {
  if grep -q -- "$3" "$2"; then fail "$1"; sed 's/^/# /' "$2"; else pass "$1"; fi
}
# below DESCRIPTION VALUE BOUND: VALUE is a number no larger than BOUND.
below() {
  if awk -v v="$2" -v b="$3" 'BEGIN {exit !(v != "" && v + 0 <= b + 0)}'; then pass "$1 ($2 <= $3)"
  else fail "$1 ($2 > $3)"; fi
}
# same DESCRIPTION FILE FILE: the two files are byte-identical.
same() {
  if cmp -s "$2" "$3"; then pass "$1"; else fail "$1"; diff "$2" "$3" | sed 's/^/# /'; fi
}
# finish: the TAP plan; the status is 0 when nothing failed.
finish() {
  echo "1..$n"
  [ "$fails" -eq 0 ]
}
