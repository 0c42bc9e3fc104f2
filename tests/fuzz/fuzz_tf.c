/* fuzz_tf.c - the transfer-function parser (project form and ParaView's
 * colour maps). An accepted function must evaluate to finite colours and
 * opacities in [0, 1] everywhere. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "bv_fuzz.h"
#include "bv_tf.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  char *s = bv_fuzz_cstr(data, size);
  if (s == NULL) return BV_ENOMEM;
  bv_tf tf;
  int rc = bv_tf_parse(s, &tf, d);
  free(s);
  if (rc != 0) return rc;
  const double probe[] = {-INFINITY, -1e300, -1, 0, 0.5, 1, 127.5, 255, 65535, 1e300, INFINITY};
  for (size_t i = 0; i < sizeof probe / sizeof probe[0]; i++) {
    double rgb[3], a;
    bv_tf_eval(&tf, probe[i], rgb, &a);
    if (!(a >= 0 && a <= 1) || !(rgb[0] >= 0 && rgb[0] <= 1) || !(rgb[1] >= 0 && rgb[1] <= 1) ||
        !(rgb[2] >= 0 && rgb[2] <= 1)) {
      fprintf(stderr, "accepted transfer function evaluates out of range at %g\n", probe[i]);
      abort();
    }
    double m = bv_tf_max_alpha(&tf, probe[i], probe[(i + 3) % 11]);
    if (!(m >= 0 && m <= 1)) abort();
  }
  return 0;
}

BV_FUZZ_MAIN
