/* nlls.h: nonlinear least squares, min over x of 1/2 sum_i r_i(x)^2, with
 * optional bounds on x: a C interface over the Ceres solver (lib/nlls_ceres.cc
 * is its only implementation). The solver prints nothing and never initialises
 * Google logging; every C++ exception stops at this boundary. Thread safe: a
 * call shares no state with any other call (the callback must be, if threads
 * > 1 asks Ceres to evaluate in parallel: it is called for one x at a time). */
#ifndef RTF_NLLS_H
#define RTF_NLLS_H

#include <stddef.h>
#include "error.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Residuals of the problem at x (p values): fill r (m values) and, when jac is
 * not NULL, the Jacobian dr_i/dx_j at jac[i * p + j] (row major). jac is only
 * ever non-NULL when the problem says it has an analytic Jacobian. Return 0 on
 * success, non-zero when x cannot be evaluated (the solver then shortens its
 * step). */
typedef int (*rtf_nlls_fn)(const double *x, double *r, double *jac, void *ctx);

typedef struct rtf_nlls_problem {
  size_t m;            /* residuals, >= 1 */
  size_t p;            /* parameters, >= 1 */
  rtf_nlls_fn fn;
  void *ctx;           /* passed to fn */
  int has_jacobian;    /* 0: central numeric differences */
  const double *lower; /* NULL or p lower bounds (-INFINITY: none) */
  const double *upper; /* NULL or p upper bounds (+INFINITY: none) */
} rtf_nlls_problem;

typedef enum rtf_nlls_solver {
  RTF_NLLS_DENSE_QR = 0,          /* robust default for small dense problems */
  RTF_NLLS_DENSE_NORMAL_CHOLESKY, /* faster, squares the condition number */
  RTF_NLLS_DENSE_SCHUR,
  RTF_NLLS_ITERATIVE_SCHUR,
  RTF_NLLS_CGNR
} rtf_nlls_solver;

typedef struct rtf_nlls_options {
  int max_iterations;         /* default 100 */
  double function_tolerance;  /* relative cost change; default 1e-10 */
  double gradient_tolerance;  /* max-norm of the projected gradient; default 1e-12 */
  double parameter_tolerance; /* relative step size; default 1e-10 */
  int threads;                /* default 1 (deterministic) */
  rtf_nlls_solver linear_solver;
} rtf_nlls_options;

/* Why the solver stopped. */
typedef enum rtf_nlls_termination {
  RTF_NLLS_CONVERGED = 0, /* one of the tolerances was met */
  RTF_NLLS_NO_CONVERGENCE,/* iteration or time limit */
  RTF_NLLS_FAILED         /* numerical failure, or the callback always failed */
} rtf_nlls_termination;

typedef struct rtf_nlls_summary {
  double initial_cost, final_cost; /* 1/2 sum r^2 */
  int iterations;
  rtf_nlls_termination termination;
  int usable;                      /* x holds a point at least as good as the start */
  char message[256];               /* Ceres's own account of the stop */
} rtf_nlls_summary;

/* The defaults above. */
void rtf_nlls_options_default(rtf_nlls_options *opt);

/* Minimise from the start point x (p values, overwritten with the solution;
 * it must lie within the bounds). opt NULL means defaults; summary optional.
 * Returns RTF_OK on convergence; RTF_ENOCONV when the solver stopped without
 * converging (x and the summary are still filled: check summary.usable);
 * RTF_EINVAL for a bad problem (sizes, start outside bounds, lower > upper);
 * RTF_ENOMEM when an allocation failed; RTF_EUNSUPPORTED for a linear solver
 * this Ceres build lacks. */
int rtf_nlls_solve(const rtf_nlls_problem *pb, const rtf_nlls_options *opt, double *x,
                   rtf_nlls_summary *summary, rtf_error *err);

#ifdef __cplusplus
}
#endif

#endif
