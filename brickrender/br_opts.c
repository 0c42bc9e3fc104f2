/* br_opts.c - brickrender's command line (brickrender.h): the scene's
 * flags come from the scene field table, the run's own from the table
 * below; --help is written from both. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <getopt.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_parse.h"
#include "bv_tf.h"
#include "brickrender.h"

int br_rank = 0;

int br_fail(const char *fmt, ...) {
  if (br_rank == 0) {
    va_list ap;
    va_start(ap, fmt);
    fputs("brickrender: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
  }
  return 2;
}

void br_opts_defaults(br_opts *o) {
  memset(o, 0, sizeof *o);
  bv_scene_doc_defaults(&o->doc);
  o->transport = BV_TRANSPORT_AUTO;
  o->net_timeout = 10;
}

/* --serve [ADDR:]PORT: a numeric IPv4 address (default the loopback) and a port. */
static int set_serve(br_opts *o, const char *arg) {
  const char *colon = strrchr(arg, ':'), *ps = colon ? colon + 1 : arg;
  snprintf(o->addr, sizeof o->addr, "127.0.0.1");
  if (colon) {
    char a[64];
    struct in_addr ia;
    if ((size_t)(colon - arg) >= sizeof a)
      return br_fail("--serve '%s': expected [ADDR:]PORT", arg);
    memcpy(a, arg, (size_t)(colon - arg));
    a[colon - arg] = '\0';
    if (inet_pton(AF_INET, a, &ia) != 1)
      return br_fail("--serve '%s': '%s' is not a numeric IPv4 address", arg, a);
    snprintf(o->addr, sizeof o->addr, "%s", a);
  }
  char *end;
  long p = strtol(ps, &end, 10);
  if (end == ps || *end || p < 0 || p > 65535)
    return br_fail("--serve '%s': expected a port in [0, 65535]", arg);
  o->port = (int)p;
  o->serve = 1;
  return 0;
}

static int set_transport(br_opts *o, const char *v) {
  if (!strcmp(v, "rma"))
    o->transport = BV_TRANSPORT_RMA;
  else if (!strcmp(v, "rr"))
    o->transport = BV_TRANSPORT_RR;
  else if (!strcmp(v, "auto"))
    o->transport = BV_TRANSPORT_AUTO;
  else
    return br_fail("--transport '%s': expected auto, rma or rr", v);
  return 0;
}

static int set_net_timeout(br_opts *o, const char *v) {
  char *end;
  errno = 0;
  o->net_timeout = strtod(v, &end);
  if (errno || end == v || *end || !(o->net_timeout >= 0) || o->net_timeout > 86400)
    return br_fail("--net-timeout '%s': expected seconds in [0, 86400]", v);
  return 0;
}

static int set_token(br_opts *o, const char *v) {
  static const char ok[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
  o->token = v;
  if (strlen(v) < 8 || strlen(v) > 64 || strspn(v, ok) != strlen(v))
    return br_fail("--token: expected 8 to 64 letters, digits, '-' or '_'");
  return 0;
}

static int set_max_viewers(br_opts *o, const char *v) {
  char *end;
  long n = strtol(v, &end, 10);
  if (end == v || *end || n < 1 || n > 64)
    return br_fail("--max-viewers '%s': expected [1, 64]", v);
  o->max_viewers = (int)n;
  return 0;
}

static int set_steps(br_opts *o, const char *v) {
  char *end, *e2;
  errno = 0;
  const unsigned long a = strtoul(v, &end, 10);
  const unsigned long b = *end == ':' ? strtoul(end + 1, &e2, 10) : 0;
  if (errno || end == v || *end != ':' || e2 == end + 1 || *e2 || a > b || b >= BV_MAX_STEPS)
    return br_fail("--steps '%s': expected A:B, whole steps with A <= B", v);
  o->steps_on = 1, o->steps_a = (uint32_t)a, o->steps_b = (uint32_t)b;
  return 0;
}

static int set_output(br_opts *o, const char *v) { return o->out = v, 0; }
static int set_stats(br_opts *o, const char *v) { return o->stats = v, 0; }
static int set_float(br_opts *o, const char *v) { return o->npy = v, 0; }
static int set_quiet(br_opts *o, const char *v) { return (void)v, o->quiet = 1, 0; }
static int set_verbose(br_opts *o, const char *v) { return (void)v, o->verbose = 1, 0; }
static int set_no_share(br_opts *o, const char *v) { return (void)v, o->no_share_node = 1, 0; }
static int set_no_prefetch(br_opts *o, const char *v) { return (void)v, o->no_prefetch = 1, 0; }
static int set_no_adopt(br_opts *o, const char *v) { return (void)v, o->no_adopt = 1, 0; }
static int set_no_ahead(br_opts *o, const char *v) { return (void)v, o->no_ahead = 1, 0; }
static int set_nothing(br_opts *o, const char *v) {
  return (void)o, (void)v, 0;
} /* read before the rest */

/* The run's own flags: name, value (NULL: none), how it is set, help. */
static const struct run_flag {
  const char *flag, *arg;
  int (*set)(br_opts *o, const char *v);
  const char *help;
} run_flags[] = {
    {"output", "OUT.png", set_output,
     "the picture (-o; a printf pattern such as out_%03d.png writes every frame)"},
    {"scene", "FILE", set_nothing, "a JSON scene document; flags override its fields"},
    {"stats", "FILE", set_stats, "per-frame, per-rank statistics as JSON"},
    {"steps", "A:B", set_steps,
     "a store of time steps: the frames (--frames, default B - A + 1) go through steps A to B, "
     "evenly, one picture each (a printf pattern in -o numbers them), a frame between two steps "
     "blending them as --time does; with --rotate the camera turns too"},
    {"float", "FILE", set_float, "premultiplied RGBA float32 image (.npy)"},
    {"transport", "T", set_transport,
     "auto (default) | rma | rr: how bricks, tiles and the image travel between ranks; rma: "
     "one-sided windows "
     "(shared memory, RDMA); rr: two-sided messages (rank 0 hands out tiles and collects them, a "
     "helper thread "
     "per rank serves bricks); auto: rma when every rank is on one node, else rr"},
    {"net-timeout", "S", set_net_timeout,
     "ranks on several nodes: a rank that has made no progress for S seconds while rendering says "
     "which rank "
     "and node it waits for (a node or its link lost), and ends the job at 2 S (default 10; 0: "
     "never)"},
    {"verbose", NULL, set_verbose, "first line: ranks, nodes and the transport chosen"},
    {"no-step-reuse", NULL, set_no_adopt,
     "--steps and the viewer's steps: every step's bricks fetched anew (default: a brick the next "
     "step stores once with this one's, unchanged, stays in the cache)"},
    {"no-step-ahead", NULL, set_no_ahead,
     "--steps and the viewer's play: the next step opened only when it comes (default: a frame "
     "ahead, its changed bricks fetched while this frame renders)"},
    {"no-prefetch", NULL, set_no_prefetch,
     "fetch other ranks' bricks only when a ray needs them (default: a tile asks for all its "
     "remote bricks "
     "before it starts)"},
    {"no-share-node", NULL, set_no_share,
     "each rank maps only its own bricks and fetches the rest, even from ranks on its node "
     "(default: ranks on "
     "one node map one another's bricks and share the page cache)"},
    {"serve", "[ADDR:]PORT", set_serve,
     "serve the interactive viewer (a web page and its WebSocket) instead of writing pictures; "
     "ADDR 127.0.0.1 "
     "unless given (port 0: any free one); prints the URL to open; SIGINT/SIGTERM stops it"},
    {"token", "T", set_token, "the viewer's access token (default: a random one, in the URL)"},
    {"max-viewers", "N", set_max_viewers, "viewer connections at once (default 4)"},
    {"quiet", NULL, set_quiet, "no summary line"},
    {"help", NULL, set_nothing, "this text"},
};
#define NRUN (int)(sizeof run_flags / sizeof run_flags[0])

static void help(void) {
  puts(
      "usage: brickrender STORE.bv -o OUT.png [options]\n"
      "Scene (each flag sets the scene field of its name, as a --scene document does):");
  bv_scene_help(stdout);
  puts("Run:");
  for (int i = 0; i < NRUN; i++)
    bv_help_item(stdout, run_flags[i].flag, run_flags[i].arg, run_flags[i].help);
}

/* Scene file fields, applied before the flags. */
static int load_scene(br_opts *o, bv_diag *d) {
  FILE *f = fopen(o->scene, "rb");
  if (f == NULL) return br_fail("%s: cannot open scene: %s", o->scene, strerror(errno));
  char *buf = malloc(1 << 20);
  size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
  int too_big = buf && n == (1 << 20) - 1 && fgetc(f) != EOF;
  fclose(f);
  if (buf == NULL) return br_fail("out of memory");
  if (too_big) {
    free(buf);
    return br_fail("%s: scene file larger than 1 MiB", o->scene);
  }
  buf[n] = '\0';
  int rc = bv_scene_doc_parse(buf, o->scene, o->quality_flag, BV_FROM_FILE, &o->doc, d);
  free(buf);
  if (rc) return br_fail("%s", d->msg);
  if (o->doc.tf_path[0] && bv_tf_load(o->doc.tf_path, &o->doc.sc.tf, d))
    return br_fail("%s", d->msg);
  return 0;
}

/* --help, then --quality, then the scene file, so that flags override both:
 * 0 go on, 1 done, 2 failed. */
static int first_pass(int argc, char **argv, br_opts *o, bv_diag *d) {
  for (int i = 1; i < argc; i++)
    if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
      help();
      return 1;
    }
  for (int i = 1; i < argc; i++) {
    const char *arg = argv[i], *val = i + 1 < argc ? argv[i + 1] : NULL;
    if (!strncmp(arg, "--scene=", 8))
      o->scene = arg + 8;
    else if (!strcmp(arg, "--scene") && val)
      o->scene = val;
    if (!strncmp(arg, "--quality=", 10))
      val = arg + 10;
    else if (strcmp(arg, "--quality") != 0)
      continue;
    if (val == NULL) break; /* getopt reports the missing value */
    if (bv_scene_doc_set(&o->doc, "quality", val, "--quality", d)) return br_fail("%s", d->msg);
    o->quality_flag = 1;
  }
  return o->scene && load_scene(o, d) ? 2 : 0;
}

enum { OPT_SCENE = 1000, OPT_RUN = 2000 };

/* getopt's table: the scene's flags, then the run's. */
static struct option *long_options(void) {
  const int ns = bv_scene_flag_count();
  struct option *lo = calloc((size_t)(ns + NRUN + 1), sizeof *lo);
  int n = 0, takes;
  for (int i = 0; lo && i < ns; i++) {
    const char *name = bv_scene_flag_name(i, &takes);
    if (name)
      lo[n++] = (struct option){name, takes ? required_argument : no_argument, 0, OPT_SCENE + i};
  }
  for (int i = 0; lo && i < NRUN; i++)
    lo[n++] = (struct option){run_flags[i].flag, run_flags[i].arg ? required_argument : no_argument,
                              0, OPT_RUN + i};
  return lo;
}

static int one_option(int c, int argc, char **argv, br_opts *o, bv_diag *d) {
  int takes;
  if (c >= OPT_SCENE && c < OPT_RUN &&
      !strcmp(bv_scene_flag_name(c - OPT_SCENE, &takes), "quality"))
    return 0; /* applied first */
  if (c >= OPT_SCENE && c < OPT_RUN)
    return bv_scene_flag_apply(&o->doc, c - OPT_SCENE, optarg, d) ? br_fail("%s", d->msg) : 0;
  if (c >= OPT_RUN && c < OPT_RUN + NRUN) return run_flags[c - OPT_RUN].set(o, optarg);
  if (c == 'o') return set_output(o, optarg);
  (void)argc;
  if (c == ':') return br_fail("option '%s' needs a value", argv[optind - 1]);
  return br_fail("unknown option '%s' (see --help)", argv[optind - 1]);
}

int br_opts_parse(int argc, char **argv, br_opts *o, bv_diag *d) {
  int rc = first_pass(argc, argv, o, d);
  struct option *lo = rc == 0 ? long_options() : NULL;
  if (rc) return rc;
  if (lo == NULL) return br_fail("out of memory");
  opterr = 0;
  int c;
  while (rc == 0 && (c = getopt_long(argc, argv, ":o:h", lo, NULL)) != -1)
    rc = one_option(c, argc, argv, o, d);
  free(lo);
  if (rc) return 2;
  if (optind != argc - 1) return br_fail("expected one STORE.bv (see --help)");
  o->store = argv[optind];
  if (o->out == NULL && !o->serve) return br_fail("-o OUT.png is required (or --serve PORT)");
  if (o->token && !o->serve) return br_fail("--token needs --serve");
  if (o->serve && o->doc.sc.slice.on)
    return br_fail("--serve shows 3-D views; --slice and --slice-plane render pictures");
  if (o->steps_on) {
    if (o->serve) return br_fail("--steps renders pictures (the viewer has a time slider)");
    if (o->doc.sc.time != 0) return br_fail("--steps A:B names the steps; drop --time");
    if (o->doc.frames == 1) o->doc.frames = (int)(o->steps_b - o->steps_a + 1);
    o->doc.sc.time = o->steps_a;
  }
  return 0;
}
