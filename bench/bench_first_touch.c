/* bench_first_touch.c - what first touching a large buffer costs.
 *
 *   bench_first_touch [MiB]
 *
 * Writes a fresh buffer of MiB (default 64) twice and prints both times, for
 * plain malloc'd memory and for bv_big_alloc (huge-page advice). The first
 * write pays one page fault per page; on virtual machines faults are
 * expensive, which is why the brick writer's slab uses bv_big_alloc.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bv_io.h"

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void touch_twice(const char *what, unsigned char *p, size_t n) {
  double t0 = now_s();
  memset(p, 1, n);
  double t1 = now_s();
  memset(p, 2, n);
  double t2 = now_s();
  printf("%-12s first write %7.4f s  second %7.4f s  first-touch cost %.2f us per 4 KiB page\n",
         what, t1 - t0, t2 - t1, ((t1 - t0) - (t2 - t1)) / ((double)n / 4096) * 1e6);
}

int main(int argc, char **argv) {
  long mib = argc > 1 ? strtol(argv[1], NULL, 10) : 64;
  if (mib <= 0 || mib > 65536) {
    fprintf(stderr, "bench_first_touch: MiB must be in 1..65536\n");
    return 2;
  }
  const size_t n = (size_t)mib << 20;
  unsigned char *a = malloc(n);
  if (a == NULL) {
    fprintf(stderr, "bench_first_touch: out of memory\n");
    return 1;
  }
  touch_twice("malloc", a, n);
  free(a);
  unsigned char *b = bv_big_alloc(n);
  if (b == NULL) {
    fprintf(stderr, "bench_first_touch: out of memory\n");
    return 1;
  }
  touch_twice("bv_big_alloc", b, n);
  bv_big_free(b, n);
  return 0;
}
