/* fuzz_lens.c: libFuzzer target for both lens parsers (ISET JSON and pbrt
 * .dat): any input must give a lens or a clear error, never a crash or leak.
 * The first byte chooses the parser. */
#include <stddef.h>
#include <stdint.h>

#include "lens.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 1) return 0;
  rtf_lens *L = NULL;
  rtf_error e;
  const char *text = (const char *)data + 1;
  int st = (data[0] & 1) ? rtf_lens_parse_dat(text, size - 1, "fuzz.dat", &L, &e)
                         : rtf_lens_parse_json(text, size - 1, "fuzz.json", &L, &e);
  if (st == RTF_OK) {
    rtf_paraxial p;
    rtf_lens_paraxial(L, 550, &p, &e);
    char w[4][RTF_ERROR_MSG_MAX];
    rtf_lens_warnings(L, w, 4);
  }
  rtf_lens_free(L);
  return 0;
}
