#!/bin/sh
# check-tsan.sh: the threaded tests under ThreadSanitizer (`make check-tsan`).
# GCC's libgomp synchronises in ways TSan cannot see and gives false reports,
# so this builds a copy of the tree with clang and clang's libomp, and runs
# the programs with the Archer OMPT tool, which annotates OpenMP's barriers,
# locks and tasks for TSan. Suppressions (tests/tsan.supp) cover OpenBLAS's
# uninstrumented threads only. Any report fails the run.
set -u
src=$(cd "${1:-.}" && pwd)
tests=${TSAN_TESTS:-"tests/test_threads tests/test_render"}
archer=${ARCHER:-$(ls /usr/lib/llvm-*/lib/libarcher.so 2>/dev/null | tail -n 1)}
# TSAN_BUILD=DIR reuses (or keeps) a build there instead of a temporary one.
if [ -n "${TSAN_BUILD:-}" ] && [ -f "$TSAN_BUILD/config.status" ]; then
  copy=$TSAN_BUILD
  cd "$copy" && make -j2 $tests > build.log 2>&1 || { tail -n 30 build.log; exit 1; }
else
  copy=${TSAN_BUILD:-$(mktemp -d /tmp/rtf-tsan-XXXXXX)} || exit 99
  mkdir -p "$copy"
  [ -n "${TSAN_BUILD:-}" ] || trap 'rm -rf "$copy"' EXIT
  cd "$src" && git ls-files -z | tar --null -T - -cf - | tar -xf - -C "$copy" || exit 99
  cd "$copy" || exit 99
  san="-fsanitize=thread -fno-omit-frame-pointer"
  echo "== check-tsan: building with clang $san in $copy"
  { autoreconf -fi && ./configure -q CC=clang CXX=clang++ CFLAGS="-g -O1 $san" CXXFLAGS="-g -O1 $san" \
      LDFLAGS="$san" && make -j2 lib/librtf.la tests/libtcheck.la && make -j2 $tests; } > build.log 2>&1 || {
    tail -n 30 build.log; exit 1; }
fi
status=0
for t in $tests; do
  echo "== $t"
  OMP_TOOL_LIBRARIES=$archer TSAN_OPTIONS="suppressions=$src/tests/tsan.supp halt_on_error=0 exitcode=66" \
  RTF_LENS_PATH="$src/lenses" RTF_REFERENCE="$src/tests/reference" top_srcdir="$src" \
  CK_FORK=no CK_DEFAULT_TIMEOUT=3600 OMP_NUM_THREADS=4 ./$t > "$t.tsan.log" 2>&1
  st=$?
  grep -E '^(ok|not ok)' "$t.tsan.log" | sed 's/^/   /'
  if [ $st -ne 0 ] || grep -q 'WARNING: ThreadSanitizer' "$t.tsan.log"; then
    status=1
    if grep -q 'WARNING: ThreadSanitizer' "$t.tsan.log"; then
      grep -A 30 'WARNING: ThreadSanitizer' "$t.tsan.log" | head -n 80
    else tail -n 30 "$t.tsan.log"; fi
    echo "FAIL $t (exit $st)"
  fi
done
exit $status
