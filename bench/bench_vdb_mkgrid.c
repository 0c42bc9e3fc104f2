/* bench_vdb_mkgrid.c - writes the large sparse test grid used by
 * bench_vdb.sh: bench_vdb_mkgrid OUT.vdb RADIUS */
#include <stdio.h>
#include <stdlib.h>

#include "bv_vdb.h"

int main(int argc, char **argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: bench_vdb_mkgrid OUT.vdb RADIUS\n");
    return 2;
  }
  bv_diag d;
  if (bv_vdb_write_test_grid(argv[1], "spread", "density", atof(argv[2]), 1.0, &d) != 0) {
    fprintf(stderr, "%s\n", d.msg);
    return 2;
  }
  return 0;
}
