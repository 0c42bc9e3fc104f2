/* brickrender - ray-cast a brick file, on one rank or many (mpirun).
 *
 *   brickrender STORE.bv -o out.png [options]      (see --help)
 *
 * Exit status 0 on success, 2 on any error (bad arguments, bad input, a
 * failure on any rank). */
#define _GNU_SOURCE
#include <cjson/cJSON.h>
#include <arpa/inet.h>
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <mpi.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <pthread.h>
#include <stdatomic.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "bv_image.h"
#include "bv_io.h"
#include "bv_launch.h"
#include "bv_par.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_tf.h"
#include "bv_view.h"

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
    "  --iso V1[:A1],V2[:A2],...  several iso-surfaces, each with opacity A (default 1),\n"
    "                      coloured by the transfer function, composited front to back\n"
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
    "  --transport T       auto (default) | rma | rr: how bricks, tiles and the image travel\n"
    "                      between ranks; rma: one-sided windows (shared memory, RDMA);\n"
    "                      rr: two-sided messages (rank 0 hands out tiles and collects them,\n"
    "                      a helper thread per rank serves bricks); auto: rma when every rank\n"
    "                      is on one node, else rr\n"
    "  --net-timeout S     ranks on several nodes: a rank that has made no progress for S\n"
    "                      seconds while rendering says which rank and node it waits for\n"
    "                      (a node or its link lost), and ends the job at 2 S (default 10;\n"
    "                      0: never)\n"
    "  --verbose           first line: ranks, nodes and the transport chosen\n"
    "  --no-prefetch       fetch other ranks' bricks only when a ray needs them (default: a\n"
    "                      tile asks for all its remote bricks before it starts)\n"
    "  --no-share-node     each rank maps only its own bricks and fetches the rest, even\n"
    "                      from ranks on its node (default: ranks on one node map one\n"
    "                      another's bricks and share the page cache)\n"
    "  --frames N --rotate DEG   render N frames turning DEG about the vertical axis;\n"
    "                      with a printf pattern in -o (out_%03d.png) every frame is written\n"
    "  --stats FILE        per-frame, per-rank statistics as JSON\n"
    "  --float FILE        premultiplied RGBA float32 image (.npy)\n"
    "  --no-skip           sample every brick (for checking that skipping changes nothing)\n"
    "  --no-neighbors      take tiles strictly in cost order (no preference for the\n"
    "                      neighbour of the previous tile, whose bricks are cached)\n"
    "  --simd K            auto (default: the 16-wide AVX-512 or 8-wide AVX2 kernel where\n"
    "                      the CPU has it) | avx2 (the 8-wide one) | off (scalar only);\n"
    "                      the widths agree bit for bit, scalar to float rounding\n"
    "  --no-simd           the same as --simd off\n"
    "  --clip-box x0,y0,z0,x1,y1,z1   keep only this box (voxel coordinates)\n"
    "  --clip-plane nx,ny,nz,d   keep n.p <= d (voxel coordinates; up to 6, repeatable)\n"
    "  --shade             shaded DVR (Blinn-Phong on the central-difference gradient)\n"
    "  --ambient A --diffuse D --specular S --shininess N   its terms (0.25, 0.65, 0.35, 40)\n"
    "  --light x,y,z       world direction towards the light (default: a headlight)\n"
    "  --gradient-opacity  opacity scaled by the gradient's magnitude\n"
    "  --shadows           light attenuated by the volume on its way from --light (DVR)\n"
    "  --adaptive          longer steps where little can show (DVR); error per run of\n"
    "                      steps at most --adaptive-tolerance T (default 0.004)\n"
    "  --lod auto|N        levels of detail of a file with levels (bricktool build --levels):\n"
    "                      auto (default) samples each brick at the coarsest level whose\n"
    "                      voxel spans at most --lod-pixels pixels; N: level N throughout.\n"
    "                      Opacity stays per level 0's voxel\n"
    "  --lod-pixels P      auto: the largest projected voxel in pixels (default 1)\n"
    "  --opacity-unit U    the length opacity is per (world units; default: level 0's\n"
    "                      smallest voxel spacing)\n"
    "  --serve [ADDR:]PORT  serve the interactive viewer (a web page and its WebSocket)\n"
    "                      instead of writing pictures; ADDR 127.0.0.1 unless given (port 0:\n"
    "                      any free one); prints the URL to open; SIGINT/SIGTERM stops it\n"
    "  --token T           the viewer's access token (default: a random one, in the URL)\n"
    "  --max-viewers N     viewer connections at once (default 4)\n"
    "  --quiet             no summary line\n";

typedef struct opts {
  const char *store, *out, *stats, *npy, *scene;
  int serve, port, max_viewers;
  char addr[64];
  const char *token;
  bv_scene_doc doc; /* scene and camera settings: defaults, then the scene file, then flags */
  int quiet, verbose, quality_flag;
  double net_timeout;
  bv_transport transport;
  int no_share_node, no_prefetch;
} opts;

/* Flags that set a scene field, by the field's name: the scene module checks
 * and applies them exactly as it does the field in a scene file. Flags
 * without a value set the field to value. */
static const struct flag_field {
  const char *flag, *field, *value;
} flag_fields[] = {
    {"width", "width", NULL},       {"height", "height", NULL},   {"mode", "mode", NULL},
    {"tf", "tf", NULL},             {"iso", "iso", NULL},         {"azimuth", "azimuth", NULL},
    {"elevation", "elevation", NULL}, {"distance", "distance", NULL}, {"fov", "fov", NULL},
    {"ortho", "ortho", "true"},     {"step", "step", NULL},       {"interp", "interp", NULL},
    {"ert", "ert", NULL},           {"tile", "tile", NULL},       {"threads", "threads", NULL},
    {"ranks-only", "threads", "1"}, {"cache-mb", "cache_mb", NULL}, {"frames", "frames", NULL},
    {"rotate", "rotate", NULL},     {"no-skip", "skip", "false"}, {"no-neighbors", "prefer_neighbors", "false"},
    {"precision", "precision", NULL}, {"jitter", "jitter", NULL}, {"seed", "seed", NULL},
    {"simd", "simd", NULL},         {"no-simd", "simd", "off"},
    {"clip-box", "clip_box", NULL}, {"clip-plane", "clip_planes", NULL},
    {"shade", "shade", "true"},     {"gradient-opacity", "gradient_opacity", "true"},
    {"ambient", "ambient", NULL},   {"diffuse", "diffuse", NULL},  {"specular", "specular", NULL},
    {"shininess", "shininess", NULL}, {"light", "light", NULL},
    {"adaptive", "adaptive", "true"}, {"adaptive-tolerance", "adaptive_tolerance", NULL},
    {"shadows", "shadows", "true"},  {"lod", "lod", NULL},
    {"lod-pixels", "lod_pixels", NULL}, {"opacity-unit", "opacity_unit", NULL},
};
#define NFLAG_FIELDS (int)(sizeof flag_fields / sizeof flag_fields[0])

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
  int rc = bv_scene_doc_parse(buf, o->scene, o->quality_flag, 1, &o->doc, d);
  free(buf);
  if (rc) return fail("%s", d->msg);
  if (o->doc.tf_path[0] && bv_tf_load(o->doc.tf_path, &o->doc.sc.tf, d)) return fail("%s", d->msg);
  return 0;
}

/* --serve [ADDR:]PORT: a numeric IPv4 address (default the loopback) and a port. */
static int parse_serve(const char *arg, opts *o) {
  const char *colon = strrchr(arg, ':'), *ps = colon ? colon + 1 : arg;
  snprintf(o->addr, sizeof o->addr, "127.0.0.1");
  if (colon) {
    char a[64];
    struct in_addr ia;
    if ((size_t)(colon - arg) >= sizeof a) return fail("--serve '%s': expected [ADDR:]PORT", arg);
    memcpy(a, arg, (size_t)(colon - arg));
    a[colon - arg] = '\0';
    if (inet_pton(AF_INET, a, &ia) != 1) return fail("--serve '%s': '%s' is not a numeric IPv4 address", arg, a);
    snprintf(o->addr, sizeof o->addr, "%s", a);
  }
  char *end;
  long p = strtol(ps, &end, 10);
  if (end == ps || *end || p < 0 || p > 65535) return fail("--serve '%s': expected a port in [0, 65535]", arg);
  o->port = (int)p;
  o->serve = 1;
  return 0;
}

/* 0: go on; 1: done (--help); 2: bad arguments (reported). */
static int parse(int argc, char **argv, opts *o, bv_diag *d) {
  enum { OPT_FIELD = 1000 };
  struct option lo[NFLAG_FIELDS + 16];
  int n = 0;
  for (int i = 0; i < NFLAG_FIELDS; i++)
    lo[n++] = (struct option){flag_fields[i].flag, flag_fields[i].value ? no_argument : required_argument,
                              0, OPT_FIELD + i};
  lo[n++] = (struct option){"output", required_argument, 0, 'o'};
  lo[n++] = (struct option){"scene", required_argument, 0, 'S'};
  lo[n++] = (struct option){"quality", required_argument, 0, 'Q'};
  lo[n++] = (struct option){"transport", required_argument, 0, 'x'};
  lo[n++] = (struct option){"no-share-node", no_argument, 0, 'N'};
  lo[n++] = (struct option){"no-prefetch", no_argument, 0, 'P'};
  lo[n++] = (struct option){"stats", required_argument, 0, 'j'};
  lo[n++] = (struct option){"float", required_argument, 0, 'p'};
  lo[n++] = (struct option){"quiet", no_argument, 0, 'q'};
  lo[n++] = (struct option){"verbose", no_argument, 0, 'v'};
  lo[n++] = (struct option){"net-timeout", required_argument, 0, 'X'};
  lo[n++] = (struct option){"serve", required_argument, 0, 'W'};
  lo[n++] = (struct option){"token", required_argument, 0, 'T'};
  lo[n++] = (struct option){"max-viewers", required_argument, 0, 'M'};
  lo[n++] = (struct option){"help", no_argument, 0, 'h'};
  lo[n] = (struct option){0, 0, 0, 0};
  /* --help first, then the preset, then the scene file, so flags override both. */
  for (int i = 1; i < argc; i++)
    if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
      fputs(help, stdout);
      return 1;
    }
  for (int i = 1; i < argc; i++) {
    const char *arg = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
    if (!strncmp(arg, "--scene=", 8)) o->scene = arg + 8;
    else if (!strcmp(arg, "--scene") && val) o->scene = val;
    if (!strncmp(arg, "--quality=", 10)) val = arg + 10;
    else if (strcmp(arg, "--quality") != 0) continue;
    if (val == NULL) break; /* getopt reports the missing value */
    if (bv_scene_doc_set(&o->doc, "quality", val, "--quality", d)) return fail("%s", d->msg);
    o->quality_flag = 1;
  }
  if (o->scene && load_scene(o, d)) return 2;
  opterr = 0;
  int c;
  while ((c = getopt_long(argc, argv, ":o:h", lo, NULL)) != -1) {
    if (c >= OPT_FIELD && c < OPT_FIELD + NFLAG_FIELDS) {
      const struct flag_field *ff = &flag_fields[c - OPT_FIELD];
      char label[32];
      snprintf(label, sizeof label, "--%s", ff->flag);
      if (bv_scene_doc_set(&o->doc, ff->field, ff->value ? ff->value : optarg, label, d))
        return fail("%s", d->msg);
      continue;
    }
    switch (c) {
    case 'o': o->out = optarg; break;
    case 'S': case 'Q': break;
    case 'x':
      if (!strcmp(optarg, "rma")) o->transport = BV_TRANSPORT_RMA;
      else if (!strcmp(optarg, "rr")) o->transport = BV_TRANSPORT_RR;
      else if (!strcmp(optarg, "auto")) o->transport = BV_TRANSPORT_AUTO;
      else return fail("--transport '%s': expected auto, rma or rr", optarg);
      break;
    case 'X': {
      char *end;
      errno = 0;
      o->net_timeout = strtod(optarg, &end);
      if (errno || end == optarg || *end || !(o->net_timeout >= 0) || o->net_timeout > 86400)
        return fail("--net-timeout '%s': expected seconds in [0, 86400]", optarg);
      break;
    }
    case 'v': o->verbose = 1; break;
    case 'N': o->no_share_node = 1; break;
    case 'P': o->no_prefetch = 1; break;
    case 'j': o->stats = optarg; break;
    case 'p': o->npy = optarg; break;
    case 'q': o->quiet = 1; break;
    case 'W':
      if (parse_serve(optarg, o)) return 2;
      break;
    case 'T':
      o->token = optarg;
      if (strlen(optarg) < 8 || strlen(optarg) > 64 || strspn(optarg, "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_") != strlen(optarg))
        return fail("--token: expected 8 to 64 letters, digits, '-' or '_'");
      break;
    case 'M': {
      char *end;
      long v = strtol(optarg, &end, 10);
      if (end == optarg || *end || v < 1 || v > 64) return fail("--max-viewers '%s': expected [1, 64]", optarg);
      o->max_viewers = (int)v;
      break;
    }
    case 'h': fputs(help, stdout); return 1;
    case ':': return fail("option '%s' needs a value", argv[optind - 1]);
    default: return fail("unknown option '%s' (see --help)", argv[optind - 1]);
    }
  }
  if (optind != argc - 1) return fail("expected one STORE.bv (see --help)");
  o->store = argv[optind];
  if (o->out == NULL && !o->serve) return fail("-o OUT.png is required (or --serve PORT)");
  if (o->token && !o->serve) return fail("--token needs --serve");
  return 0;
}

typedef struct rank_stats {
  double render_s, busy_s, comm_s, fetch_wait_s, samples, tiles, acquired, skipped, fetches, bytes,
      idle_s, samples_leapt, cache_hits;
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
  bv_rgb8_from_premul(img, (size_t)w * h, px); /* premultiplied: over black */
  int rc = bv_png_write(path, w, h, 3, px, d);
  free(px);
  if (rc == 0 && o->npy) rc = bv_npy_write(o->npy, w, h, 4, img, d);
  return rc;
}

/* Every rank's node name (MPI_Get_processor_name), on every rank. */
static char (*node_names(int size))[MPI_MAX_PROCESSOR_NAME] {
  char(*names)[MPI_MAX_PROCESSOR_NAME] = calloc((size_t)size, MPI_MAX_PROCESSOR_NAME);
  char mine[MPI_MAX_PROCESSOR_NAME] = "";
  int len = 0, ok = names != NULL, all = 0;
  MPI_Get_processor_name(mine, &len);
  MPI_Allreduce(&ok, &all, 1, MPI_INT, MPI_MIN, MPI_COMM_WORLD);
  if (!all) {
    free(names);
    return NULL;
  }
  MPI_Allgather(mine, MPI_MAX_PROCESSOR_NAME, MPI_CHAR, names, MPI_MAX_PROCESSOR_NAME, MPI_CHAR, MPI_COMM_WORLD);
  for (int r = 0; r < size; r++) names[r][MPI_MAX_PROCESSOR_NAME - 1] = '\0';
  return names;
}

/* The watchdog: across nodes a lost link does not end TCP connections, so
 * a rank waiting for another could wait for ever. While frames render
 * (bv_progress_arm), a rank whose work has stood still for the timeout
 * says which rank and node it waited for (and tells the viewer's clients),
 * and at twice the timeout ends the job (MPI_Abort, which mpirun carries
 * to every node it still reaches; SIGALRM ends this process if MPI_Abort
 * itself cannot). */
static struct {
  pthread_t tid;
  int on;
  atomic_int stop;
  double limit;
  char (*nodes)[MPI_MAX_PROCESSOR_NAME];
  int size;
  bv_store *s;
} wd;

static void *watchdog(void *p) {
  (void)p;
  int told = 0;
  while (!atomic_load(&wd.stop)) {
    struct timespec ts = {0, 200000000};
    nanosleep(&ts, NULL);
    double age;
    const char *what;
    int r;
    if (!bv_progress_stalled(wd.limit, &age, &what, &r)) {
      told = 0;
      continue;
    }
    /* Said once at the limit; mpirun, which loses the node's daemon too
     * (docs/cluster.md: keepalive), gets until twice the limit to end the job
     * itself, since MPI_Abort can wait for a daemon it no longer reaches. */
    if (told && age < 2 * wd.limit) continue;
    if (told) {
      alarm(5);
      MPI_Abort(MPI_COMM_WORLD, 2);
      _exit(2);
    }
    told = 1;
    if (r < 0 && wd.s != NULL) { /* waiting in a collective: which rank is silent? */
      r = bv_store_silent_rank(wd.s, 2.0);
      if (r >= 0) what = "an answer";
    }
    char msg[512];
    if (r >= 0 && r < wd.size)
      snprintf(msg, sizeof msg, "rank %d on %s: no progress for %.0f s while waiting for %s from rank %d on %s "
               "(a node or its link lost?); ending the job", rank, wd.nodes[rank], age, what ? what : "messages",
               r, wd.nodes[r]);
    else
      snprintf(msg, sizeof msg, "rank %d on %s: no progress for %.0f s%s%s (a node or its link lost?); ending the job",
               rank, wd.nodes[rank], age, what ? " while waiting for " : "", what ? what : "");
    fprintf(stderr, "brickrender: %s\n", msg);
    fflush(stderr);
    bv_view_tell_clients(msg);
  }
  return NULL;
}

static void watchdog_start(double limit, char (*nodes)[MPI_MAX_PROCESSOR_NAME], int size, bv_store *s) {
  if (limit <= 0 || bv_store_nodes(s) < 2) return; /* on one node no link is lost */
  wd.s = s;
  wd.limit = limit;
  wd.nodes = nodes;
  wd.size = size;
  wd.on = pthread_create(&wd.tid, NULL, watchdog, NULL) == 0;
}

static void watchdog_stop(void) {
  if (!wd.on) return;
  atomic_store(&wd.stop, 1);
  pthread_join(wd.tid, NULL);
  wd.on = 0;
}

int main(int argc, char **argv) {
  /* Arguments first: --help and bad flags answer before MPI starts (under a
   * launcher, only the first rank speaks). */
  rank = bv_launch_rank();
  opts o;
  memset(&o, 0, sizeof o);
  bv_scene_doc_defaults(&o.doc);
  o.transport = BV_TRANSPORT_AUTO;
  o.net_timeout = 10;
  bv_diag d = {0};
  int rc = parse(argc, argv, &o, &d);
  if (rc != 0) return rc == 1 ? 0 : 2;
  int provided, size;
  if (bv_launch_init(&argc, &argv, &provided) != 0) {
    fprintf(stderr, "brickrender: MPI_Init failed\n");
    return 2;
  }
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  if (provided < MPI_THREAD_MULTIPLE && (o.doc.sc.threads != 1 || o.transport == BV_TRANSPORT_RR)) {
    if (size > 1) {
      fail("MPI lacks MPI_THREAD_MULTIPLE: use --ranks-only and --transport rma");
      MPI_Finalize();
      return 2;
    }
  }
  bv_store_options so = BV_STORE_OPTIONS_DEFAULTS;
  so.cache_bytes = (size_t)(o.doc.cache_mb * 1048576.0);
  so.level = o.doc.lod < 0 ? 0 : (uint32_t)o.doc.lod;
  so.all_levels = o.doc.lod < 0;
  so.transport = o.transport;
  so.share_node = !o.no_share_node;
  so.no_prefetch = o.no_prefetch;
  bv_store *s;
  if ((rc = bv_store_open(o.store, MPI_COMM_WORLD, &so, &s, &d)) != 0) {
    fail("%s", d.msg); /* every rank holds the first failing rank's message */
    MPI_Finalize();
    return 2;
  }
  const bv_header *h = bv_file_header(bv_store_file(s));
  bv_scene_doc_resolve(&o.doc, h);
  char(*nodes)[MPI_MAX_PROCESSOR_NAME] = node_names(size);
  if (nodes == NULL) {
    fail("out of memory");
    bv_store_close(s);
    MPI_Finalize();
    return 2;
  }
  if (o.verbose && rank == 0) {
    printf("brickrender: %d rank%s on %d node%s (", size, size > 1 ? "s" : "", bv_store_nodes(s),
           bv_store_nodes(s) > 1 ? "s" : "");
    for (int r = 0; r < size; r++) printf("%s%d %s", r ? ", " : "", r, nodes[r]);
    printf("), transport %s (%s)\n", bv_transport_name(bv_store_transport(s)), bv_store_transport_why(s));
    fflush(stdout);
  }
  watchdog_start(o.net_timeout, nodes, size, s);
  if (o.serve) {
    const char *base = strrchr(o.store, '/');
    bv_view_opts vo = {o.addr, o.port, o.token, o.max_viewers, 0, base ? base + 1 : o.store};
    rc = bv_view_run(s, &o.doc, &vo, &d);
    if (rc != 0) fail("%s", d.msg);
    watchdog_stop();
    free(nodes);
    bv_store_close(s);
    MPI_Finalize();
    return rc == 0 ? 0 : 2;
  }
  float *img = rank == 0 ? malloc((size_t)o.doc.sc.width * o.doc.sc.height * 4 * sizeof(float)) : NULL;
  cJSON *js = rank == 0 ? cJSON_CreateObject() : NULL;
  cJSON *jframes = js ? cJSON_AddArrayToObject(js, "frames") : NULL;
  rank_stats *all = rank == 0 ? malloc(sizeof *all * size) : NULL;
  if (rank == 0 && (img == NULL || js == NULL || jframes == NULL || all == NULL))
    rc = bv_diag_set(&d, BV_ENOMEM, "out of memory for a %ux%u image", o.doc.sc.width, o.doc.sc.height);
  rc = bv_mpi_agree(MPI_COMM_WORLD, rc, &d);
  double total = 0;
  bv_progress_arm(1);
  for (int fi = 0; fi < o.doc.frames && rc == 0; fi++) {
    bv_camera cam;
    bv_scene_doc_camera(&o.doc, h, fi, &cam);
    bv_frame_stats st;
    rc = bv_render_frame(s, &o.doc.sc, &cam, img, NULL, &st, &d);
    if (rc != 0) break;
    total += st.render_s;
    rank_stats mine = {st.render_s, st.busy_s, st.comm_s, st.fetch_wait_s, (double)st.samples,
                       (double)st.tiles, (double)st.bricks_acquired, (double)st.bricks_skipped,
                       (double)st.remote_fetches, (double)st.bytes_fetched, st.idle_s,
                       (double)st.samples_leapt, (double)st.cache_hits};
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
      {
        int top = 0; /* the visible bricks sampled at each level of detail */
        for (int l = 0; l < 16; l++)
          if (st.bricks_at_level[l]) top = l + 1;
        cJSON *jl = cJSON_AddArrayToObject(jf, "bricks_at_level");
        for (int l = 0; l < top; l++) cJSON_AddItemToArray(jl, cJSON_CreateNumber((double)st.bricks_at_level[l]));
      }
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
        cJSON_AddNumberToObject(o1, "cache_hits", q->cache_hits);
        cJSON_AddItemToArray(jr, o1);
        maxb = fmax(maxb, q->busy_s);
        sumb += q->busy_s;
      }
      cJSON_AddNumberToObject(jf, "load_imbalance", sumb > 0 ? maxb / (sumb / size) : 1.0);
      cJSON_AddItemToArray(jframes, jf);
    }
    MPI_Bcast(&rc, 1, MPI_INT, 0, MPI_COMM_WORLD);
  }
  bv_progress_arm(0);
  if (rc == 0 && rank == 0) {
    cJSON_AddStringToObject(js, "transport", bv_transport_name(bv_store_transport(s)));
    cJSON_AddStringToObject(js, "transport_why", bv_store_transport_why(s));
    cJSON_AddNumberToObject(js, "nodes", bv_store_nodes(s));
    cJSON *jn = cJSON_AddArrayToObject(js, "rank_nodes");
    for (int r = 0; r < size; r++) cJSON_AddItemToArray(jn, cJSON_CreateString(nodes[r]));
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
      printf("%s: %ux%u, %d frame(s), %d rank(s) on %d node(s), transport %s, %.3f s per frame\n", o.out,
             o.doc.sc.width, o.doc.sc.height, o.doc.frames, size, bv_store_nodes(s),
             bv_transport_name(bv_store_transport(s)), total / o.doc.frames);
  }
  if (rc != 0) fail("%s", d.msg); /* rank 0 holds the message of every failure it agreed on */
  cJSON_Delete(js);
  free(all);
  free(img);
  watchdog_stop();
  free(nodes);
  bv_store_close(s);
  MPI_Finalize();
  return rc == 0 ? 0 : 2;
}
