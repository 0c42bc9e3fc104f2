/* fuzz_mrc.c - the mrc reader (bv_source) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "mrc"
#define BV_FUZZ_SUFFIX ".mrc"
#include "fuzz_format.h"
