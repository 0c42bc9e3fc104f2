/* fuzz_mkcorpus.c - writes the seed corpora and the inputs that must fail.
 *
 * usage: fuzz_mkcorpus DIR    (DIR/corpus/<target>/, DIR/bad/<target>/ with
 *                             an EXPECT list each; tests/fuzz holds the
 *                             committed output)
 * Brick-file inputs start with the fuzz target's mode byte (bv_fuzz.h). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bv_codec.h"
#include "bv_format_internal.h"
#include "bv_writer.h"

static const char *root;

static void mkdirs(const char *sub) {
  char path[4096];
  snprintf(path, sizeof path, "%s/%s", root, sub);
  char *q = path + strlen(root);
  while ((q = strchr(q + 1, '/')) != NULL) {
    *q = '\0';
    mkdir(path, 0755);
    *q = '/';
  }
  mkdir(path, 0755);
}

static void put(const char *sub, const char *name, const void *p, size_t n, int mode) {
  char path[4096];
  mkdirs(sub);
  snprintf(path, sizeof path, "%s/%s/%s", root, sub, name);
  FILE *f = fopen(path, "wb");
  if (f == NULL) {
    perror(path);
    exit(1);
  }
  if (mode >= 0) fputc(mode, f);
  fwrite(p, 1, n, f);
  fclose(f);
}

static void puts_(const char *sub, const char *name, const char *s) {
  put(sub, name, s, strlen(s), -1);
}

static FILE *expect_list(const char *sub) {
  char path[4096];
  mkdirs(sub);
  snprintf(path, sizeof path, "%s/%s/EXPECT", root, sub);
  FILE *f = fopen(path, "w");
  if (f == NULL) {
    perror(path);
    exit(1);
  }
  fprintf(f, "# FILE  CODE  message text (fuzz_replay --expect)\n");
  return f;
}

typedef struct vol {
  uint64_t dims[3];
  bv_type type;
  int missing; /* f32: NaN in a column and bricks of nothing else */
} vol;

static int slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)d;
  const vol *v = ctx;
  size_t ts = bv_type_size(v->type), n = (size_t)(v->dims[0] * v->dims[1] * nz);
  for (size_t i = 0; i < n; i++) {
    uint64_t x = i % v->dims[0], y = i / v->dims[0] % v->dims[1],
             z = z0 + i / v->dims[0] / v->dims[1];
    double val = (double)((x * 7 + y * 13 + z * 29) % 200);
    if (x >= 16 && y >= 16) val = 50; /* a homogeneous brick */
    unsigned char *p = (unsigned char *)dst + i * ts;
    switch (v->type) {
    case BV_TYPE_U8: *p = (unsigned char)val; break;
    case BV_TYPE_U16: {
      uint16_t u = (uint16_t)(val * 300);
      memcpy(p, &u, 2);
      break;
    }
    case BV_TYPE_I16: {
      int16_t u = (int16_t)(val * 100 - 9000);
      memcpy(p, &u, 2);
      break;
    }
    default: {
      float u = (float)(val * 0.01);
      if (v->missing && (x >= 12 || (x == 3 && y == 5))) u = NAN;
      memcpy(p, &u, 4);
      break;
    }
    }
  }
  return 0;
}

static unsigned char *build_vol(bv_type t, int codec, uint32_t levels, int missing, size_t *n);
static unsigned char *build(bv_type t, int codec, size_t *n) {
  return build_vol(t, codec, 1, 0, n);
}
static unsigned char *build_levels(bv_type t, int codec, uint32_t levels, size_t *n) {
  return build_vol(t, codec, levels, 0, n);
}

static unsigned char *build_vol(bv_type t, int codec, uint32_t levels, int missing, size_t *n) {
  char path[] = "/tmp/bvmkcorpusXXXXXX";
  int fd = mkstemp(path);
  if (fd < 0) exit(1);
  close(fd);
  vol v = {{20, 17, 9}, t, missing};
  bv_build_params p = BV_BUILD_PARAMS_DEFAULTS;
  memcpy(p.dims, v.dims, sizeof v.dims);
  p.type = t;
  p.brick = 16;
  p.codec = codec;
  p.levels = levels;
  bv_diag d;
  if (bv_build(&p, slices, &v, path, NULL, &d) != 0) {
    fprintf(stderr, "%s\n", d.msg);
    exit(1);
  }
  FILE *f = fopen(path, "rb");
  fseek(f, 0, SEEK_END);
  *n = (size_t)ftell(f);
  rewind(f);
  unsigned char *b = malloc(*n);
  if (fread(b, 1, *n, f) != *n) exit(1);
  fclose(f);
  unlink(path);
  return b;
}

/* Byte offset of the entry of the k-th brick that has a payload. */
static size_t stored_entry(const unsigned char *b, int k) {
  uint64_t n = bv_get_u64(b + BV_H_NBRICKS);
  for (uint64_t i = 0; i < n; i++) {
    size_t off = BV_HEADER_SIZE + (size_t)i * BV_ENTRY_SIZE;
    if (bv_get_u64(b + off + 8) != 0 && k-- == 0) return off;
  }
  exit(1);
}

static void brickfiles(void) {
  static const char *tn[] = {"u8", "u16", "i16", "f32"};
  for (int t = 0; t < 4; t++)
    for (int c = 0; c < 4; c++) {
      if (!bv_codec_available(c) ||
          (t > 0 && c != BV_CODEC_ZSTD && !(t == 3 && c == BV_CODEC_NONE)))
        continue;
      size_t n;
      unsigned char *b = build((bv_type)(t + 1), c, &n);
      char name[64];
      snprintf(name, sizeof name, "%s-%s.in", tn[t], bv_codec_name(c));
      put("corpus/brickfile", name, b, n, 3);
      free(b);
    }
  { /* version 2: level 0 and one level of detail */
    size_t n;
    unsigned char *b = build_levels(BV_TYPE_U8, BV_CODEC_ZSTD, 0, &n);
    put("corpus/brickfile", "u8-zstd-levels.in", b, n, 3);
    free(b);
  }
  { /* missing values (NaN), levels of detail */
    size_t n;
    unsigned char *b = build_vol(BV_TYPE_F32, BV_CODEC_ZSTD, 0, 1, &n);
    put("corpus/brickfile", "f32-zstd-missing.in", b, n, 3);
    free(b);
  }
  /* Inputs that must fail, each from a good u8 file (zstd where a payload
   * must be compressed). Mode 1: checksums resealed after the change, so the
   * structural check behind them is what refuses the file. */
  FILE *ex = expect_list("bad/brickfile");
  size_t n, nz;
  unsigned char *good = build(BV_TYPE_U8, BV_CODEC_NONE, &n),
                *gz = build(BV_TYPE_U8, BV_CODEC_ZSTD, &nz);
  unsigned char *b = malloc(n > nz ? n : nz);
#define CASE(NAME, SRC, LEN, MODE, CODE, TEXT, EDIT)                                               \
  do {                                                                                             \
    memcpy(b, SRC, LEN);                                                                           \
    size_t len = LEN;                                                                              \
    EDIT;                                                                                          \
    if ((MODE)&1) bv__image_reseal(b, len);                                                        \
    put("bad/brickfile", NAME, b, len, MODE);                                                      \
    fprintf(ex, "%s %s %s\n", NAME, CODE, TEXT);                                                   \
  } while (0)
  CASE("empty.in", good, n, 0, "BV_EFORMAT", "shorter than the 4096-byte header", len = 0);
  CASE("magic-only.in", good, n, 0, "BV_ETRUNCATED", "not a brick file or truncated", len = 8);
  CASE("truncated-half.in", good, n, 0, "BV_ETRUNCATED", "(truncated)", len = n / 2);
  CASE("bad-magic.in", good, n, 1, "BV_EFORMAT", "bad magic", b[0] = 'X');
  CASE("header-checksum.in", good, n, 0, "BV_ECHECKSUM", "header checksum mismatch", b[300] ^= 1);
  CASE("table-checksum.in", good, n, 0, "BV_ECHECKSUM", "brick table checksum mismatch",
       b[BV_HEADER_SIZE + 20] ^= 1);
  CASE("version-99.in", good, n, 1, "BV_EVERSION", "format version 99",
       bv_put_u32(b + BV_H_VERSION, 99));
  CASE("brick-17.in", good, n, 1, "BV_EFORMAT", "brick size 17", bv_put_u32(b + BV_H_BRICK, 17));
  CASE("dims-huge.in", good, n, 1, "BV_EFORMAT", "out of range",
       bv_put_u64(b + BV_H_DIMS, (uint64_t)1 << 41));
  CASE("grid-mismatch.in", good, n, 1, "BV_EFORMAT", "does not match dims",
       bv_put_u32(b + BV_H_GRID, 9));
  CASE("nbricks-huge.in", good, n, 1, "BV_EFORMAT", "bricks, grid has",
       bv_put_u64(b + BV_H_NBRICKS, (uint64_t)1 << 60));
  CASE("table-past-end.in", good, n, 1, "BV_EFORMAT", "does not fit",
       bv_put_u64(b + BV_H_TABLE_SIZE, (uint64_t)1 << 50));
  CASE("file-size-lie.in", good, n, 1, "BV_ETRUNCATED", "(truncated)",
       bv_put_u64(b + BV_H_FILE_SIZE, n + 4096));
  CASE("pyramid-levels.in", good, n, 1, "BV_EFORMAT", "pyramid layout is inconsistent",
       bv_put_u32(b + BV_H_PYRAMID_LEVELS, 7));
  CASE("payload-past-end.in", good, n, 1, "BV_EFORMAT", "points past the end",
       bv_put_u64(b + stored_entry(b, 0), (n + 8191) / 4096 * 4096));
  CASE("payload-wraps.in", good, n, 1, "BV_EFORMAT", "points past the end",
       bv_put_u64(b + stored_entry(b, 0) + 8, UINT64_MAX - 100));
  CASE("payload-overlap.in", good, n, 1, "BV_EFORMAT", "overlap",
       bv_put_u64(b + stored_entry(b, 1), bv_get_u64(b + stored_entry(b, 0))));
  CASE("raw-size-bomb.in", gz, nz, 1, "BV_EFORMAT", "raw size",
       bv_put_u64(b + stored_entry(b, 0) + 16, (uint64_t)1 << 40));
  CASE("unknown-codec.in", gz, nz, 1, "BV_EFORMAT", "unknown codec 9",
       bv_put_u32(b + stored_entry(b, 0) + 24, 9));
  CASE("bad-flags.in", good, n, 1, "BV_EFORMAT", "bad flags",
       bv_put_u32(b + stored_entry(b, 0) + 28, 0x80));
  CASE("missing-u8.in", good, n, 1, "BV_EFORMAT", "count of missing voxels is wrong",
       bv_put_u32(b + BV_H_FLAGS, BV_HDR_MISSING);
       bv_put_u64(b + BV_H_MISSING, 5));
  CASE("missing-flag.in", good, n, 1, "BV_EFORMAT", "bad flags",
       bv_put_u32(b + stored_entry(b, 0) + 28, BV_BRICK_MISSING));
  CASE("nan-range.in", good, n, 1, "BV_EFORMAT", "bad value range",
       bv_put_u64(b + stored_entry(b, 0) + 32, 0x7ff8000000000000ull));
  CASE("pyramid-level0.in", good, n, 1, "BV_EFORMAT", "pyramid level 0 disagrees",
       bv_put_f64(b + bv_get_u64(b + BV_H_PYRAMID_OFFSET) + 8, 1e9));
  CASE("pyramid-root.in", good, n, 1, "BV_EFORMAT", "disagrees with the level below",
       bv_put_f64(b + bv_get_u64(b + BV_H_PYRAMID_OFFSET) + bv_get_u64(b + BV_H_PYRAMID_SIZE) - 16,
                  -1e9));
  CASE("payload-byte.in", good, n, 3, "BV_ECHECKSUM", "checksum mismatch",
       b[bv_get_u64(b + stored_entry(b, 0)) + 100] ^= 0x40);
  CASE("zstd-garbage.in", gz, nz, 3, "BV_ECODEC", "does not decode",
       memset(b + bv_get_u64(b + stored_entry(b, 0)), 0x41, 64));
#undef CASE
  fclose(ex);
  free(b);
  free(good);
  free(gz);
}

static void decode(void) {
  const size_t E = 20;
  FILE *ex = expect_list("bad/decode");
  for (int t = 0; t < 4; t++)
    for (int c = 0; c < 4; c++) {
      if (!bv_codec_available(c)) continue;
      size_t ts = bv_type_size((bv_type)(t + 1)), raw = E * E * E * ts, out = 0;
      unsigned char *src = malloc(raw), *dst = malloc(bv_codec_bound(c, raw) + 3);
      for (size_t i = 0; i < raw; i++) src[i] = (unsigned char)((i * 31) % 7 == 0 ? i : 0);
      if (bv_codec_compress(c, 1, (unsigned)ts, src, raw, dst + 3, bv_codec_bound(c, raw), &out) !=
          0)
        exit(1);
      dst[0] = (unsigned char)c;
      dst[1] = (unsigned char)t;
      dst[2] = 0; /* B = 16 */
      char name[64];
      snprintf(name, sizeof name, "%s-t%d.in", bv_codec_name(c), t);
      put("corpus/decode", name, dst, out + 3, -1);
      if (c == BV_CODEC_ZSTD && t == 0) {
        /* A truncated frame, and the same frame claimed for a u16 brick
         * (half the bytes it needs) or decoding as a B=32 brick. */
        put("bad/decode", "zstd-truncated.in", dst, out / 2 + 3, -1);
        fprintf(ex, "zstd-truncated.in BV_ECODEC does not decode\n");
        dst[1] = 1;
        put("bad/decode", "zstd-short-brick.in", dst, out + 3, -1);
        fprintf(ex, "zstd-short-brick.in BV_ECODEC does not decode\n");
      }
      if (c == BV_CODEC_BLOSC_LZ4 && t == 0) {
        /* blosc's header claims 2 GiB of output: a bomb. */
        dst[1] = 0;
        unsigned char *h = dst + 3;
        h[4] = 0x00, h[5] = 0x00, h[6] = 0x00, h[7] = 0x80;
        put("bad/decode", "blosc-bomb.in", dst, out + 3, -1);
        fprintf(ex, "blosc-bomb.in BV_ECODEC does not decode\n");
      }
      free(src);
      free(dst);
    }
  {
    /* A zstd frame of a larger brick: decoding would write past one brick. */
    size_t raw = 36 * 36 * 36, out = 0;
    unsigned char *src = calloc(raw, 1), *dst = malloc(bv_codec_bound(BV_CODEC_ZSTD, raw) + 3);
    if (bv_codec_compress(BV_CODEC_ZSTD, 1, 1, src, raw, dst + 3,
                          bv_codec_bound(BV_CODEC_ZSTD, raw), &out))
      exit(1);
    dst[0] = BV_CODEC_ZSTD, dst[1] = 0, dst[2] = 0;
    put("bad/decode", "zstd-bomb.in", dst, out + 3, -1);
    fprintf(ex, "zstd-bomb.in BV_ECODEC does not decode\n");
    free(src);
    free(dst);
  }
  static const unsigned char junk[] = {1, 0, 0, 'n', 'o', 't', ' ', 'z', 's', 't', 'd'};
  put("bad/decode", "zstd-junk.in", junk, sizeof junk, -1);
  fprintf(ex, "zstd-junk.in BV_ECODEC does not decode\n");
  static const unsigned char none_short[] = {0, 0, 0, 1, 2, 3};
  put("bad/decode", "none-short.in", none_short, sizeof none_short, -1);
  fprintf(ex, "none-short.in BV_ECODEC does not decode\n");
  fclose(ex);
}

static void texts(void) {
  puts_("corpus/tf", "project.json",
        "{\"colors\": [[0, 0.23, 0.30, 0.75], [128, 0.87, 0.87, 0.87], [255, 0.71, 0.02, 0.15]],\n"
        " \"opacity\": [[0, 0.0], [40, 0.0], [255, 0.08]]}\n");
  puts_("corpus/tf", "paraview.json",
        "[{\"ColorSpace\": \"Diverging\", \"Name\": \"Cool to Warm\", \"RGBPoints\": [0, 0.23, "
        "0.299, 0.754, "
        "1, 0.706, 0.016, 0.15], \"Points\": [0, 0, 0.5, 0, 1, 1, 0.5, 0]}]\n");
  puts_("corpus/tf", "single.json", "{\"colors\": [[5, 1, 1, 1]], \"opacity\": [[5, 0.5]]}");
  FILE *ex = expect_list("bad/tf");
  const struct {
    const char *name, *text, *code, *msg;
  } tf_bad[] = {
      {"not-json.json", "colors: [", "BV_EINVAL", "not valid JSON"},
      {"arity.json", "{\"colors\": [[0, 1, 1]], \"opacity\": [[0, 0]]}", "BV_EINVAL",
       "each colour is"},
      {"unsorted.json", "{\"colors\": [[10,1,1,1],[0,1,1,1]], \"opacity\": [[0,0]]}", "BV_EINVAL",
       "ascending"},
      {"opacity-range.json", "{\"colors\": [[0,1,1,1]], \"opacity\": [[0, 1.5]]}", "BV_EINVAL",
       "opacity"},
      {"colour-range.json", "{\"colors\": [[0,1,-2,1]], \"opacity\": [[0, 0.5]]}", "BV_EINVAL",
       "colour"},
      {"huge-number.json", "{\"colors\": [[1e999,1,1,1]], \"opacity\": [[0, 0.5]]}", "BV_EINVAL",
       "finite"},
      {"no-points.json", "{\"colors\": [], \"opacity\": []}", "BV_EINVAL", ""},
  };
  for (size_t i = 0; i < sizeof tf_bad / sizeof tf_bad[0]; i++) {
    puts_("bad/tf", tf_bad[i].name, tf_bad[i].text);
    fprintf(ex, "%s %s %s\n", tf_bad[i].name, tf_bad[i].code, tf_bad[i].msg);
  }
  fclose(ex);

  puts_("corpus/scene", "full.json",
        "{\"width\": 64, \"height\": 48, \"mode\": \"iso\", \"iso\": 100, \"quality\": \"exact\", "
        "\"step\": 0.5,\n"
        " \"interp\": \"cubic\", \"ert\": 0.98, \"precision\": \"double\", \"jitter\": 1, "
        "\"seed\": 7, \"tile\": 16,\n"
        " \"threads\": 2, \"azimuth\": 10, \"elevation\": -20, \"distance\": 300, \"fov\": 45, "
        "\"ortho\": true,\n"
        " \"skip\": false, \"prefer_neighbors\": false, \"cache_mb\": 64, \"frames\": 3, "
        "\"rotate\": 5,\n"
        " \"tf\": {\"colors\": [[0,1,1,1]], \"opacity\": [[0,0],[255,1]]}}\n");
  puts_("corpus/scene", "tf-file.json", "{\"tf\": \"ct.json\", \"mode\": \"mip\"}");
  ex = expect_list("bad/scene");
  const struct {
    const char *name, *text, *msg;
  } sc_bad[] = {
      {"not-object.json", "[1, 2]", "not a JSON object"},
      {"typo.json", "{\"widht\": 10}", "unknown scene field 'widht'"},
      {"width-string.json", "{\"width\": \"wide\"}", "field 'width' must be a number"},
      {"width-huge.json", "{\"width\": 1e12}", "field 'width' = 1e+12 out of range"},
      {"width-fraction.json", "{\"width\": 10.5}", "field 'width' must be an integer"},
      {"threads-negative.json", "{\"threads\": -1}", "field 'threads' = -1 out of range"},
      {"step-zero.json", "{\"step\": 0}", "field 'step' = 0 out of range"},
      {"ert-zero.json", "{\"ert\": 0}", "field 'ert' = 0 out of range (0, 1]"},
      {"jitter.json", "{\"jitter\": 3}", "field 'jitter' = 3 out of range"},
      {"seed-negative.json", "{\"seed\": -4}", "field 'seed' = -4 out of range"},
      {"fov-180.json", "{\"fov\": 180}", "field 'fov' = 180 out of range"},
      {"fov-179.json", "{\"fov\": 179}",
       "field 'fov' = 179 out of range (0, 179)"}, /* found by fuzzing */
      {"mode.json", "{\"mode\": \"volume\"}", "mode 'volume'"},
      {"interp.json", "{\"interp\": \"spline\"}", "interp 'spline'"},
      {"precision.json", "{\"precision\": \"half\"}", "precision 'half'"},
      {"quality.json", "{\"quality\": \"best\"}", "quality 'best'"},
      {"quality-number.json", "{\"quality\": 3}", "field 'quality' must be a string"},
      {"ortho-number.json", "{\"ortho\": 1}", "field 'ortho' must be true or false"},
      {"tf-bad.json", "{\"tf\": {\"colors\": [[0,1]]}}", "tf:"},
  };
  for (size_t i = 0; i < sizeof sc_bad / sizeof sc_bad[0]; i++) {
    puts_("bad/scene", sc_bad[i].name, sc_bad[i].text);
    fprintf(ex, "%s BV_EINVAL %s\n", sc_bad[i].name, sc_bad[i].msg);
  }
  fclose(ex);

  puts_("corpus/raw", "u8.txt", "20x18x17\nu8\nlittle\n0\n1,1,1\n6120\n");
  puts_("corpus/raw", "i16-big-offset.txt", "64x64x93\ni16\nbig\n352\n3.2,3.2,1.5\n762208\n");
  puts_("corpus/raw", "f32.txt", "8x8x8\nf32\nlittle\n0\n0.5,0.5,2\n2048\n");
  ex = expect_list("bad/raw");
  const struct {
    const char *name, *text, *code, *msg;
  } raw_bad[] = {
      {"dims-zero.txt", "0x4x4\nu8\nlittle\n0\n1,1,1\n0\n", "BV_EINVAL", "a dimension is zero"},
      {"dims-two.txt", "4x4\nu8\nlittle\n0\n1,1,1\n16\n", "BV_EINVAL", "expected XxYxZ"},
      {"dims-trailing.txt", "4x4x4q\nu8\nlittle\n0\n1,1,1\n64\n", "BV_EINVAL",
       "trailing characters"},
      {"dims-overflow.txt", "1099511627776x1099511627776x1099511627776\nu8\nlittle\n0\n1,1,1\n0\n",
       "BV_EOVERFLOW", "overflows 64 bits"},
      {"dims-too-large.txt", "99999999999999999999x1x1\nu8\nlittle\n0\n1,1,1\n0\n", "BV_EOVERFLOW",
       "too large"},
      {"type.txt", "4x4x4\nu32\nlittle\n0\n1,1,1\n64\n", "BV_EINVAL", "--type 'u32'"},
      {"endian.txt", "4x4x4\nu8\nmiddle\n0\n1,1,1\n64\n", "BV_EINVAL", "--endian 'middle'"},
      {"offset-negative.txt", "4x4x4\nu8\nlittle\n-5\n1,1,1\n64\n", "BV_EINVAL", "--offset '-5'"},
      {"offset-overflow.txt", "4x4x4\nu8\nlittle\n18446744073709551615\n1,1,1\n64\n",
       "BV_EOVERFLOW", "offset + volume size overflows"},
      {"spacing-two.txt", "4x4x4\nu8\nlittle\n0\n1,1\n64\n", "BV_EINVAL", "three comma-separated"},
      {"spacing-nan.txt", "4x4x4\nu8\nlittle\n0\n1,nan,1\n64\n", "BV_EINVAL", "finite number"},
      {"file-short.txt", "4x4x4\nu16\nlittle\n0\n1,1,1\n100\n", "BV_EINVAL",
       "file is 100 bytes, but 4x4x4 u16 voxels need 128"},
      {"file-long.txt", "4x4x4\nu8\nlittle\n0\n1,1,1\n65\n", "BV_EINVAL",
       "file is 65 bytes, but 4x4x4 u8 voxels need 64"},
  };
  for (size_t i = 0; i < sizeof raw_bad / sizeof raw_bad[0]; i++) {
    puts_("bad/raw", raw_bad[i].name, raw_bad[i].text);
    fprintf(ex, "%s %s %s\n", raw_bad[i].name, raw_bad[i].code, raw_bad[i].msg);
  }
  fclose(ex);
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: fuzz_mkcorpus DIR\n");
    return 2;
  }
  root = argv[1];
  mkdir(root, 0755);
  brickfiles();
  decode();
  texts();
  return 0;
}
