/* fit_and_eval.c: the public API end to end, as a user program would use it:
 * sample a lens into a ray data set, fit a dense and a sparse RTF from the
 * data alone, judge both against the exact lens, and save the sparse one.
 *
 *   cc fit_and_eval.c $(pkg-config --cflags --libs raytransfer) -o fit_and_eval
 *   ./fit_and_eval [LENS] [OUT.json]          (default dgauss28deg) */
#include <stdio.h>

#include <raytransfer/rtf.h>

static int fail(const rtf_error *e) {
  fprintf(stderr, "fit_and_eval: %s\n", e->msg);
  return 1;
}

int main(int argc, char **argv) {
  const char *name = argc > 1 ? argv[1] : "dgauss28deg";
  const char *out = argc > 2 ? argv[2] : NULL;
  rtf_error e;
  rtf_lens *lens;
  rtf_tracer *tr;
  if (rtf_lens_load(name, &lens, &e) || rtf_tracer_new(lens, 550, NULL, &tr, &e)) return fail(&e);

  /* A small version of the paper's sampling plan. */
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 21;
  plan.rings = 12;
  rtf_raydata *rays;
  if (rtf_raydata_generate(tr, &plan, &rays, &e)) return fail(&e);
  printf("%s: %zu rays, %zu pass\n", name, rays->n, rtf_raydata_count_pass(rays));

  const rtf_raydata *sets[1] = {rays};
  rtf_build_options opt;
  rtf_build_options_default(&opt);
  opt.degree = 7;
  rtf_model *dense, *sparse;
  rtf_build_report rep;
  if (rtf_build_model(sets, 1, &opt, &dense, &rep, &e)) return fail(&e);
  opt.method = RTF_BUILD_SPARSE_OLS;
  opt.terms = 30;
  opt.max_degree = 11;
  if (rtf_build_model(sets, 1, &opt, &sparse, &rep, &e)) return fail(&e);

  const rtf_model *models[2] = {dense, sparse};
  const char *label[2] = {"dense degree 7", "sparse OLS 30"};
  for (int i = 0; i < 2; i++) {
    rtf_eval_result r;
    if (rtf_eval_lens(models[i], lens, NULL, &r, &e)) return fail(&e);
    printf("%-15s %4zu ops/ray  position %.3g um rms  direction %.3g mrad rms\n", label[i],
           rtf_model_ops_per_ray(models[i], 0), r.position_um.rms, r.direction_mrad.rms);
  }
  if (out && rtf_model_save(sparse, out, &e)) return fail(&e);
  rtf_model_free(dense);
  rtf_model_free(sparse);
  rtf_raydata_free(rays);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return 0;
}
