/* test_nlls.c: the Ceres wrapper (nlls.h) on problems with known answers:
 * Rosenbrock, an exponential decay with planted parameters, active bounds,
 * iteration limits and bad input. */
#include <math.h>
#include <string.h>

#include "nlls.h"
#include "tcheck.h"

/* Rosenbrock as least squares: r = (10 (x1 - x0^2), 1 - x0), minimum (1, 1). */
static int rosenbrock(const double *x, double *r, double *jac, void *ctx) {
  int *calls = ctx;
  if (calls) (*calls)++;
  r[0] = 10.0 * (x[1] - x[0] * x[0]);
  r[1] = 1.0 - x[0];
  if (jac) {
    jac[0] = -20.0 * x[0];
    jac[1] = 10.0;
    jac[2] = -1.0;
    jac[3] = 0.0;
  }
  return 0;
}

START_TEST(rosenbrock_analytic) {
  double x[2] = {-1.2, 1.0};
  int calls = 0;
  rtf_nlls_problem pb = {.m = 2, .p = 2, .fn = rosenbrock, .ctx = &calls, .has_jacobian = 1};
  rtf_nlls_summary s;
  rtf_error e;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, &s, &e), RTF_OK);
  /* The minimum is exact (zero residual): 1e-8 is far above the solver's
   * tolerances and far below any wrong answer. */
  ck_assert_double_eq_tol(x[0], 1.0, 1e-8);
  ck_assert_double_eq_tol(x[1], 1.0, 1e-8);
  ck_assert_int_eq(s.termination, RTF_NLLS_CONVERGED);
  ck_assert(s.usable);
  /* Initial cost at (-1.2, 1): r = (10 (1 - 1.44), 2.2) = (-4.4, 2.2). */
  ck_assert_double_eq_tol(s.initial_cost, 0.5 * (4.4 * 4.4 + 2.2 * 2.2), 1e-12);
  ck_assert(s.final_cost < 1e-20);
  ck_assert(s.iterations > 0);
  ck_assert(calls > 0);
}
END_TEST

START_TEST(rosenbrock_numeric) {
  double x[2] = {-1.2, 1.0};
  rtf_nlls_problem pb = {.m = 2, .p = 2, .fn = rosenbrock, .has_jacobian = 0};
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, NULL, NULL), RTF_OK);
  /* Central differences lose about half the digits of the Jacobian; the
   * Gauss-Newton fixed point is still exact, 1e-6 leaves room for that. */
  ck_assert_double_eq_tol(x[0], 1.0, 1e-6);
  ck_assert_double_eq_tol(x[1], 1.0, 1e-6);
}
END_TEST

/* y = a exp(-b t) + c with planted (a, b, c) = (3, 0.7, 0.5), t = 0 .. 9.75. */
typedef struct decay {
  double t[40], y[40];
} decay;

static int decay_residuals(const double *x, double *r, double *jac, void *ctx) {
  const decay *d = ctx;
  for (int i = 0; i < 40; i++) r[i] = x[0] * exp(-x[1] * d->t[i]) + x[2] - d->y[i];
  (void)jac;
  return 0;
}

START_TEST(exponential_decay_recovered) {
  decay d;
  for (int i = 0; i < 40; i++) {
    d.t[i] = 0.25 * i;
    d.y[i] = 3.0 * exp(-0.7 * d.t[i]) + 0.5;
  }
  double x[3] = {1.0, 0.2, 0.0};
  rtf_nlls_problem pb = {.m = 40, .p = 3, .fn = decay_residuals, .ctx = &d};
  rtf_nlls_summary s;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, &s, NULL), RTF_OK);
  /* Noise-free data: the planted values to well within numeric-difference error. */
  ck_assert_double_eq_tol(x[0], 3.0, 1e-6);
  ck_assert_double_eq_tol(x[1], 0.7, 1e-6);
  ck_assert_double_eq_tol(x[2], 0.5, 1e-6);
}
END_TEST

/* r = x - t with targets outside the box: the answer is the nearest corner. */
static int to_target(const double *x, double *r, double *jac, void *ctx) {
  const double *t = ctx;
  for (int i = 0; i < 3; i++) {
    r[i] = x[i] - t[i];
    for (int j = 0; jac && j < 3; j++) jac[3 * i + j] = i == j;
  }
  return 0;
}

START_TEST(bounds_respected) {
  double t[3] = {2.0, -3.0, 0.25};
  double x[3] = {0.5, 0.0, 0.0};
  double lo[3] = {0.0, -1.0, -INFINITY}, hi[3] = {1.0, 1.0, INFINITY};
  rtf_nlls_problem pb = {.m = 3, .p = 3, .fn = to_target, .ctx = t, .has_jacobian = 1,
                         .lower = lo, .upper = hi};
  rtf_nlls_summary s;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, &s, NULL), RTF_OK);
  /* The bounded coordinates land on their bounds exactly. The free one stops
   * when the relative cost change per step falls below function_tolerance =
   * 1e-10 of a cost that cannot go below 2.5 (the bounded part), so it may be
   * left short by about the last step: sqrt(2 * 2.5 * 1e-10) = 2.2e-5 per
   * step, and steps shrink geometrically near a bound; 5e-5 allows two. */
  ck_assert_double_eq_tol(x[0], 1.0, 1e-12);
  ck_assert_double_eq_tol(x[1], -1.0, 1e-12);
  ck_assert_double_eq_tol(x[2], 0.25, 5e-5);

  /* Rosenbrock with x0 <= 0.5: the constrained minimum is (0.5, 0.25) (on
   * x1 = x0^2 the cost (1 - x0)^2 falls as x0 grows). Ceres's projected
   * trust-region steps creep along an active bound and stop on the parameter
   * tolerance short of it (x1 = 0.2524 from (-1.2, 1)): 0.005 accepts that
   * stall and still rejects the unconstrained answer (1, 1). */
  double y[2] = {-1.2, 1.0};
  double lo2[2] = {-INFINITY, -INFINITY}, hi2[2] = {0.5, INFINITY};
  rtf_nlls_problem rb = {.m = 2, .p = 2, .fn = rosenbrock, .has_jacobian = 1,
                         .lower = lo2, .upper = hi2};
  rtf_nlls_options o;
  rtf_nlls_options_default(&o);
  o.max_iterations = 500;
  ck_assert_int_eq(rtf_nlls_solve(&rb, &o, y, NULL, NULL), RTF_OK);
  ck_assert(y[0] <= 0.5);
  ck_assert_double_eq_tol(y[0], 0.5, 1e-9);
  ck_assert_double_eq_tol(y[1], 0.25, 0.005);
}
END_TEST

START_TEST(iteration_limit_is_enoconv_with_summary) {
  double x[2] = {-1.2, 1.0};
  rtf_nlls_problem pb = {.m = 2, .p = 2, .fn = rosenbrock, .has_jacobian = 1};
  rtf_nlls_options o;
  rtf_nlls_options_default(&o);
  o.max_iterations = 1;
  rtf_nlls_summary s;
  rtf_error e;
  ck_assert_int_eq(rtf_nlls_solve(&pb, &o, x, &s, &e), RTF_ENOCONV);
  ck_assert_int_eq(e.status, RTF_ENOCONV);
  ck_assert_int_eq(s.termination, RTF_NLLS_NO_CONVERGENCE);
  ck_assert(s.usable);
  ck_assert(s.final_cost <= s.initial_cost);
  ck_assert(strlen(s.message) > 0);
}
END_TEST

static int always_fails(const double *x, double *r, double *jac, void *ctx) {
  (void)x, (void)r, (void)jac, (void)ctx;
  return 1;
}

START_TEST(failing_callback_and_bad_input) {
  double x[2] = {0, 0};
  rtf_nlls_problem pb = {.m = 2, .p = 2, .fn = always_fails, .has_jacobian = 1};
  rtf_nlls_summary s;
  rtf_error e;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, &s, &e), RTF_ENOCONV);
  ck_assert_int_eq(s.termination, RTF_NLLS_FAILED);
  ck_assert(!s.usable);

  pb.fn = rosenbrock;
  pb.m = 0;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, NULL, &e), RTF_EINVAL);
  pb.m = 2;
  double lo[2] = {1, 1}, hi[2] = {2, 2};
  pb.lower = lo;
  pb.upper = hi;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "outside"));
  lo[0] = 3;
  x[0] = x[1] = 1.5;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, NULL, &e), RTF_EINVAL);
  x[0] = NAN;
  pb.lower = pb.upper = NULL;
  ck_assert_int_eq(rtf_nlls_solve(&pb, NULL, x, NULL, &e), RTF_EINVAL);
}
END_TEST

int main(void) {
  Suite *s = suite_create("nlls");
  TCase *t = tcase_create("ceres");
  tcase_add_test(t, rosenbrock_analytic);
  tcase_add_test(t, rosenbrock_numeric);
  tcase_add_test(t, exponential_decay_recovered);
  tcase_add_test(t, bounds_respected);
  tcase_add_test(t, iteration_limit_is_enoconv_with_summary);
  tcase_add_test(t, failing_callback_and_bad_input);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
