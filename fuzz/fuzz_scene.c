/* fuzz_scene.c: libFuzzer target for the pbrt-v4 subset parser: any input must
 * give a scene or an error naming file and line, never a crash or a leak. A
 * parsed scene is also queried once, so the BVH is exercised. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "scene.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_scene *s = NULL;
  rtf_error e;
  if (rtf_scene_parse((const char *)data, size, "fuzz.pbrt", &s, &e) == RTF_OK) {
    double o[3] = {0, 0, -10}, d[3] = {0, 0, 1};
    rtf_hit h;
    rtf_scene_intersect(s, o, d, 0, INFINITY, &h);
    float rgb[3];
    double uv[2] = {0.3, 0.7};
    for (size_t i = 0; i < s->nmats; i++) rtf_scene_reflectance(s, (int)i, uv, rgb);
  }
  rtf_scene_free(s);
  return 0;
}
