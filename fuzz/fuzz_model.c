/* fuzz_model.c: libFuzzer target for the RTF JSON reader (rtf_model_parse):
 * any input must give a model or a clear error, never a crash or a leak. A
 * model that parses is written back to JSON and read again (it must read
 * back), and a few rays go through it, so the evaluators and the ray-pass
 * functions meet whatever the reader let through. The same input read as
 * pbrt-v4 would (pbrtview.h) must not crash either, and whatever rtf writes
 * pbrt-v4 must load. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <jansson.h>

#include "model.h"
#include "pbrtview.h"

/* pbrt-v4's view of the same rays. */
static void apply_pbrt(const rtf_pbrtview *v) {
  for (size_t w = 0; w < rtf_pbrtview_nwavelengths(v); w++)
    for (int i = 0; i < 5; i++) {
      rtf_ray in = {{0.1 * i, 0.2 * i, 0}, {0.05 * i, -0.03 * i, 1}}, out;
      int prob;
      rtf_pbrtview_apply(v, w, &in, &out, &prob);
    }
}

static void apply_some(const rtf_model *m) {
  for (size_t w = 0; w < m->nwl; w++)
    for (int i = 0; i < 5; i++) {
      rtf_ray in = {{0, 0.2 * i, 0}, {0.05 * i, -0.03 * i, 1}}, out;
      double s = sqrt(in.d[0] * in.d[0] + in.d[1] * in.d[1] + 1);
      for (int k = 0; k < 3; k++) in.d[k] /= s;
      rtf_model_apply(m, w, &in, &out);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_model *m = NULL;
  rtf_error e;
  rtf_pbrtview *pv = NULL;
  if (rtf_pbrtview_parse((const char *)data, size, "fuzz.json", &pv, &e) == RTF_OK) apply_pbrt(pv);
  rtf_pbrtview_free(pv);
  if (rtf_model_parse((const char *)data, size, "fuzz.json", &m, &e) != RTF_OK) return 0;
  apply_some(m);
  rtf_model_size_bytes(m);
  json_t *root;
  if (rtf_model_to_json(m, &root, &e) == RTF_OK) {
    char *text = json_dumps(root, JSON_COMPACT | JSON_REAL_PRECISION(17));
    json_decref(root);
    /* What the writer wrote, the reader must read. */
    rtf_model *back = NULL;
    if (text && rtf_model_parse(text, strlen(text), "back.json", &back, &e) != RTF_OK) abort();
    /* ... and pbrt-v4 must load it. */
    if (text && rtf_pbrtview_parse(text, strlen(text), "back.json", &pv, &e) != RTF_OK) abort();
    if (pv) apply_pbrt(pv);
    rtf_pbrtview_free(pv);
    rtf_model_free(back);
    free(text);
  }
  rtf_model_free(m);
  return 0;
}
