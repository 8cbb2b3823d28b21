/* nlls_stub.c: the nonlinear least-squares interface without Ceres, for fuzz
 * targets built with clang from C sources only; readers never solve, so any
 * call here is a target's mistake and says so. */
#include "nlls.h"

void rtf_nlls_options_default(rtf_nlls_options *opt) {
  *opt = (rtf_nlls_options){0};
}

int rtf_nlls_solve(const rtf_nlls_problem *pb, const rtf_nlls_options *opt, double *x,
                   rtf_nlls_summary *summary, rtf_error *err) {
  (void)pb, (void)opt, (void)x, (void)summary;
  return rtf_error_set(err, RTF_EUNSUPPORTED, "nonlinear least squares: not in fuzz builds");
}
