/* brickrender - ray-cast a brick file, on one rank or many (mpirun).
 *
 *   brickrender STORE.bv -o out.png [options]      (see --help)
 *
 * Exit status 0 on success, 2 on any error (bad arguments, bad input, a
 * failure on any rank). */
#define _GNU_SOURCE
#include <cjson/cJSON.h>
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <mpi.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_image.h"
#include "bv_io.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_scene_json.h"
#include "bv_tf.h"

static int rank = 0;

static int fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int fail(const char *fmt, ...) {
  if (rank == 0) {
    va_list ap;
    va_start(ap, fmt);
    fputs("brickrender: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
  }
  return 2;
}

static const char help[] =
    "usage: brickrender STORE.bv -o OUT.png [options]\n"
    "  --scene FILE        JSON scene; flags override its fields\n"
    "  --width W --height H  image size (default 512x512)\n"
    "  --mode M            dvr (default) | iso | mip\n"
    "  --tf FILE           transfer function (project JSON or ParaView colour map)\n"
    "  --iso V             iso value (default: 0 for level sets, else mid-range)\n"
    "  --azimuth DEG --elevation DEG --distance D   orbit camera (default 30, 25, framing)\n"
    "  --fov DEG           vertical field of view (default 30)\n"
    "  --ortho             orthographic projection\n"
    "  --quality Q         fast | balanced (default) | exact: a preset of the five\n"
    "                      settings below, which scene fields and flags then override\n"
    "  --step S            sample distance in voxels of the smallest spacing (default 1)\n"
    "  --interp I          nearest | linear (default) | cubic (Catmull-Rom)\n"
    "  --ert A             early ray termination opacity (default 0.99; 1 disables)\n"
    "  --precision P       float (default) | double (exact transfer function)\n"
    "  --jitter J          move each ray's samples by J * (u - 1/2) steps, u in [0, 1)\n"
    "                      hashed from the pixel and --seed N (default 0: off)\n"
    "  --tile N            tile edge in pixels (default 32)\n"
    "  --threads N         threads per rank (default: one per CPU)\n"
    "  --ranks-only        one thread per rank\n"
    "  --cache-mb M        brick cache budget per rank in MiB (default 256)\n"
    "  --transport T       rma (default) | rr (request/reply with a helper thread)\n"
    "  --frames N --rotate DEG   render N frames turning DEG about the vertical axis;\n"
    "                      with a printf pattern in -o (out_%03d.png) every frame is written\n"
    "  --stats FILE        per-frame, per-rank statistics as JSON\n"
    "  --float FILE        premultiplied RGBA float32 image (.npy)\n"
    "  --no-skip           sample every brick (for checking that skipping changes nothing)\n"
    "  --no-neighbors      take tiles strictly in cost order (no preference for the\n"
    "                      neighbour of the previous tile, whose bricks are cached)\n"
    "  --no-simd           the scalar kernel only (the 16-wide AVX-512 or 8-wide AVX2 one\n"
    "                      is used where the CPU has it; the images agree to float rounding)\n"
    "  --quiet             no summary line\n";

typedef struct opts {
  const char *store, *out, *tf_path, *stats, *npy, *scene;
  bv_scene_doc doc; /* scene and camera settings: defaults, then the scene file, then flags */
  int quiet, quality_flag;
  bv_transport transport;
} opts;

static int num(const char *flag, const char *s, double *v) {
  char *e;
  errno = 0;
  double x = strtod(s, &e);
  if (errno || e == s || *e || !isfinite(x)) return fail("%s '%s': expected a number", flag, s);
  *v = x;
  return 0;
}

/* A number for flag, within the range of the scene field of the same
 * meaning (one table for both). */
static int num_field(const char *flag, const char *field, const char *s, double *v) {
  if (num(flag, s, v)) return 2;
  bv_diag d;
  if (bv_scene_field_check(field, *v, &d) != 0) return fail("%s %s: %s", flag, s, d.msg);
  return 0;
}

static int parse_mode(const char *s, bv_mode *m) {
  return bv_mode_parse(s, m) ? fail("--mode '%s': expected dvr, iso or mip", s) : 0;
}

static int parse_interp(const char *s, bv_interp *m) {
  return bv_interp_parse(s, m) ? fail("--interp '%s': expected nearest, linear or cubic", s) : 0;
}

static int parse_precision(const char *s, bv_precision *p) {
  return bv_precision_parse(s, p) ? fail("--precision '%s': expected float or double", s) : 0;
}

static int parse_quality(const char *s, bv_scene *sc) {
  if (bv_scene_quality(sc, s) != 0) return fail("--quality '%s': expected fast, balanced or exact", s);
  return 0;
}

static int parse_seed(const char *s, uint64_t *seed) {
  char *e;
  errno = 0;
  unsigned long long v = strtoull(s, &e, 0);
  if (errno || e == s || *e || *s == '-') return fail("--seed '%s': expected a non-negative integer", s);
  *seed = v;
  return 0;
}

/* Scene file fields, applied before the flags. */
static int load_scene(opts *o, bv_diag *d) {
  FILE *f = fopen(o->scene, "rb");
  if (f == NULL) return fail("%s: cannot open scene: %s", o->scene, strerror(errno));
  char *buf = malloc(1 << 20);
  size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
  int too_big = buf && n == (1 << 20) - 1 && fgetc(f) != EOF;
  fclose(f);
  if (buf == NULL) return fail("out of memory");
  if (too_big) {
    free(buf);
    return fail("%s: scene file larger than 1 MiB", o->scene);
  }
  buf[n] = '\0';
  int rc = bv_scene_doc_parse(buf, o->scene, o->quality_flag, &o->doc, d);
  free(buf);
  if (rc) return fail("%s", d->msg);
  if (o->doc.tf_path[0]) o->tf_path = o->doc.tf_path;
  return 0;
}

static int parse(int argc, char **argv, opts *o, bv_diag *d) {
  static const struct option lo[] = {
      {"output", required_argument, 0, 'o'}, {"scene", required_argument, 0, 'S'},
      {"width", required_argument, 0, 'W'},  {"height", required_argument, 0, 'H'},
      {"mode", required_argument, 0, 'm'},   {"tf", required_argument, 0, 'T'},
      {"iso", required_argument, 0, 'i'},    {"azimuth", required_argument, 0, 'a'},
      {"elevation", required_argument, 0, 'e'}, {"distance", required_argument, 0, 'D'},
      {"fov", required_argument, 0, 'F'},    {"ortho", no_argument, 0, 'O'},
      {"step", required_argument, 0, 's'},   {"interp", required_argument, 0, 'I'},
      {"ert", required_argument, 0, 'E'},    {"tile", required_argument, 0, 't'},
      {"threads", required_argument, 0, 'n'}, {"ranks-only", no_argument, 0, 'R'},
      {"cache-mb", required_argument, 0, 'c'}, {"transport", required_argument, 0, 'x'},
      {"frames", required_argument, 0, 'f'}, {"rotate", required_argument, 0, 'r'},
      {"stats", required_argument, 0, 'j'},  {"float", required_argument, 0, 'p'},
      {"no-skip", no_argument, 0, 'K'},      {"quiet", no_argument, 0, 'q'},
      {"no-neighbors", no_argument, 0, 'N'}, {"quality", required_argument, 0, 'Q'},
      {"precision", required_argument, 0, 'P'}, {"jitter", required_argument, 0, 'J'},
      {"seed", required_argument, 0, 'Z'},   {"no-simd", no_argument, 0, 'V'},
      {"help", no_argument, 0, 'h'},         {0, 0, 0, 0}};
  /* The preset, then the scene file, so flags override both. */
  for (int i = 1; i < argc; i++) {
    const char *arg = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
    if (!strncmp(arg, "--scene=", 8)) o->scene = arg + 8;
    else if (!strcmp(arg, "--scene") && val) o->scene = val;
    if (!strncmp(arg, "--quality=", 10)) val = arg + 10;
    else if (strcmp(arg, "--quality") != 0) continue;
    if (val == NULL) break; /* getopt reports the missing value */
    if (parse_quality(val, &o->doc.sc)) return 2;
    o->quality_flag = 1;
  }
  if (o->scene && load_scene(o, d)) return 2;
  opterr = 0;
  int c;
  double v;
  while ((c = getopt_long(argc, argv, ":o:h", lo, NULL)) != -1) {
    switch (c) {
    case 'o': o->out = optarg; break;
    case 'S': case 'Q': break;
    case 'P': if (parse_precision(optarg, &o->doc.sc.precision)) return 2; break;
    case 'J': if (num_field("--jitter", "jitter", optarg, &o->doc.sc.jitter)) return 2; break;
    case 'Z': if (parse_seed(optarg, &o->doc.sc.seed)) return 2; break;
    case 'W': if (num_field("--width", "width", optarg, &v)) return 2; o->doc.sc.width = (uint32_t)v; break;
    case 'H': if (num_field("--height", "height", optarg, &v)) return 2; o->doc.sc.height = (uint32_t)v; break;
    case 'm': if (parse_mode(optarg, &o->doc.sc.mode)) return 2; o->doc.mode_set = 1; break;
    case 'T': o->tf_path = optarg; break;
    case 'i': if (num_field("--iso", "iso", optarg, &o->doc.sc.iso)) return 2; o->doc.iso_set = 1; break;
    case 'a': if (num_field("--azimuth", "azimuth", optarg, &o->doc.azimuth)) return 2; break;
    case 'e': if (num_field("--elevation", "elevation", optarg, &o->doc.elevation)) return 2; break;
    case 'D': if (num_field("--distance", "distance", optarg, &o->doc.distance)) return 2; break;
    case 'F': if (num_field("--fov", "fov", optarg, &o->doc.fov)) return 2; break;
    case 'O': o->doc.ortho = 1; break;
    case 's': if (num_field("--step", "step", optarg, &o->doc.sc.step)) return 2; break;
    case 'I': if (parse_interp(optarg, &o->doc.sc.interp)) return 2; break;
    case 'E': if (num_field("--ert", "ert", optarg, &o->doc.sc.ert)) return 2; break;
    case 't': if (num_field("--tile", "tile", optarg, &v)) return 2; o->doc.sc.tile = (uint32_t)v; break;
    case 'n': if (num_field("--threads", "threads", optarg, &v)) return 2; o->doc.sc.threads = (int)v; break;
    case 'R': o->doc.sc.threads = 1; break;
    case 'c': if (num_field("--cache-mb", "cache_mb", optarg, &o->doc.cache_mb)) return 2; break;
    case 'x':
      if (!strcmp(optarg, "rma")) o->transport = BV_TRANSPORT_RMA;
      else if (!strcmp(optarg, "rr")) o->transport = BV_TRANSPORT_RR;
      else return fail("--transport '%s': expected rma or rr", optarg);
      break;
    case 'f': if (num_field("--frames", "frames", optarg, &v)) return 2; o->doc.frames = (int)v; break;
    case 'r': if (num_field("--rotate", "rotate", optarg, &o->doc.rotate)) return 2; break;
    case 'j': o->stats = optarg; break;
    case 'p': o->npy = optarg; break;
    case 'K': o->doc.sc.skip = 0; break;
    case 'N': o->doc.sc.prefer_neighbors = 0; break;
    case 'V': o->doc.sc.simd = 0; break;
    case 'q': o->quiet = 1; break;
    case 'h': if (rank == 0) fputs(help, stdout); return 1;
    case ':': return fail("option '%s' needs a value", argv[optind - 1]);
    default: return fail("unknown option '%s' (see --help)", argv[optind - 1]);
    }
  }
  if (optind != argc - 1) return fail("expected one STORE.bv (see --help)");
  o->store = argv[optind];
  if (o->out == NULL) return fail("-o OUT.png is required");
  if (o->tf_path && bv_tf_load(o->tf_path, &o->doc.sc.tf, d)) return fail("%s", d->msg);
  return 0;
}

typedef struct rank_stats {
  double render_s, busy_s, comm_s, fetch_wait_s, samples, tiles, acquired, skipped, fetches, bytes,
      idle_s, samples_leapt;
} rank_stats;

/* Expands the first "%d" or "%0Nd" of pattern with n; other text is kept. */
static void frame_path(const char *pattern, int n, char *out, size_t cap) {
  const char *p = strchr(pattern, '%');
  int width = 0;
  const char *q = p ? p + 1 : NULL;
  while (q && *q >= '0' && *q <= '9') width = width * 10 + (*q++ - '0');
  if (p == NULL || *q != 'd' || width > 12) {
    snprintf(out, cap, "%s", pattern);
    return;
  }
  snprintf(out, cap, "%.*s%0*d%s", (int)(p - pattern), pattern, width, n, q + 1);
}

static int write_frame(const opts *o, int frame, const float *img, bv_diag *d) {
  char path[4096];
  frame_path(o->out, frame, path, sizeof path);
  uint32_t w = o->doc.sc.width, h = o->doc.sc.height;
  uint8_t *px = malloc((size_t)w * h * 3);
  if (px == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  for (size_t i = 0; i < (size_t)w * h; i++)
    for (int c = 0; c < 3; c++) {
      double v = img[i * 4 + c]; /* premultiplied: over black */
      v = v < 0 ? 0 : v > 1 ? 1 : v;
      px[i * 3 + c] = (uint8_t)lrint(255.0 * pow(v, 1 / 2.2));
    }
  int rc = bv_png_write(path, w, h, 3, px, d);
  free(px);
  if (rc == 0 && o->npy) rc = bv_npy_write(o->npy, w, h, 4, img, d);
  return rc;
}

int main(int argc, char **argv) {
  int provided, size;
  MPI_Init_thread(&argc, &argv, MPI_THREAD_MULTIPLE, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  opts o;
  memset(&o, 0, sizeof o);
  bv_scene_defaults(&o.doc.sc);
  o.doc.azimuth = 30;
  o.doc.elevation = 25;
  o.doc.fov = 30;
  o.doc.frames = 1;
  o.doc.cache_mb = 256;
  bv_diag d = {0};
  int rc = parse(argc, argv, &o, &d);
  if (rc != 0) {
    MPI_Finalize();
    return rc == 1 ? 0 : 2;
  }
  if (provided < MPI_THREAD_MULTIPLE && (o.doc.sc.threads != 1 || o.transport == BV_TRANSPORT_RR)) {
    if (size > 1) {
      fail("MPI lacks MPI_THREAD_MULTIPLE: use --ranks-only and --transport rma");
      MPI_Finalize();
      return 2;
    }
  }
  bv_store_options so = BV_STORE_OPTIONS_DEFAULTS;
  so.cache_bytes = (size_t)(o.doc.cache_mb * 1048576.0);
  so.transport = o.transport;
  bv_store *s;
  if ((rc = bv_store_open(o.store, MPI_COMM_WORLD, &so, &s, &d)) != 0) {
    if (rank == 0 || !strstr(d.msg, "failed to open")) fprintf(stderr, "brickrender: %s\n", d.msg);
    MPI_Finalize();
    return 2;
  }
  const bv_header *h = bv_file_header(bv_store_file(s));
  if (o.doc.sc.tf.ncolor == 0) bv_tf_default(h, &o.doc.sc.tf);
  if (!o.doc.mode_set && (h->flags & BV_HDR_LEVEL_SET)) o.doc.sc.mode = BV_MODE_ISO;
  if (!o.doc.iso_set) o.doc.sc.iso = (h->flags & BV_HDR_LEVEL_SET) ? 0.0 : 0.5 * (h->vmin + h->vmax);
  float *img = rank == 0 ? malloc((size_t)o.doc.sc.width * o.doc.sc.height * 4 * sizeof(float)) : NULL;
  cJSON *js = rank == 0 ? cJSON_CreateObject() : NULL;
  cJSON *jframes = js ? cJSON_AddArrayToObject(js, "frames") : NULL;
  rank_stats *all = rank == 0 ? malloc(sizeof *all * size) : NULL;
  double total = 0;
  for (int fi = 0; fi < o.doc.frames && rc == 0; fi++) {
    bv_camera cam;
    bv_camera_orbit(h, o.doc.azimuth + fi * o.doc.rotate, o.doc.elevation, o.doc.distance, o.doc.fov, o.doc.ortho, &cam);
    bv_frame_stats st;
    rc = bv_render_frame(s, &o.doc.sc, &cam, img, NULL, &st, &d);
    if (rc != 0) break;
    total += st.render_s;
    rank_stats mine = {st.render_s, st.busy_s, st.comm_s, st.fetch_wait_s, (double)st.samples,
                       (double)st.tiles, (double)st.bricks_acquired, (double)st.bricks_skipped,
                       (double)st.remote_fetches, (double)st.bytes_fetched, st.idle_s,
                       (double)st.samples_leapt};
    MPI_Gather(&mine, sizeof mine / sizeof(double), MPI_DOUBLE, all, sizeof mine / sizeof(double),
               MPI_DOUBLE, 0, MPI_COMM_WORLD);
    if (rank == 0) {
      int last = fi == o.doc.frames - 1;
      if (strchr(o.out, '%') || last) rc = write_frame(&o, fi, img, &d);
      double maxb = 0, sumb = 0;
      cJSON *jf = cJSON_CreateObject(), *jr = cJSON_AddArrayToObject(jf, "ranks");
      cJSON_AddNumberToObject(jf, "frame", fi);
      cJSON_AddNumberToObject(jf, "azimuth", o.doc.azimuth + fi * o.doc.rotate);
      cJSON_AddNumberToObject(jf, "rays", (double)st.rays);
      cJSON_AddNumberToObject(jf, "bricks_visible", (double)st.bricks_visible);
      cJSON_AddNumberToObject(jf, "bricks_skipped", (double)st.bricks_skipped);
      for (int r = 0; r < size; r++) {
        rank_stats *q = &all[r];
        cJSON *o1 = cJSON_CreateObject();
        cJSON_AddNumberToObject(o1, "rank", r);
        cJSON_AddNumberToObject(o1, "render_s", q->render_s);
        cJSON_AddNumberToObject(o1, "busy_s", q->busy_s);
        cJSON_AddNumberToObject(o1, "comm_s", q->comm_s);
        cJSON_AddNumberToObject(o1, "fetch_wait_s", q->fetch_wait_s);
        cJSON_AddNumberToObject(o1, "idle_s", q->idle_s);
        cJSON_AddNumberToObject(o1, "samples", q->samples);
        cJSON_AddNumberToObject(o1, "samples_leapt", q->samples_leapt);
        cJSON_AddNumberToObject(o1, "tiles", q->tiles);
        cJSON_AddNumberToObject(o1, "bricks_acquired", q->acquired);
        cJSON_AddNumberToObject(o1, "remote_fetches", q->fetches);
        cJSON_AddNumberToObject(o1, "bytes_fetched", q->bytes);
        cJSON_AddItemToArray(jr, o1);
        maxb = fmax(maxb, q->busy_s);
        sumb += q->busy_s;
      }
      cJSON_AddNumberToObject(jf, "load_imbalance", sumb > 0 ? maxb / (sumb / size) : 1.0);
      cJSON_AddItemToArray(jframes, jf);
    }
    MPI_Bcast(&rc, 1, MPI_INT, 0, MPI_COMM_WORLD);
  }
  if (rc == 0 && rank == 0) {
    bv_store_counters c;
    bv_store_get_counters(s, &c);
    char *cs = bv_store_counters_json(&c, 0);
    cJSON_AddItemToObject(js, "store_rank0", cJSON_Parse(cs));
    free(cs);
    if (o.stats) {
      char *txt = cJSON_Print(js);
      bv_outfile of;
      if (txt == NULL) rc = bv_diag_set(&d, BV_ENOMEM, "out of memory");
      else if ((rc = bv_outfile_open(&of, o.stats, &d)) == 0) {
        if ((rc = bv_pwrite_full(of.fd, txt, strlen(txt), 0)) != 0) {
          rc = bv_diag_set(&d, rc, "%s: cannot write stats", o.stats);
          bv_outfile_abort(&of);
        } else {
          rc = bv_outfile_commit(&of, &d);
        }
      }
      free(txt);
    }
    if (!o.quiet && rc == 0)
      printf("%s: %ux%u, %d frame(s), %d rank(s), %.3f s per frame\n", o.out, o.doc.sc.width, o.doc.sc.height,
             o.doc.frames, size, total / o.doc.frames);
  }
  if (rc != 0 && (rank == 0 || rc != BV_EMPI)) fprintf(stderr, "brickrender: %s\n", d.msg);
  cJSON_Delete(js);
  free(all);
  free(img);
  bv_store_close(s);
  MPI_Finalize();
  return rc == 0 ? 0 : 2;
}
