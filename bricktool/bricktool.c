/* bricktool - make, inspect, check and unpack brick files.
 *
 *   bricktool gen SHAPE --dims XxYxZ --type T -o out.raw
 *   bricktool build IN.raw --dims XxYxZ --type T [...] -o OUT.bv
 *   bricktool info FILE [--json]
 *   bricktool verify FILE
 *   bricktool extract FILE -o out.raw
 *
 * Exit status: 0 success; 1 verify found a damaged file; 2 any other error
 * (bad arguments, unreadable or malformed input, unwritable output).
 */
#define _GNU_SOURCE
#include <cjson/cJSON.h>
#include <dlfcn.h>
#include <errno.h>
#include <getopt.h>
#include <inttypes.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#include "bv_codec.h"
#include "bv_error.h"
#include "bv_file.h"
#include "bv_format.h"
#include "bv_gen.h"
#include "bv_io.h"
#include "bv_raw.h"
#include "bv_source.h"
#include "bv_writer.h"
#include "bt.h"
#include "bt_series.h"
#ifdef BV_HAVE_OPENVDB

#include "bv_vdb.h"
#endif

static void on_signal(int sig) {
  bv_tmp_unlink_all();
  signal(sig, SIG_DFL);
  raise(sig);
}

static int parse_u64(const char *flag, const char *s, uint64_t *v) {
  bv_diag d;
  return bv_parse_u64(flag, s, v, &d) ? fail("%s", d.msg) : 0;
}

static int parse_double(const char *flag, const char *s, double *v) {
  bv_diag d;
  return bv_parse_number(flag, s, v, &d) ? fail("%s", d.msg) : 0;
}

static int parse_vec3(const char *flag, const char *s, double v[3]) {
  bv_diag d;
  return bv_parse_vec3(flag, s, v, &d) ? fail("%s", d.msg) : 0;
}

/* ---- progress bar ---- */
typedef struct {
  int on;
  int last;
  const char *what;
} progress;

static void progress_cb(void *ctx, double done) {
  progress *p = ctx;
  if (!p->on) return;
  int pct = (int)(done * 100.0 + 0.5);
  if (pct == p->last) return;
  p->last = pct;
  int w = 40, fill = (int)(done * w);
  fprintf(stderr, "\r%s [%.*s%*s] %3d%%", p->what, fill, "########################################",
          w - fill, "", pct);
  if (pct >= 100) fputc('\n', stderr);
  fflush(stderr);
}

/* ---- gen ---- */
static const char gen_help[] =
    "usage: bricktool gen SHAPE --dims XxYxZ --type T -o OUT.raw|OUT.bv [--seed N] [--value V]\n"
    "Writes a synthetic little-endian raw volume, streaming (bounded memory); with\n"
    "an OUT ending in .bv, a brick file straight from the generator (no raw file in\n"
    "between), with --brick B, --codec C, --levels N|auto, --threads N and --quiet as\n"
    "build takes them.\n"
    "  SHAPE       marschner-lobb | sphere | blobs | ramp | constant\n"
    "  --dims      volume size, e.g. 256x256x256\n"
    "  --type      u8 | u16 | i16 | f32 (default u8)\n"
    "  --seed      seed of the blobs shape (default 1)\n"
    "  --value     value of the constant shape, in voxel units (default 0)\n"
    "  --steps N   a time series of N steps into OUT.bv: the shape plus a cone of radius\n"
    "              0.2 (in [-1, 1] units) moving along x; unchanged bricks are stored once\n"
    "  --no-dedup  with --steps: store every brick, also those equal to an earlier one\n"
    "  -o, --output  output file\n";

static int run_build(bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out, int quiet,
                     bv_diag *d);

/* --levels N|auto: N in 1 .. BV_MAX_LEVELS, auto 0. */
static int parse_levels(const char *s, uint32_t *out) {
  uint64_t v;
  if (!strcmp(s, "auto")) {
    *out = 0;
    return 0;
  }
  char *end;
  errno = 0;
  v = strtoull(s, &end, 10);
  if (end == s || *end || errno || v < 1 || v > BV_MAX_LEVELS) {
    fail("--levels '%s': expected auto or 1 .. %u", s, BV_MAX_LEVELS);
    return 1;
  }
  *out = (uint32_t)v;
  return 0;
}

/* What `bricktool gen` was asked. */
typedef struct gen_opts {
  const char *dims_s, *type_s, *out;
  uint64_t seed, steps;
  double value;
  int quiet, build_opt, no_dedup;
  bv_build_params p;
} gen_opts;

/* One option of `gen`: 0, -1 for --help (printed), or an exit status. */
static int gen_option(int c, char **argv, gen_opts *o) {
  uint64_t v;
  switch (c) {
  case 'd': o->dims_s = optarg; return 0;
  case 't': o->type_s = optarg; return 0;
  case 's': return parse_u64("--seed", optarg, &o->seed) ? EXIT_USAGE : 0;
  case 'v': return parse_double("--value", optarg, &o->value) ? EXIT_USAGE : 0;
  case 'o': o->out = optarg; return 0;
  case 'q': o->quiet = 1; return 0;
  case 'P':
    if (parse_u64("--steps", optarg, &o->steps)) return EXIT_USAGE;
    if (o->steps < 1 || o->steps > BV_MAX_STEPS)
      return fail("--steps %s: expected 1 .. %u", optarg, BV_MAX_STEPS);
    return 0;
  case 'N': o->no_dedup = 1; return 0;
  case 'h': fputs(gen_help, stdout); return -1;
  case 'b':
  case 'c':
  case 'T':
  case 'V': break;
  default: return bad_option(c, argv);
  }
  o->build_opt = 1; /* the options that shape a brick file */
  if (c == 'b') {
    if (parse_u64("--brick", optarg, &v)) return EXIT_USAGE;
    if (v != 16 && v != 32 && v != 64 && v != 128)
      return fail("--brick %s: expected 16, 32, 64 or 128", optarg);
    o->p.brick = (uint32_t)v;
  } else if (c == 'c') {
    if (bv_codec_parse(optarg, &o->p.codec) != 0)
      return fail("--codec '%s': expected none, zstd, blosc-lz4 or blosc-zstd", optarg);
    if (!bv_codec_available(o->p.codec))
      return fail("--codec %s: not available in this build", optarg);
  } else if (c == 'T') {
    if (parse_u64("--threads", optarg, &v)) return EXIT_USAGE;
    if (v > 1024) return fail("--threads %s: expected 0..1024", optarg);
    o->p.threads = (int)v;
  } else if (parse_levels(optarg, &o->p.levels)) {
    return EXIT_USAGE;
  }
  return 0;
}

/* The generated volume as a raw file, in chunks of at most 64 MiB. */
static int gen_raw(bv_gen *g, const uint64_t dims[3], bv_type type, const char *out, bv_diag *d) {
  size_t slice = (size_t)(dims[0] * dims[1] * bv_type_size(type));
  uint64_t chunk = (64u << 20) / slice;
  if (chunk < 1) chunk = 1;
  if (chunk > dims[2]) chunk = dims[2];
  void *buf = malloc(slice * chunk);
  if (buf == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory for %" PRIu64 " slices", chunk);
  bv_outfile of;
  int rc = bv_outfile_open(&of, out, d);
  for (uint64_t z = 0; rc == 0 && z < dims[2]; z += chunk) {
    uint64_t n = dims[2] - z < chunk ? dims[2] - z : chunk;
    rc = bv_gen_slices(g, z, n, buf, d);
    if (rc == 0 && bv_pwrite_full(of.fd, buf, slice * n, z * slice) != 0)
      rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", out, strerror(errno));
  }
  if (rc == 0)
    rc = bv_outfile_commit(&of, d);
  else
    bv_outfile_abort(&of);
  free(buf);
  return rc;
}

/* gen --steps: step t of the shape with its moving marker. */
typedef struct gen_series {
  bv_gen_shape shape;
  uint64_t dims[3];
  bv_type type;
  double value;
  uint64_t seed;
  uint32_t steps;
  char line[200];
} gen_series;

static int gen_step_open(void *ctx, uint32_t t, bv_build_params *p, bv_slice_fn *fn, void **out,
                         char *name, size_t cap, bv_diag *d) {
  gen_series *gs = ctx;
  bv_gen *g;
  int rc = bv_gen_new(gs->shape, gs->dims, gs->type, gs->value, gs->seed, &g, d);
  if (rc != 0) return rc;
  bv_gen_set_step(g, t, gs->steps);
  snprintf(name, cap, "step %u", t);
  snprintf(gs->line, sizeof gs->line,
           "bricktool gen %s --dims %" PRIu64 "x%" PRIu64 "x%" PRIu64 " --type %s --steps %u",
           bv_gen_shape_name(gs->shape), gs->dims[0], gs->dims[1], gs->dims[2],
           bv_type_name(gs->type), gs->steps);
  memcpy(p->dims, gs->dims, sizeof p->dims);
  p->type = gs->type;
  p->source = gs->line;
  *fn = bv_gen_slices;
  *out = g;
  return 0;
}

static void gen_step_close(void *ctx, void *g) {
  (void)ctx;
  bv_gen_free(g);
}

static int cmd_gen(int argc, char **argv) {
  static const struct option opts[] = {
      {"dims", required_argument, 0, 'd'},   {"type", required_argument, 0, 't'},
      {"seed", required_argument, 0, 's'},   {"value", required_argument, 0, 'v'},
      {"output", required_argument, 0, 'o'}, {"brick", required_argument, 0, 'b'},
      {"codec", required_argument, 0, 'c'},  {"threads", required_argument, 0, 'T'},
      {"quiet", no_argument, 0, 'q'},        {"levels", required_argument, 0, 'V'},
      {"steps", required_argument, 0, 'P'},  {"no-dedup", no_argument, 0, 'N'},
      {"help", no_argument, 0, 'h'},         {0, 0, 0, 0}};
  gen_opts o = {NULL, "u8", NULL, 1, 1, 0, 0, 0, 0, BV_BUILD_PARAMS_DEFAULTS};
  o.p.levels = 0; /* levels of detail down to one brick unless asked otherwise */
  int c, rc;
  while ((c = getopt_long(argc, argv, ":o:h", opts, NULL)) != -1)
    if ((rc = gen_option(c, argv, &o)) != 0) return rc == -1 ? 0 : rc;
  if (optind != argc - 1) return fail("expected one SHAPE (see --help)");
  const char *out = o.out;
  const int to_bv = out != NULL && strlen(out) > 3 && !strcmp(out + strlen(out) - 3, ".bv");
  if ((o.build_opt || o.steps > 1) && !to_bv)
    return fail("--brick, --codec, --levels, --threads and --steps need an OUT.bv");
  bv_gen_shape shape;
  if (bv_gen_shape_parse(argv[optind], &shape) != 0)
    return fail("unknown shape '%s' (marschner-lobb, sphere, blobs, ramp, constant)", argv[optind]);
  bv_type type;
  if (bv_type_parse(o.type_s, &type) != 0)
    return fail("--type '%s': expected u8, u16, i16 or f32", o.type_s);
  if (o.dims_s == NULL) return fail("--dims is required");
  if (out == NULL) return fail("-o OUT.raw is required");
  bv_diag d = {0};
  uint64_t dims[3];
  if (bv_parse_dims(o.dims_s, bv_type_size(type), dims, &d) != 0) return fail("%s", d.msg);
  if (o.steps > 1) {
    gen_series gs = {shape,  {dims[0], dims[1], dims[2]}, type, o.value,
                     o.seed, (uint32_t)o.steps,           ""};
    const bt_step_src st = {gen_step_open, gen_step_close, &gs};
    rc = bt_build_series(&o.p, gs.steps, &st, out, !o.no_dedup, o.quiet, &d);
    return rc == 0 ? 0 : fail("%s", d.msg);
  }
  bv_gen *g;
  if (bv_gen_new(shape, dims, type, o.value, o.seed, &g, &d) != 0) return fail("%s", d.msg);
  if (to_bv) { /* straight into a brick file */
    char src[200];
    snprintf(src, sizeof src,
             "bricktool gen %s --dims %" PRIu64 "x%" PRIu64 "x%" PRIu64 " --type %s", argv[optind],
             dims[0], dims[1], dims[2], bv_type_name(type));
    memcpy(o.p.dims, dims, sizeof dims);
    o.p.type = type;
    o.p.source = src;
    rc = run_build(&o.p, bv_gen_slices, g, out, o.quiet, &d);
  } else {
    rc = gen_raw(g, dims, type, out, &d);
  }
  bv_gen_free(g);
  return rc == 0 ? 0 : fail("%s", d.msg);
}

/* Runs the writer with a progress bar and prints the summary line. */
static int run_build(bv_build_params *p, bv_slice_fn fn, void *ctx, const char *out, int quiet,
                     bv_diag *d) {
  progress pr = {!quiet && isatty(2), -1, "build"};
  p->progress = progress_cb;
  p->progress_ctx = &pr;
  bv_build_stats st;
  int rc = bv_build(p, fn, ctx, out, &st, d);
  if (rc != 0) {
    if (pr.on) fputc('\n', stderr);
    return rc;
  }
  if (!quiet)
    fprintf(stderr,
            "%s: %" PRIu64 " bricks (%" PRIu64 " empty, %" PRIu64 " homogeneous, %" PRIu64
            " stored), %" PRIu64 " bytes\n",
            out, st.nbricks, st.empty, st.homogeneous, st.stored, st.file_bytes);
  return 0;
}

/* ---- build ---- */
static const char build_help[] =
    "usage: bricktool build IN [options] -o OUT.bv\n"
    "Cuts a volume into ghost-padded bricks and writes a brick file atomically.\n"
    "IN is recognised by its first bytes, then its name:\n"
    "  NRRD (.nrrd, .nhdr with detached data files; raw, gzip, bzip2)\n"
    "  NIfTI-1/2 (.nii, .nii.gz, .hdr/.img)\n"
    "  TIFF stacks (a multi-page file, a directory, a glob 'dir/*.tif', or a,b,c)\n"
    "  HDF5 (FILE.h5:/path/to/dataset, or FILE.h5 holding one dataset)\n"
    "  MRC/CCP4 maps (.mrc, .map)\n"
    "  DICOM: a directory of a series' slices (sorted by position), or one file of\n"
    "    one or many frames (enhanced CT/MR, RT dose); any transfer syntax GDCM decodes\n"
    "  OpenVDB (.vdb): the grid's active bounding box, f32, the grid's background\n"
    "  raw: --dims and --type, or a name like ct_512x512x300_uint16.raw\n"
    "Dims, type, byte order, spacing and origin come from the file; flags override\n"
    "spacing and origin. Run `bricktool info IN` to see what a file holds.\n"
    "  --format F          nrrd | nifti | tiff | hdf5 | mrc | raw: skip detection\n"
    "  --spacing-attr A    HDF5: the dataset's attribute holding the spacing (x,y,z)\n"
    "  --origin-attr A     HDF5: ... the world position of voxel (0,0,0) (x,y,z)\n"
    "  --direction-attr A  HDF5: ... the voxel axes' world directions, 9 numbers as for\n"
    "                      --direction\n"
    "  --time-axis K       HDF5: axis K (0 .. 3, C order) of a 4-D dataset is time (default 0:\n"
    "                      (t, z, y, x)); the others are z, y, x in their order\n"
    "  --series N|UID      DICOM: the series of a directory holding several (info lists them)\n"
    "  --grid NAME         OpenVDB grid to import (default: the first scalar grid)\n"
    "  --dims XxYxZ        raw: volume size in voxels\n"
    "  --type T            raw: u8 | u16 | i16 | f32\n"
    "  --endian E          little (default) | big\n"
    "  --offset BYTES      bytes to skip at the start of IN (a header)\n"
    "  --spacing sx,sy,sz  voxel size (default 1,1,1)\n"
    "  --origin ox,oy,oz   world position of voxel (0,0,0) (default 0,0,0)\n"
    "  --direction 9 numbers  the voxel axes' world directions as the columns of a\n"
    "                      rotation or reflection, row major (a file's own frame otherwise)\n"
    "  --space ras|lps     the world's axes the direction and origin are given in\n"
    "  --brick B           interior voxels per brick axis: 16, 32, 64 (default), 128\n"
    "  --codec C           none (default) | zstd | blosc-lz4 | blosc-zstd\n"
    "  --level N           compression level (default: the codec's)\n"
    "  --levels N|auto     levels of detail: auto (default: down to a level that fits one\n"
    "                      brick), N, or 1 (a version 1 file); each the mean of 2x2x2 voxels\n"
    "  --threads N         worker threads (default: one per CPU)\n"
    "  --steps 'PATTERN'   a time series: the 3-D files PATTERN matches (a glob, in natural\n"
    "                      order: t2 before t10), one step each, all of one grid and type;\n"
    "                      a 4-D NIfTI IN is a time series by itself (dim[4] steps)\n"
    "  --no-dedup          a series: store every brick, also those equal to an earlier one\n"
    "  --inf missing|max   f32: infinities are missing values as NaN is (default), or the\n"
    "                      largest finite values (+-FLT_MAX)\n"
    "  --quiet             no progress bar\n"
    "  -o, --output FILE   output brick file\n";

/* What `bricktool build` was asked. */
typedef struct build_opts {
  bv_build_params p;
  const char *dims_s, *type_s, *out, *grid, *format, *sattr, *oattr, *dattr, *steps, *series;
  int spacing_set, origin_set, big, quiet, no_dedup, direction_flag, space_flag, time_axis;
  uint64_t offset;
} build_opts;

/* --direction: nine numbers, row major, the voxel axes' world directions
 * as columns (a rotation or reflection). */
static int parse_direction(const char *s, bv_build_params *p) {
  const char *q = s;
  for (int k = 0; k < 9; k++) {
    char *end;
    p->direction[k] = strtod(q, &end);
    if (end == q || (k < 8 && *end != ',') || (k == 8 && *end))
      return fail("--direction '%s': expected 9 numbers separated by commas (row major)", s);
    q = end + 1;
  }
  if (!bv_direction_valid(p->direction))
    return fail("--direction '%s': not a rotation or reflection (orthonormal columns)", s);
  p->direction_set = 1;
  return 0;
}

/* One option of `build`: 0, -1 for --help (printed), or an exit status. */
static int build_option(int c, char **argv, build_opts *o) {
  bv_build_params *p = &o->p;
  uint64_t v;
  switch (c) {
  case 'd': o->dims_s = optarg; return 0;
  case 't': o->type_s = optarg; return 0;
  case 'e':
    if (strcmp(optarg, "little") != 0 && strcmp(optarg, "big") != 0)
      return fail("--endian '%s': expected little or big", optarg);
    o->big = strcmp(optarg, "big") == 0;
    return 0;
  case 'O': return parse_u64("--offset", optarg, &o->offset) ? EXIT_USAGE : 0;
  case 'S':
    if (parse_vec3("--spacing", optarg, p->spacing)) return EXIT_USAGE;
    o->spacing_set = 1;
    for (int a = 0; a < 3; a++)
      if (!(p->spacing[a] > 0)) return fail("--spacing '%s': must be positive", optarg);
    return 0;
  case 'G': o->origin_set = 1; return parse_vec3("--origin", optarg, p->origin) ? EXIT_USAGE : 0;
  case 'g': o->grid = optarg; return 0;
  case 'F':
    o->format = optarg;
    for (const char *const *f = bv_source_formats(); *f; f++)
      if (!strcmp(*f, optarg)) return 0;
    return fail("--format '%s': expected nrrd, nifti, tiff, hdf5, mrc, zarr or raw", optarg);
  case 'A': o->sattr = optarg; return 0;
  case 'Y': o->oattr = optarg; return 0;
  case 'X': o->dattr = optarg; return 0;
  case 'K':
    if (parse_u64("--time-axis", optarg, &v)) return EXIT_USAGE;
    if (v > 3) return fail("--time-axis %s: expected an axis of a 4-D dataset, 0 .. 3", optarg);
    o->time_axis = (int)v + 1;
    return 0;
  case 'V': return parse_levels(optarg, &p->levels) ? EXIT_USAGE : 0;
  case 'b':
    if (parse_u64("--brick", optarg, &v)) return EXIT_USAGE;
    if (v != 16 && v != 32 && v != 64 && v != 128)
      return fail("--brick %s: expected 16, 32, 64 or 128", optarg);
    p->brick = (uint32_t)v;
    return 0;
  case 'c':
    if (bv_codec_parse(optarg, &p->codec) != 0)
      return fail("--codec '%s': expected none, zstd, blosc-lz4 or blosc-zstd", optarg);
    if (!bv_codec_available(p->codec))
      return fail("--codec %s: not available in this build", optarg);
    return 0;
  case 'l':
    if (parse_u64("--level", optarg, &v)) return EXIT_USAGE;
    if (v < 1 || v > 22) return fail("--level %s: expected 1..22", optarg);
    p->level = (int)v;
    return 0;
  case 'T':
    if (parse_u64("--threads", optarg, &v)) return EXIT_USAGE;
    if (v < 1 || v > 64) return fail("--threads %s: expected 1..64", optarg);
    p->threads = (int)v;
    return 0;
  case 'q': o->quiet = 1; return 0;
  case 'P': o->steps = optarg; return 0;
  case 'N': o->no_dedup = 1; return 0;
  case 'E': o->series = optarg; return 0;
  case 'R': o->direction_flag = 1; return parse_direction(optarg, p);
  case 'W':
    if (strcasecmp(optarg, "ras") && strcasecmp(optarg, "lps"))
      return fail("--space '%s': expected ras or lps", optarg);
    p->space = strcasecmp(optarg, "ras") ? BV_SPACE_LPS : BV_SPACE_RAS;
    o->space_flag = 1;
    return 0;
  case 'I':
    if (strcmp(optarg, "missing") && strcmp(optarg, "max"))
      return fail("--inf '%s': expected missing or max", optarg);
    p->inf_values = !strcmp(optarg, "max");
    return 0;
  case 'o': o->out = optarg; return 0;
  case 'h': fputs(build_help, stdout); return -1;
  default: return bad_option(c, argv);
  }
}

/* An OpenVDB grid as the volume (its dims, spacing and origin unless set). */
static int build_vdb(build_opts *o, const char *in) {
#ifdef BV_HAVE_OPENVDB
  bv_build_params *p = &o->p;
  if (o->dims_s || o->type_s || o->big || o->offset)
    return fail("--dims, --type, --endian and --offset do not apply to OpenVDB input %s", in);
  bv_diag d = {0};
  bv_vdb *vg;
  if (vdb_load(in, &d) != 0 || vdb.open(in, &vg, &d) != 0) return fail("%s", d.msg);
  bv_vdb_meta m;
  if (vdb.select(vg, o->grid, &m, &d) != 0) {
    vdb.close(vg);
    return fail("%s", d.msg);
  }
  p->type = BV_TYPE_F32;
  for (int a = 0; a < 3; a++) {
    p->dims[a] = (uint64_t)m.dims[a];
    if (!o->spacing_set) p->spacing[a] = m.spacing[a];
    if (!o->origin_set) p->origin[a] = m.origin[a];
  }
  p->background = m.background;
  p->flags = m.level_set ? BV_HDR_LEVEL_SET : 0;
  char src[BV_SOURCE_MAX];
  const char *base = strrchr(in, '/') ? strrchr(in, '/') + 1 : in;
  int gi = 0;
  for (int i = 0; i < vdb.grid_count(vg); i++)
    if (o->grid ? !strcmp(vdb.grid(vg, i)->name, o->grid) : vdb.grid(vg, i)->scalar) {
      gi = i;
      break;
    }
  snprintf(src, sizeof src,
           "openvdb %.80s grid '%.60s' (%.20s, %.20s), bbox from (%lld, %lld, %lld)", base,
           vdb.grid(vg, gi)->name, vdb.grid(vg, gi)->type, vdb.grid(vg, gi)->grid_class,
           (long long)m.bbox_min[0], (long long)m.bbox_min[1], (long long)m.bbox_min[2]);
  p->source = src;
  int rc = run_build(p, vdb.read_slices, vg, o->out, o->quiet, &d);
  vdb.close(vg);
  return rc == 0 ? 0 : fail("%s", d.msg);
#else
  (void)o;
  return fail("%s: this build has no OpenVDB support", in);
#endif
}

/* The build's layout from what the file says (flags win for the frame). */
static void source_params(const build_opts *o, const bv_source_info *si, bv_build_params *p) {
  p->type = si->type;
  if (!o->direction_flag) { /* the file's frame, unless --direction gives one */
    p->direction_set = si->direction_known;
    memcpy(p->direction, si->direction, sizeof p->direction);
    if (!o->space_flag) p->space = (bv_space)si->space; /* a file that names none: --space */
  }
  for (int a = 0; a < 3; a++) {
    p->dims[a] = si->dims[a];
    if (!o->spacing_set) p->spacing[a] = si->spacing[a];
    if (!o->origin_set) p->origin[a] = si->origin[a];
  }
}

/* A series read through the importers: the t-th file of a list, or step t
 * of one 4-D file (in). */
typedef struct src_series {
  const build_opts *o;
  char **files;
  const char *in;
  char line[BV_SOURCE_MAX];
} src_series;

static int src_step_open(void *ctx, uint32_t t, bv_build_params *p, bv_slice_fn *fn, void **out,
                         char *name, size_t cap, bv_diag *d) {
  src_series *ss = ctx;
  bv_source_opts so;
  memset(&so, 0, sizeof so);
  so.format = ss->o->format;
  so.spacing_attr = ss->o->sattr;
  so.origin_attr = ss->o->oattr;
  so.direction_attr = ss->o->dattr;
  so.time_axis = ss->o->time_axis;
  const char *path = ss->files ? ss->files[t] : ss->in;
  so.step = ss->files ? 0 : t;
  so.series = ss->o->series;
  snprintf(name, cap, ss->files ? "%s" : "%s (step %u)", path, t);
  bv_source *src;
  int rc = import_load(path, d);
  if (rc == 0 && (rc = imp.open(path, &so, &src, d)) != 0) return rc;
  if (rc != 0) return rc;
  if (ss->files && imp.info(src)->steps > 1) {
    imp.close(src);
    return bv_diag_set(d, BV_EINVAL, "%s: a 4-D file in a --steps list (build it alone)", path);
  }
  source_params(ss->o, imp.info(src), p);
  imp.describe(src, ss->line, sizeof ss->line);
  p->source = ss->line;
  *fn = imp.read_slices;
  *out = src;
  return 0;
}

static void src_step_close(void *ctx, void *src) {
  (void)ctx;
  imp.close(src);
}

/* --steps 'PATTERN': the files it matches, one step each. */
static int build_steps(build_opts *o, const char *in) {
  if (in) return fail("--steps gives the inputs; %s is one too many", in);
  if (o->out == NULL) return fail("-o OUT.bv is required");
  if (o->dims_s || o->type_s || o->big || o->offset || o->grid)
    return fail("--steps: each file says its own layout (raw files by their names)");
  bv_diag d = {0};
  char **files;
  uint32_t n;
  if (bt_glob_steps(o->steps, &files, &n, &d) != 0) return fail("%s", d.msg);
  for (uint32_t i = 0; i < n; i++)
    if (!strcmp(files[i], o->out)) {
      bt_free_list(files, n);
      return fail("output %s is one of the inputs", o->out);
    }
  src_series ss = {o, files, NULL, ""};
  const bt_step_src st = {src_step_open, src_step_close, &ss};
  int rc = bt_build_series(&o->p, n, &st, o->out, !o->no_dedup, o->quiet, &d);
  bt_free_list(files, n);
  return rc ? fail("%s", d.msg) : 0;
}

/* A file the importers read (NRRD, NIfTI, TIFF, HDF5, MRC), which says its
 * own layout. */
static int build_source(build_opts *o, const char *in) {
  bv_build_params *p = &o->p;
  bv_diag d = {0};
  if (o->big || o->offset)
    return fail("--endian and --offset apply to raw input only; %s says its own layout", in);
  bv_source_opts so;
  memset(&so, 0, sizeof so);
  so.format = o->format;
  so.spacing_attr = o->sattr;
  so.origin_attr = o->oattr;
  so.direction_attr = o->dattr;
  so.time_axis = o->time_axis;
  so.series = o->series;
  bv_source *src;
  if (import_load(in, &d) != 0 || imp.open(in, &so, &src, &d) != 0) return fail("%s", d.msg);
  const bv_source_info *si = imp.info(src);
  if (si->steps > 1) { /* a 4-D file: a time series */
    const uint32_t T = (uint32_t)(si->steps < BV_MAX_STEPS ? si->steps : BV_MAX_STEPS + 1);
    imp.close(src);
    if (T > BV_MAX_STEPS) return fail("%s: more than %u time steps", in, BV_MAX_STEPS);
    src_series ss = {o, NULL, in, ""};
    const bt_step_src st = {src_step_open, src_step_close, &ss};
    return bt_build_series(p, T, &st, o->out, !o->no_dedup, o->quiet, &d) ? fail("%s", d.msg) : 0;
  }
  source_params(o, si, p);
  char src_line[BV_SOURCE_MAX];
  imp.describe(src, src_line, sizeof src_line);
  p->source = src_line;
  int rc = run_build(p, imp.read_slices, src, o->out, o->quiet, &d);
  imp.close(src);
  return rc == 0 ? 0 : fail("%s", d.msg);
}

/* Raw input: flags give the layout, or the file's name does. */
static int build_raw(build_opts *o, const char *in, int by_name, const uint64_t name_dims[3],
                     bv_type name_type) {
  bv_build_params *p = &o->p;
  bv_diag d = {0};
  const char *type_s = o->type_s;
  if (o->sattr || o->oattr || o->dattr || o->time_axis)
    return fail(
        "--spacing-attr, --origin-attr, --direction-attr and --time-axis apply to HDF5 "
        "input only");
  if (o->dims_s == NULL && by_name) {
    memcpy(p->dims, name_dims, sizeof p->dims);
    p->type = name_type;
    type_s = bv_type_name(name_type);
  } else {
    if (o->dims_s == NULL)
      return fail("--dims is required for raw input %s (or a name like vol_256x256x128_uint16.raw)",
                  in);
    if (type_s == NULL && by_name) type_s = bv_type_name(name_type);
    if (type_s == NULL) return fail("--type is required for raw input %s", in);
    if (bv_type_parse(type_s, &p->type) != 0)
      return fail("--type '%s': expected u8, u16, i16 or f32", type_s);
    if (bv_parse_dims(o->dims_s, bv_type_size(p->type), p->dims, &d) != 0) return fail("%s", d.msg);
  }
  bv_raw *raw;
  if (bv_raw_open(in, p->dims, p->type, o->big, o->offset, &raw, &d) != 0) return fail("%s", d.msg);
  char src[BV_SOURCE_MAX];
  const char *base = strrchr(in, '/') ? strrchr(in, '/') + 1 : in;
  snprintf(src, sizeof src,
           "raw %s %" PRIu64 "x%" PRIu64 "x%" PRIu64 " %s %s-endian offset %" PRIu64, base,
           p->dims[0], p->dims[1], p->dims[2], type_s, o->big ? "big" : "little", o->offset);
  p->source = src;
  if (bv_raw_can_view(raw)) p->view = bv_raw_view_slices;
  int rc = run_build(p, bv_raw_read_slices, raw, o->out, o->quiet, &d);
  bv_raw_close(raw);
  return rc == 0 ? 0 : fail("%s", d.msg);
}

static int cmd_build(int argc, char **argv) {
  static const struct option opts[] = {{"dims", required_argument, 0, 'd'},
                                       {"type", required_argument, 0, 't'},
                                       {"endian", required_argument, 0, 'e'},
                                       {"offset", required_argument, 0, 'O'},
                                       {"spacing", required_argument, 0, 'S'},
                                       {"origin", required_argument, 0, 'G'},
                                       {"brick", required_argument, 0, 'b'},
                                       {"codec", required_argument, 0, 'c'},
                                       {"level", required_argument, 0, 'l'},
                                       {"threads", required_argument, 0, 'T'},
                                       {"quiet", no_argument, 0, 'q'},
                                       {"output", required_argument, 0, 'o'},
                                       {"grid", required_argument, 0, 'g'},
                                       {"format", required_argument, 0, 'F'},
                                       {"spacing-attr", required_argument, 0, 'A'},
                                       {"origin-attr", required_argument, 0, 'Y'},
                                       {"direction-attr", required_argument, 0, 'X'},
                                       {"time-axis", required_argument, 0, 'K'},
                                       {"levels", required_argument, 0, 'V'},
                                       {"steps", required_argument, 0, 'P'},
                                       {"no-dedup", no_argument, 0, 'N'},
                                       {"series", required_argument, 0, 'E'},
                                       {"direction", required_argument, 0, 'R'},
                                       {"space", required_argument, 0, 'W'},
                                       {"inf", required_argument, 0, 'I'},
                                       {"help", no_argument, 0, 'h'},
                                       {0, 0, 0, 0}};
  build_opts o;
  memset(&o, 0, sizeof o);
  o.p = (bv_build_params)BV_BUILD_PARAMS_DEFAULTS;
  o.p.levels = 0; /* levels of detail down to one brick unless asked otherwise */
  int c, rc;
  while ((c = getopt_long(argc, argv, ":o:h", opts, NULL)) != -1)
    if ((rc = build_option(c, argv, &o)) != 0) return rc == -1 ? 0 : rc;
  if (o.steps) return build_steps(&o, optind == argc ? NULL : argv[optind]);
  if (optind != argc - 1) return fail("expected one input file (see --help)");
  const char *in = argv[optind];
  if (o.out == NULL) return fail("-o OUT.bv is required");
  if (strcmp(in, o.out) == 0) return fail("output %s is the input", o.out);
  if (is_vdb(in)) return build_vdb(&o, in);
  if (o.grid) return fail("--grid applies to OpenVDB input only");
  uint64_t name_dims[3];
  bv_type name_type;
  const int by_name = bv_source_raw_name(in, name_dims, &name_type) == 0;
  const int raw_input =
      (o.format && !strcmp(o.format, "raw")) || o.dims_s || o.type_s || (by_name && !o.format);
  return raw_input ? build_raw(&o, in, by_name, name_dims, name_type) : build_source(&o, in);
}

/* ---- verify ---- */
static int cmd_verify(int argc, char **argv) {
  static const struct option opts[] = {{"help", no_argument, 0, 'h'}, {0, 0, 0, 0}};
  int c;
  while ((c = getopt_long(argc, argv, ":h", opts, NULL)) != -1) {
    if (c == 'h') {
      puts(
          "usage: bricktool verify FILE\nChecks the structure and every checksum; exit 0 when "
          "intact, 1 naming the first bad part otherwise.");
      return 0;
    }
    return bad_option(c, argv);
  }
  if (optind != argc - 1) return fail("expected one FILE (see --help)");
  bv_diag d = {0};
  bv_file *f;
  int rc = bv_file_open(argv[optind], &f, &d);
  if (rc != 0) {
    fail("%s", d.msg);
    return rc == BV_EIO ? EXIT_USAGE : EXIT_DAMAGED;
  }
  rc = bv_file_verify(f, &d);
  uint64_t n = 0;
  const uint32_t nl = bv_file_levels(f), T = bv_file_steps(f);
  for (uint32_t t = 0; t < T; t++)
    for (uint32_t l = 0; l < nl; l++)
      n += bv_file_header(bv_file_level(bv_file_step(f, t), l))->nbricks;
  char levels_note[80] = "";
  int w = 0;
  if (nl > 1) w = snprintf(levels_note, sizeof levels_note, " in %u levels", nl);
  if (T > 1)
    snprintf(levels_note + w, sizeof levels_note - (size_t)w, "%s %u steps", nl > 1 ? "," : " in",
             T);
  bv_file_close(f);
  if (rc != 0) {
    fail("%s", d.msg);
    return EXIT_DAMAGED;
  }
  printf("%s: OK (%" PRIu64 " bricks%s)\n", argv[optind], n, levels_note);
  return 0;
}

/* ---- extract ---- */
static int cmd_extract(int argc, char **argv) {
  static const struct option opts[] = {{"output", required_argument, 0, 'o'},
                                       {"level", required_argument, 0, 'L'},
                                       {"step", required_argument, 0, 'S'},
                                       {"help", no_argument, 0, 'h'},
                                       {0, 0, 0, 0}};
  const char *out = NULL;
  uint64_t level = 0, step = 0;
  int c;
  while ((c = getopt_long(argc, argv, ":o:h", opts, NULL)) != -1) {
    switch (c) {
    case 'o': out = optarg; break;
    case 'L':
      if (parse_u64("--level", optarg, &level)) return EXIT_USAGE;
      break;
    case 'S':
      if (parse_u64("--step", optarg, &step)) return EXIT_USAGE;
      break;
    case 'h':
      puts(
          "usage: bricktool extract FILE [--level L] [--step T] -o OUT.raw\nWrites the volume "
          "(or its level of detail L, of time step T) back as a little-endian raw file (x "
          "fastest).");
      return 0;
    default: return bad_option(c, argv);
    }
  }
  if (optind != argc - 1) return fail("expected one FILE (see --help)");
  if (out == NULL) return fail("-o OUT.raw is required");
  bv_diag d = {0};
  bv_file *f;
  if (bv_file_open(argv[optind], &f, &d) != 0) return fail("%s", d.msg);
  if (step >= bv_file_steps(f)) {
    const uint32_t n = bv_file_steps(f);
    bv_file_close(f);
    return fail("%s: --step %" PRIu64 ": the file holds %u step%s", argv[optind], step, n,
                n > 1 ? "s" : "");
  }
  const bv_file *top = f;
  f = (bv_file *)bv_file_step(top, (uint32_t)step);
  if (level >= bv_file_levels(f)) {
    const uint32_t n = bv_file_levels(f);
    bv_file_close((bv_file *)top);
    return fail("%s: --level %" PRIu64 ": the file has level%s 0%s%u", argv[optind], level,
                n > 1 ? "s" : "", n > 1 ? " .. " : "", n > 1 ? n - 1 : 0);
  }
  int rc = bv_file_extract(bv_file_level(f, (uint32_t)level), out, &d);
  bv_file_close((bv_file *)top);
  return rc == 0 ? 0 : fail("%s", d.msg);
}

static const char main_help[] =
    "usage: bricktool COMMAND [options]\n"
    "  gen      write a synthetic raw volume\n"
    "  build    turn a raw volume into a brick file\n"
    "  info     describe a brick file\n"
    "  verify   check a brick file's structure and checksums\n"
    "  extract  write a brick file's volume back as raw\n"
    "'bricktool COMMAND --help' describes each command.\n";

int main(int argc, char **argv) {
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGHUP, on_signal);
  /* A write past RLIMIT_FSIZE then fails with EFBIG and takes the error path
   * (temporary file removed) instead of killing the process. */
  signal(SIGXFSZ, SIG_IGN);
  if (argc < 2) {
    fputs(main_help, stderr);
    return EXIT_USAGE;
  }
  const char *cmd = argv[1];
  if (strcmp(cmd, "--help") == 0 || strcmp(cmd, "-h") == 0 || strcmp(cmd, "help") == 0) {
    fputs(main_help, stdout);
    return 0;
  }
  static char name[64];
  snprintf(name, sizeof name, "bricktool %s", cmd);
  cmd_name = name;
  opterr = 0;
  argc--;
  argv++;
  if (strcmp(cmd, "gen") == 0) return cmd_gen(argc, argv);
  if (strcmp(cmd, "build") == 0) return cmd_build(argc, argv);
  if (strcmp(cmd, "info") == 0) return cmd_info(argc, argv);
  if (strcmp(cmd, "verify") == 0) return cmd_verify(argc, argv);
  if (strcmp(cmd, "extract") == 0) return cmd_extract(argc, argv);
  cmd_name = "bricktool";
  return fail("unknown command '%s' (see --help)", cmd);
}
