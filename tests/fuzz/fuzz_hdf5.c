/* fuzz_hdf5.c - the hdf5 reader (bv_source) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "hdf5"
#define BV_FUZZ_SUFFIX ".h5"
#include "fuzz_format.h"
