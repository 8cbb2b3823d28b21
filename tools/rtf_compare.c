/* rtf_compare.c: `rtf compare`: how far two linear renders are apart: RMSE,
 * PSNR with A's maximum as the peak, a line profile of both through one row
 * (as the paper's Fig. 8) and a difference image. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "rtf.h"
#include "render.h"

static const char *usage =
    "usage: rtf compare A.pfm B.pfm [--row N] [--csv profile.csv] [--diff diff.png]\n\n"
    "Compare two linear images of the same size (e.g. an exact-lens and an RTF render):\n"
    "prints rmse (over all pixels and channels), psnr_db (peak = maximum of A), the\n"
    "row used and the RMSE along that row's profile.\n\n"
    "  --row N          profile row, 0 = top (default: the middle row)\n"
    "  --csv FILE       profile: x, mean of R,G,B in A and B, then each channel\n"
    "  --diff FILE      PNG of |A - B| (mean over channels), scaled so that the\n"
    "                   largest difference is white\n";

static double mean3(const float *p) { return ((double)p[0] + p[1] + p[2]) / 3; }

int rtf_cmd_compare(int argc, char **argv) {
  const char *cmd = "compare";
  const char *pa = NULL, *pb = NULL, *csv = NULL, *diff = NULL;
  unsigned long row = (unsigned long)-1;
  int bad = 0;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (VAL("--row")) {
      if (cli_ulong(cmd, a, v, 0, 1000000000, &row)) return RTF_EXIT_USAGE;
    } else if (VAL("--csv")) csv = v;
    else if (VAL("--diff")) diff = v;
    else if (bad) return RTF_EXIT_USAGE;
    else if (a[0] == '-' && a[1]) return cli_usage_error(cmd, "unknown option '%s'", a);
    else if (!pa) pa = a;
    else if (!pb) pb = a;
    else return cli_usage_error(cmd, "two images only");
#undef VAL
    if (bad) return RTF_EXIT_USAGE;
  }
  if (!pb) return cli_usage_error(cmd, "needs two PFM images (see 'rtf compare --help')");
  rtf_error err;
  rtf_image *A = NULL, *B = NULL;
  if (rtf_image_read_pfm(pa, &A, &err) || rtf_image_read_pfm(pb, &B, &err)) {
    rtf_image_free(A);
    return cli_fail(cmd, &err);
  }
  int code = RTF_EXIT_OK;
  if (A->width != B->width || A->height != B->height) {
    code = cli_usage_error(cmd, "sizes differ: %s is %zux%zu, %s is %zux%zu", pa, A->width,
                           A->height, pb, B->width, B->height);
    goto done;
  }
  if (row == (unsigned long)-1) row = A->height / 2;
  if (row >= A->height) {
    code = cli_usage_error(cmd, "--row %lu: the images have %zu rows", row, A->height);
    goto done;
  }
  size_t n = 3 * A->width * A->height;
  double se = 0, peak = 0, dmax = 0;
  for (size_t i = 0; i < n; i++) {
    double d = (double)A->px[i] - B->px[i];
    se += d * d;
    if (A->px[i] > peak) peak = A->px[i];
  }
  double rmse = sqrt(se / (double)n);
  double psnr = rmse > 0 && peak > 0 ? 20 * log10(peak / rmse) : INFINITY;
  double pse = 0;
  for (size_t x = 0; x < A->width; x++) {
    double d = mean3(A->px + 3 * (row * A->width + x)) - mean3(B->px + 3 * (row * A->width + x));
    pse += d * d;
  }
  printf("rmse %.6g\npsnr_db %.4f\npeak %.6g\nrow %lu\nprofile_rmse %.6g\n", rmse, psnr, peak, row,
         sqrt(pse / (double)A->width));
  if (csv) {
    rtf_outfile o;
    if (rtf_outfile_open(&o, csv, &err)) {
      code = cli_fail(cmd, &err);
      goto done;
    }
    cli_csv_header(o.fp, argc, argv);
    fprintf(o.fp, "# row %lu of %s (a) and %s (b), linear values\n", row, pa, pb);
    fprintf(o.fp, "x,a,b,a_r,a_g,a_b,b_r,b_g,b_b\n");
    for (size_t x = 0; x < A->width; x++) {
      const float *p = A->px + 3 * (row * A->width + x), *q = B->px + 3 * (row * A->width + x);
      fprintf(o.fp, "%zu,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g\n", x, mean3(p), mean3(q), p[0],
              p[1], p[2], q[0], q[1], q[2]);
    }
    if (rtf_outfile_commit(&o, &err)) {
      code = cli_fail(cmd, &err);
      goto done;
    }
  }
  if (diff) {
    rtf_image *D;
    if (rtf_image_new(A->width, A->height, &D, &err)) {
      code = cli_fail(cmd, &err);
      goto done;
    }
    for (size_t i = 0; i < A->width * A->height; i++) {
      double d = fabs(mean3(A->px + 3 * i) - mean3(B->px + 3 * i));
      D->px[3 * i] = D->px[3 * i + 1] = D->px[3 * i + 2] = (float)d;
      if (d > dmax) dmax = d;
    }
    int st = rtf_image_write_png(D, diff, dmax > 0 ? 1 / dmax : 1, &err);
    rtf_image_free(D);
    if (st) {
      code = cli_fail(cmd, &err);
      goto done;
    }
    printf("diff_max %.6g\n", dmax);
  }
done:
  rtf_image_free(A);
  rtf_image_free(B);
  return code;
}
