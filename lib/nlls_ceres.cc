// nlls_ceres.cc: the one C++ file of raytransfer: rtf_nlls_solve (nlls.h) on
// top of Ceres's C++ API. Invariant: nothing C++ escapes this file: every
// exception is caught here and becomes a status, and Ceres is told to be silent
// (Google logging is never initialised by the library).
extern "C" {
#include "error.h"
}
#include "nlls.h"

#include <ceres/ceres.h>
#include <ceres/dynamic_numeric_diff_cost_function.h>

#include <cmath>
#include <cstring>
#include <exception>
#include <new>
#include <string>
#include <vector>

namespace {

// The user's callback with its analytic Jacobian: Ceres's layout for one
// parameter block (row major m x p) is the one nlls.h promises.
class AnalyticCost final : public ceres::CostFunction {
 public:
  explicit AnalyticCost(const rtf_nlls_problem *pb) : pb_(pb) {
    set_num_residuals(static_cast<int>(pb->m));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(pb->p));
  }
  bool Evaluate(double const *const *x, double *r, double **jac) const override {
    double *j = jac != nullptr ? jac[0] : nullptr;
    return pb_->fn(x[0], r, j, pb_->ctx) == 0;
  }

 private:
  const rtf_nlls_problem *pb_;
};

// Residuals only: Ceres differentiates numerically (central differences).
struct ResidualFunctor {
  const rtf_nlls_problem *pb;
  bool operator()(double const *const *x, double *r) const {
    return pb->fn(x[0], r, nullptr, pb->ctx) == 0;
  }
};

ceres::LinearSolverType solver_type(rtf_nlls_solver s) {
  switch (s) {
    case RTF_NLLS_DENSE_NORMAL_CHOLESKY: return ceres::DENSE_NORMAL_CHOLESKY;
    case RTF_NLLS_DENSE_SCHUR: return ceres::DENSE_SCHUR;
    case RTF_NLLS_ITERATIVE_SCHUR: return ceres::ITERATIVE_SCHUR;
    case RTF_NLLS_CGNR: return ceres::CGNR;
    case RTF_NLLS_DENSE_QR:
    default: return ceres::DENSE_QR;
  }
}

void copy_message(char *dst, size_t n, const std::string &src) {
  std::strncpy(dst, src.c_str(), n - 1);
  dst[n - 1] = '\0';
}

int validate(const rtf_nlls_problem *pb, const rtf_nlls_options *opt, const double *x,
             rtf_error *err) {
  if (pb == nullptr || x == nullptr || pb->fn == nullptr)
    return rtf_error_set(err, RTF_EINVAL, "nlls: problem, callback and start point are required");
  if (pb->m == 0 || pb->p == 0 || pb->m > 1u << 30 || pb->p > 1u << 20)
    return rtf_error_set(err, RTF_EINVAL, "nlls: %zu residuals in %zu parameters is not a problem",
                         pb->m, pb->p);
  if (opt->max_iterations < 0 || opt->threads < 1 || !(opt->function_tolerance >= 0) ||
      !(opt->gradient_tolerance >= 0) || !(opt->parameter_tolerance >= 0))
    return rtf_error_set(err, RTF_EINVAL,
                         "nlls: options out of range (max_iterations %d, threads %d, tolerances "
                         "%g %g %g)",
                         opt->max_iterations, opt->threads, opt->function_tolerance,
                         opt->gradient_tolerance, opt->parameter_tolerance);
  for (size_t j = 0; j < pb->p; j++) {
    double lo = pb->lower != nullptr ? pb->lower[j] : -INFINITY;
    double hi = pb->upper != nullptr ? pb->upper[j] : INFINITY;
    if (!std::isfinite(x[j]))
      return rtf_error_set(err, RTF_EINVAL, "nlls: start x[%zu] = %g is not finite", j, x[j]);
    if (std::isnan(lo) || std::isnan(hi) || lo > hi)
      return rtf_error_set(err, RTF_EINVAL, "nlls: bounds of x[%zu] are [%g, %g]", j, lo, hi);
    if (x[j] < lo || x[j] > hi)
      return rtf_error_set(err, RTF_EINVAL, "nlls: start x[%zu] = %g lies outside [%g, %g]", j,
                           x[j], lo, hi);
  }
  return RTF_OK;
}

int solve(const rtf_nlls_problem *pb, const rtf_nlls_options *opt, double *x,
          rtf_nlls_summary *out, rtf_error *err) {
  ceres::CostFunction *cost;
  if (pb->has_jacobian) {
    cost = new AnalyticCost(pb);
  } else {
    auto *nd = new ceres::DynamicNumericDiffCostFunction<ResidualFunctor, ceres::CENTRAL>(
        new ResidualFunctor{pb});
    nd->AddParameterBlock(static_cast<int>(pb->p));
    nd->SetNumResiduals(static_cast<int>(pb->m));
    cost = nd;
  }
  // Ceres reports a callback that fails at the start through Google logging,
  // which would print: find that case first and answer it here.
  {
    std::vector<double> r0(pb->m);
    if (pb->fn(x, r0.data(), nullptr, pb->ctx) != 0) {
      delete cost;
      if (out != nullptr) {
        std::memset(out, 0, sizeof *out);
        out->initial_cost = out->final_cost = NAN;
        out->termination = RTF_NLLS_FAILED;
        copy_message(out->message, sizeof out->message, "residuals cannot be evaluated at the start");
      }
      return rtf_error_set(err, RTF_ENOCONV, "nlls: residuals cannot be evaluated at the start point");
    }
  }
  ceres::Problem problem;  // owns `cost` from here on
  problem.AddResidualBlock(cost, nullptr, x);
  for (size_t j = 0; j < pb->p; j++) {
    if (pb->lower != nullptr && std::isfinite(pb->lower[j]))
      problem.SetParameterLowerBound(x, static_cast<int>(j), pb->lower[j]);
    if (pb->upper != nullptr && std::isfinite(pb->upper[j]))
      problem.SetParameterUpperBound(x, static_cast<int>(j), pb->upper[j]);
  }

  ceres::Solver::Options o;
  o.logging_type = ceres::SILENT;
  o.minimizer_progress_to_stdout = false;
  o.max_num_iterations = opt->max_iterations;
  o.function_tolerance = opt->function_tolerance;
  o.gradient_tolerance = opt->gradient_tolerance;
  o.parameter_tolerance = opt->parameter_tolerance;
  o.num_threads = opt->threads;
  o.linear_solver_type = solver_type(opt->linear_solver);
  std::string why;
  if (!o.IsValid(&why))
    return rtf_error_set(err, RTF_EUNSUPPORTED, "nlls: solver options refused: %s", why.c_str());

  ceres::Solver::Summary s;
  ceres::Solve(o, &problem, &s);

  rtf_nlls_summary sum;
  std::memset(&sum, 0, sizeof sum);
  sum.initial_cost = s.initial_cost;
  sum.final_cost = s.final_cost;
  // Ceres counts the evaluation at the start as iteration 0.
  sum.iterations = s.iterations.empty() ? 0 : static_cast<int>(s.iterations.size()) - 1;
  sum.usable = s.IsSolutionUsable() ? 1 : 0;
  copy_message(sum.message, sizeof sum.message, s.message);
  int status;
  switch (s.termination_type) {
    case ceres::CONVERGENCE:
    case ceres::USER_SUCCESS:
      sum.termination = RTF_NLLS_CONVERGED;
      status = RTF_OK;
      break;
    case ceres::NO_CONVERGENCE:
      sum.termination = RTF_NLLS_NO_CONVERGENCE;
      status = rtf_error_set(err, RTF_ENOCONV,
                             "nlls: no convergence after %d iterations (cost %g -> %g): %s",
                             sum.iterations, s.initial_cost, s.final_cost, s.message.c_str());
      break;
    default:
      sum.termination = RTF_NLLS_FAILED;
      status = rtf_error_set(err, RTF_ENOCONV, "nlls: solver failed: %s", s.message.c_str());
      break;
  }
  if (out != nullptr) *out = sum;
  return status;
}

}  // namespace

extern "C" void rtf_nlls_options_default(rtf_nlls_options *opt) {
  opt->max_iterations = 100;
  // Tighter than Ceres's own defaults (1e-6, 1e-10, 1e-8): the fits here are
  // small and their answers are compared against certified values.
  opt->function_tolerance = 1e-10;
  opt->gradient_tolerance = 1e-12;
  opt->parameter_tolerance = 1e-10;
  opt->threads = 1;
  opt->linear_solver = RTF_NLLS_DENSE_QR;
}

extern "C" int rtf_nlls_solve(const rtf_nlls_problem *pb, const rtf_nlls_options *opt,
                              double *x, rtf_nlls_summary *summary, rtf_error *err) {
  rtf_nlls_options def;
  if (opt == nullptr) {
    rtf_nlls_options_default(&def);
    opt = &def;
  }
  int st = validate(pb, opt, x, err);
  if (st != RTF_OK) return st;
  try {
    return solve(pb, opt, x, summary, err);
  } catch (const std::bad_alloc &) {
    return rtf_error_set(err, RTF_ENOMEM, "nlls: out of memory (%zu residuals, %zu parameters)",
                         pb->m, pb->p);
  } catch (const std::exception &e) {
    return rtf_error_set(err, RTF_EINVAL, "nlls: solver raised: %s", e.what());
  } catch (...) {
    return rtf_error_set(err, RTF_EINVAL, "nlls: solver raised an unknown exception");
  }
}
