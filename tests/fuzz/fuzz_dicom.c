/* fuzz_dicom.c - the DICOM reader (bv_source, GDCM) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "dicom"
#define BV_FUZZ_SUFFIX ".dcm"
#include "fuzz_format.h"
