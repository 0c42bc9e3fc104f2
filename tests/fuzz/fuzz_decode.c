/* fuzz_decode.c - brick payload decoding for every codec.
 *
 * Input: codec, voxel type and brick size selector bytes, then a payload.
 * The payload is decoded into exactly one brick ((B+4)^3 voxels): a payload
 * that decodes to any other size must be refused (no decompression bombs,
 * no short bricks). The same bytes, taken as raw voxels of one brick of
 * the smallest size (B 16: compressing is what an execution costs most, and
 * the compressor's paths do not depend on the brick's size), must
 * round-trip through the codec's compressor. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_codec.h"
#include "bv_format.h"
#include "bv_fuzz.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  if (size < 3) return bv_diag_set(d, BV_EINVAL, "short input");
  const int codec = data[0] % 4;
  const bv_type type = (bv_type)(data[1] % 4 + 1);
  const unsigned B = 16u << (data[2] % 2); /* 16 or 32: buffers stay small */
  const size_t E = B + 4, ts = bv_type_size(type), raw = E * E * E * ts;
  const uint8_t *src = data + 3;
  const size_t n = size - 3;
  if (!bv_codec_available(codec)) return bv_diag_set(d, BV_ECODEC, "codec %d not built", codec);
  const size_t rt = 20 * 20 * 20 * ts; /* the round trip's brick: B 16 */
  unsigned char *dst = malloc(raw), *back = malloc(rt), *packed = malloc(bv_codec_bound(codec, rt));
  int rc = dst && back && packed ? 0 : BV_ENOMEM;
  if (rc == 0) {
    rc = bv_codec_decompress(codec, src, n, dst, raw);
    if (rc)
      bv_diag_set(d, rc, "codec %d: payload of %zu bytes does not decode to %zu", codec, n, raw);
    /* Round trip of the input as voxels (repeated to fill a brick). */
    for (size_t i = 0; i < rt; i++) dst[i] = n ? src[i % n] : 0;
    size_t out = 0;
    if (bv_codec_compress(codec, 1, (unsigned)ts, dst, rt, packed, bv_codec_bound(codec, rt),
                          &out) != 0 ||
        bv_codec_decompress(codec, packed, out, back, rt) != 0 || memcmp(dst, back, rt) != 0) {
      fprintf(stderr, "codec %d: round trip of %zu bytes failed\n", codec, rt);
      abort();
    }
  }
  free(dst);
  free(back);
  free(packed);
  return rc;
}

BV_FUZZ_MAIN
