/* fuzz_raytext.c: libFuzzer target for the Zemax-macro text reader: any input
 * gives a data set that keeps every invariant and writes and reads back the
 * same, or a clear error; never a crash, a leak or undefined behaviour. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raydata.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_raydata *rd = NULL, *back = NULL;
  rtf_error e;
  if (rtf_raydata_parse_text((const char *)data, size, "fuzz.txt", &rd, &e) != RTF_OK) {
    if (rd || !e.msg[0]) abort(); /* failure must leave nothing and say why */
    return 0;
  }
  if (rtf_raydata_check(rd, &e) != RTF_OK) abort();
  /* What was read writes and reads back to the same rays. */
  char *buf = NULL;
  size_t len = 0;
  FILE *fp = open_memstream(&buf, &len);
  if (!fp || rtf_raydata_print_text(rd, fp, &e) != RTF_OK) abort();
  fclose(fp);
  if (rtf_raydata_parse_text(buf, len, "back.txt", &back, &e) != RTF_OK) abort();
  free(buf);
  if (back->n != rd->n || back->nheights != rd->nheights ||
      back->failed_have_input != rd->failed_have_input)
    abort();
  const rtf_raybatch *a[4] = {&rd->in, &rd->out, &back->in, &back->out};
  for (int k = 0; k < 2; k++) {
    const double *x[6] = {a[k]->ox, a[k]->oy, a[k]->oz, a[k]->dx, a[k]->dy, a[k]->dz};
    const double *y[6] = {a[k + 2]->ox, a[k + 2]->oy, a[k + 2]->oz,
                          a[k + 2]->dx, a[k + 2]->dy, a[k + 2]->dz};
    for (int j = 0; j < 6; j++)
      for (size_t i = 0; i < rd->n; i++)
        if (memcmp(&x[j][i], &y[j][i], sizeof(double)) && !(x[j][i] != x[j][i])) abort();
  }
  for (size_t i = 0; i < rd->n; i++)
    if (back->pass[i] != rd->pass[i] || back->height[i] != rd->height[i]) abort();
  rtf_raydata_free(back);
  rtf_raydata_free(rd);
  return 0;
}
