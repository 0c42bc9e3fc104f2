/* fuzz_nrrd.c - the nrrd reader (bv_source) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "nrrd"
#define BV_FUZZ_SUFFIX ".nrrd"
#include "fuzz_format.h"
