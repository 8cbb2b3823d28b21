# raytransfer: ray transfer functions of camera lenses.
AC_PREREQ([2.69])
AC_INIT([raytransfer], [0.1.0], [], [raytransfer])
AC_CONFIG_SRCDIR([lib/rtf.h])
AC_CONFIG_AUX_DIR([build-aux])
AC_CONFIG_MACRO_DIR([m4])
AC_REQUIRE_AUX_FILE([tap-driver.sh])
AM_INIT_AUTOMAKE([1.16 foreign subdir-objects -Wall -Werror parallel-tests tar-pax])
AM_SILENT_RULES([yes])

AC_PROG_CC
AC_PROG_CXX
AM_PROG_AR
AC_PROG_AWK
LT_INIT([disable-static])
AC_OPENMP
AC_LANG_PUSH([C++])
AC_OPENMP
AC_LANG_POP([C++])
PKG_PROG_PKG_CONFIG
PKG_INSTALLDIR

AC_SEARCH_LIBS([sqrt], [m])

PKG_CHECK_MODULES([JANSSON], [jansson >= 2.10])
PKG_CHECK_MODULES([PNG], [libpng16])
PKG_CHECK_MODULES([LAPACKE], [lapacke])
PKG_CHECK_MODULES([BLAS], [openblas], [], [PKG_CHECK_MODULES([BLAS], [blas])])
PKG_CHECK_MODULES([CHECK], [check >= 0.11])

# FLANN: its .pc file pulls in MPI, so link the C library directly.
AC_CHECK_HEADER([flann/flann.h], [], [AC_MSG_ERROR([flann/flann.h not found: install libflann-dev])])
AC_ARG_VAR([FLANN_LIBS], [linker flags for FLANN (default -lflann)])
: ${FLANN_LIBS="-lflann"}

# Ceres ships no pkg-config file: check the header and a link, overridable by CERES_LIBS.
AC_ARG_VAR([CERES_LIBS], [linker flags for Ceres Solver (default -lceres -lglog)])
AC_ARG_VAR([CERES_CFLAGS], [preprocessor flags for Ceres Solver (default -I/usr/include/eigen3)])
: ${CERES_CFLAGS="-I/usr/include/eigen3"}
: ${CERES_LIBS="-lceres -lglog"}
AC_LANG_PUSH([C++])
save_CPPFLAGS=$CPPFLAGS; save_LIBS=$LIBS
CPPFLAGS="$CPPFLAGS $CERES_CFLAGS"; LIBS="$CERES_LIBS $LIBS"
AC_CHECK_HEADER([ceres/ceres.h], [], [AC_MSG_ERROR([ceres/ceres.h not found: install libceres-dev])])
AC_MSG_CHECKING([whether Ceres links])
AC_LINK_IFELSE([AC_LANG_PROGRAM([[#include <ceres/ceres.h>]],
  [[ceres::Solver::Options o; ceres::Problem p; (void)o; (void)p;]])],
  [AC_MSG_RESULT([yes])], [AC_MSG_RESULT([no]); AC_MSG_ERROR([cannot link Ceres with $CERES_LIBS])])
CPPFLAGS=$save_CPPFLAGS; LIBS=$save_LIBS
AC_LANG_POP([C++])

AC_PATH_PROG([GNUPLOT], [gnuplot], [])
AC_PATH_PROG([CLANG], [clang], [])
AC_PATH_PROG([VALGRIND], [valgrind], [])

AC_CONFIG_HEADERS([config.h])
AC_CONFIG_FILES([Makefile raytransfer.pc])
AC_OUTPUT
