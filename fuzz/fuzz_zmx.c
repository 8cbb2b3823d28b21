/* fuzz_zmx.c: libFuzzer target for the Zemax .zmx reader (UTF-8 and UTF-16
 * decoding, keywords, the lens it builds): any input must give a lens or a
 * clear error, never a crash or leak. A lens that reads is also analysed,
 * and traced with a few rays, one by one and as a batch on every kernel the
 * CPU has, which exercises the asphere intersection (scalar and batched) on
 * surfaces behind one another (negative DISZ) as well. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <unistd.h>

#include "lens.h"
#include "trace.h"
#include "zmx.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_lens *L = NULL;
  rtf_error e;
  rtf_zmx_sniff((const char *)data, size);
  if (rtf_lens_parse_zmx((const char *)data, size, "fuzz.zmx", &L, &e) == RTF_OK) {
    rtf_paraxial p;
    rtf_lens_paraxial(L, 550, &p, &e);
    char w[4][RTF_ERROR_MSG_MAX];
    rtf_lens_warnings(L, w, 4);
    rtf_tracer *t;
    if (rtf_tracer_new(L, 550, NULL, &t, &e) == RTF_OK) {
      double R = L->surf[L->nsurf - 1].semi_aperture;
      double b[12][16];
      uint8_t st[16];
      int16_t sf[16];
      for (int i = 0; i < 16; i++) {
        rtf_ray in = {{R * (i % 4) / 4.0, 0, -1}, {0, 0.05 * (i / 4), 1}}, out;
        double n = sqrt(1 + in.d[1] * in.d[1]);
        in.d[1] /= n;
        in.d[2] /= n;
        rtf_tracer_trace(t, &in, &out, NULL);
        for (int j = 0; j < 3; j++) b[j][i] = in.o[j], b[3 + j][i] = in.d[j];
      }
      rtf_raybatch bi = {16, b[0], b[1], b[2], b[3], b[4], b[5]};
      rtf_raybatch bo = {16, b[6], b[7], b[8], b[9], b[10], b[11]};
      rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_PORTABLE, &bi, &bo, st, sf, NULL);
      if (rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2)
        rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_AVX2, &bi, &bo, st, sf, NULL);
      rtf_tracer_free(t);
    }
  }
  rtf_lens_free(L);
  return 0;
}
