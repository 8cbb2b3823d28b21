# raytransfer: one non-recursive Makefile; each area of the tree adds its own
# sources, tests and tools in mk/<area>.am so that work on one area never
# touches another's lines.
ACLOCAL_AMFLAGS = -I m4

# FP_CFLAGS: nothing reads errno after a math function and nothing enables
# floating-point traps, so sqrt and divisions under a condition may be
# vectorised; neither flag changes a computed value.
FP_CFLAGS = -fno-math-errno -fno-trapping-math
# -Werror=int-conversion: rtf_error_prefix takes the status before the format,
# and a call in the older form (err, "fmt", ...) must not build.
AM_CFLAGS = -std=gnu11 -Wall -Wextra -Werror=int-conversion $(OPENMP_CFLAGS) $(WARN_CFLAGS) $(FP_CFLAGS)
AM_CPPFLAGS = -I$(top_srcdir)/lib -DRTF_DATADIR='"$(pkgdatadir)"' -DRTF_SRC_LENSES='"$(abs_top_srcdir)/lenses"'

lib_LTLIBRARIES = lib/librtf.la
lib_librtf_la_SOURCES =
lib_librtf_la_CPPFLAGS = $(AM_CPPFLAGS) $(JANSSON_CFLAGS) $(PNG_CFLAGS) $(LAPACKE_CFLAGS) $(CERES_CFLAGS)
lib_librtf_la_CXXFLAGS = -std=gnu++17 -Wall -Wextra $(OPENMP_CXXFLAGS)
# libtool links a library with a C++ file through the C++ driver, which drops
# AM_CFLAGS: OpenMP must be named here too or it silently disappears.
lib_librtf_la_LDFLAGS = -version-info 0:0:0 -export-symbols-regex '^rtf_' $(OPENMP_CFLAGS)
lib_librtf_la_LIBADD = $(JANSSON_LIBS) $(PNG_LIBS) $(LAPACKE_LIBS) $(BLAS_LIBS) $(FLANN_LIBS) $(CERES_LIBS) -ldl -lm

pkginclude_HEADERS =
pkgconfig_DATA = raytransfer.pc

bin_PROGRAMS = tools/rtf
tools_rtf_SOURCES = tools/rtf.c tools/cli.c tools/cli.h tools/cli_warn.c tools/cli_warn.h \
  tools/cli_out.c tools/cli_out.h tools/commands.h
tools_rtf_LDADD = lib/librtf.la $(JANSSON_LIBS) -lm
tools_rtf_CPPFLAGS = $(AM_CPPFLAGS) $(JANSSON_CFLAGS)

# Tests: Check programs that speak TAP, run through automake's TAP driver.
LOG_DRIVER = env AM_TAP_AWK='$(AWK)' $(SHELL) $(top_srcdir)/build-aux/tap-driver.sh
TEST_LOG_DRIVER = $(LOG_DRIVER)
SH_LOG_DRIVER = $(LOG_DRIVER)
TEST_EXTENSIONS = .sh
AM_TESTS_ENVIRONMENT = top_srcdir='$(top_srcdir)'; top_builddir='$(top_builddir)'; \
  RTF_LENS_PATH='$(abs_top_srcdir)/lenses'; RTF_REFERENCE='$(abs_top_srcdir)/tests/reference'; \
  CK_DEFAULT_TIMEOUT=$${CK_DEFAULT_TIMEOUT:-900}; CC='$(CC)'; \
  export top_srcdir top_builddir RTF_LENS_PATH RTF_REFERENCE CK_DEFAULT_TIMEOUT CC;
check_PROGRAMS =
check_LTLIBRARIES = tests/libtcheck.la
tests_libtcheck_la_SOURCES = tests/tcheck.c tests/tcheck.h
tests_libtcheck_la_CFLAGS = $(AM_CFLAGS) $(CHECK_CFLAGS) $(JANSSON_CFLAGS)
# tcheck_generated compiles generated C with the compiler this tree is built with.
tests_libtcheck_la_CPPFLAGS = $(AM_CPPFLAGS) -DRTF_CC='"$(CC)"'
tests_libtcheck_la_LIBADD = -ldl $(JANSSON_LIBS)
TESTS =
TCHECK_LIBS = tests/libtcheck.la lib/librtf.la $(CHECK_LIBS) -lm
TCHECK_CFLAGS = $(AM_CFLAGS) $(CHECK_CFLAGS)

EXTRA_DIST = bootstrap README.md DESIGN.md .ci/run
# Sourced by every tests/cli_*.sh and tests/test_render_cli.sh (their
# preamble and TAP helpers); shipped so that VPATH and distcheck builds find it.
EXTRA_DIST += tests/cli_common.sh
EXTRA_DIST += bench/clock.h
CLEANFILES =
dist_pkgdata_DATA =
noinst_PROGRAMS =
EXTRA_PROGRAMS = $(BENCHES)
BENCHES =
CLEANFILES += $(BENCHES)

# `make bench`: build every benchmark and run it; results on stdout.
bench: $(BENCHES)
	@for b in $(BENCHES); do echo "== $$b"; ./$$b || exit 1; done
.PHONY: bench

FUZZERS =
FUZZ_SECONDS = 60
CLEANFILES += $(FUZZERS)
fuzz: $(FUZZERS)
fuzz-run: $(FUZZERS)
	@for f in $(FUZZERS); do \
	  n=$$(basename $$f); seeds=$$(eval echo \$${n}_SEEDS); \
	  corpus=fuzz/corpus/$$n; mkdir -p $$corpus; \
	  echo "== $$f ($(FUZZ_SECONDS) s)"; \
	  ./$$f -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 $$corpus $(srcdir)/fuzz/seeds/$$n 2>&1 | \
	    grep -E 'stat::number_of_executed_units|ERROR|SUMMARY|crash-' || exit 1; \
	done
fuzz-long:
	$(MAKE) fuzz-run FUZZ_SECONDS=300
.PHONY: fuzz fuzz-run fuzz-long

include $(srcdir)/mk/core.am
include $(srcdir)/mk/raydata.am
include $(srcdir)/mk/fit.am
include $(srcdir)/mk/raypass.am
include $(srcdir)/mk/render.am
include $(srcdir)/mk/model.am
include $(srcdir)/mk/extra.am
include $(srcdir)/mk/experiments.am
include $(srcdir)/mk/reliability.am
include $(srcdir)/mk/stability.am
include $(srcdir)/mk/wide.am
include $(srcdir)/mk/asphere.am
