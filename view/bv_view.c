/* bv_view.c - the viewer's frame loop across ranks (see bv_view.h). */
#define _GNU_SOURCE
#include "bv_view.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <mpi.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <time.h>
#include <time.h>
#include <turbojpeg.h>

#include "bv_image.h"
#include "bv_par.h"
#include "bv_render.h"
#include "bv_view_server.h"

enum { OP_RENDER = 1, OP_STOP = 2, TAG_STOP = 4711 };
#define MIN_SCALE 0.125 /* the interactive image's smallest edge, of the scene's */

typedef struct cmd {
  int32_t op, interactive;
  uint64_t gen;
  double scale;
} cmd;

static volatile sig_atomic_t stop_asked = 0;
static bv_view_server *_Atomic running; /* rank 0's, while bv_view_run serves */

void bv_view_tell_clients(const char *why) {
  bv_view_server *srv = atomic_load(&running);
  if (srv == NULL) return;
  bv_view_server_fatal(srv, why);
  nanosleep(&(struct timespec){0, 500000000}, NULL); /* time to send it */
}
static void on_signal(int sig) {
  (void)sig;
  stop_asked = 1;
}

/* What the frame's tiles ask before each tile: has a newer scene come? */
typedef struct cancel_ctx {
  bv_view_server *srv; /* rank 0 */
  MPI_Win win;         /* the others read rank 0's generation from it */
  uint64_t gen;
  int interactive,
      smallest; /* smallest: an interactive frame at the smallest scale, never abandoned */
  double t0, budget;
} cancel_ctx;

static int cancelled(void *p) {
  cancel_ctx *c = p;
  if (c->interactive && (c->smallest || bv_now() - c->t0 < 2 * c->budget))
    return 0; /* an interactive frame within budget ends, and one at the smallest scale: something
                 shows */
  uint64_t g;
  if (c->srv) {
    g = bv_view_server_gen(c->srv);
  } else {
    MPI_Get(&g, 1, MPI_UINT64_T, 0, 0, 1, MPI_UINT64_T, c->win);
    MPI_Win_flush(0, c->win);
  }
  return g != c->gen;
}

static char *hello_json(const bv_header *h, const bv_view_opts *o, const bv_scene_doc *doc,
                        int size) {
  cJSON *j = cJSON_CreateObject();
  cJSON_AddStringToObject(j, "name", o->name ? o->name : "");
  const double dims[3] = {(double)h->dims[0], (double)h->dims[1], (double)h->dims[2]};
  cJSON_AddItemToObject(j, "dims", cJSON_CreateDoubleArray(dims, 3));
  cJSON_AddStringToObject(j, "type", bv_type_name(h->type));
  cJSON_AddItemToObject(j, "spacing", cJSON_CreateDoubleArray(h->spacing, 3));
  cJSON_AddNumberToObject(j, "vmin", h->vmin);
  cJSON_AddNumberToObject(j, "vmax", h->vmax);
  double hist[BV_HIST_BINS];
  for (size_t i = 0; i < BV_HIST_BINS; i++) hist[i] = (double)h->hist[i];
  cJSON_AddItemToObject(j, "histogram", cJSON_CreateDoubleArray(hist, BV_HIST_BINS));
  cJSON_AddNumberToObject(j, "ranks", size);
  cJSON_AddNumberToObject(j, "max_pixels", 4096.0 * 4096.0);
  bv_camera cam; /* the distance that frames the volume, for zooming */
  bv_camera_orbit(h, 0, 0, 0, doc->fov, doc->ortho, &cam);
  double dd = 0;
  for (int a = 0; a < 3; a++) dd += (cam.eye[a] - cam.target[a]) * (cam.eye[a] - cam.target[a]);
  cJSON_AddNumberToObject(j, "auto_distance", sqrt(dd));
  char *t = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  return t;
}

/* Per-rank figures of one frame, gathered on rank 0. */
typedef struct rank_fig {
  double render_s, samples, tiles, acquired, fetches, bytes, cancelled;
} rank_fig;

static int encode(const float *img, uint32_t w, uint32_t h, int jpeg, tjhandle tj, uint8_t **out,
                  size_t *n, bv_diag *d) {
  uint8_t *rgb = malloc((size_t)w * h * 3);
  if (rgb == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  bv_rgb8_from_premul(img, (size_t)w * h, rgb);
  int rc = 0;
  if (jpeg) {
    unsigned char *jb = NULL;
    unsigned long js = 0;
    if (tjCompress2(tj, rgb, (int)w, 0, (int)h, TJPF_RGB, &jb, &js, TJSAMP_420, 80,
                    TJFLAG_FASTDCT) != 0) {
      rc = bv_diag_set(d, BV_EIO, "JPEG encoding failed: %s", tjGetErrorStr2(tj));
    } else {
      *out = malloc(js);
      if (*out)
        memcpy(*out, jb, js);
      else
        rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
      *n = js;
    }
    tjFree(jb);
  } else {
    rc = bv_png_encode(w, h, 3, rgb, 1, out, n, d);
  }
  free(rgb);
  return rc;
}

static char *frame_meta(uint64_t no, const cmd *c, uint32_t w, uint32_t h, uint32_t level,
                        double encode_s, const rank_fig *f, int size, const bv_store *s,
                        const bv_scene_doc *doc) {
  cJSON *j = cJSON_CreateObject(), *st = cJSON_CreateObject(), *rk = cJSON_CreateArray();
  cJSON_AddNumberToObject(j, "frame", (double)no);
  cJSON_AddStringToObject(j, "quality", c->interactive ? "interactive" : "refined");
  cJSON_AddStringToObject(j, "format", c->interactive ? "jpeg" : "png");
  cJSON_AddNumberToObject(j, "gen", (double)c->gen);
  cJSON_AddNumberToObject(j, "width", w);
  cJSON_AddNumberToObject(j, "height", h);
  cJSON_AddNumberToObject(j, "level", level);
  double rmax = 0, samples = 0, fetched = 0, bytes = 0;
  for (int r = 0; r < size; r++) {
    cJSON *o = cJSON_CreateObject();
    cJSON_AddNumberToObject(o, "rank", r);
    cJSON_AddNumberToObject(o, "render_s", f[r].render_s);
    cJSON_AddNumberToObject(o, "samples", f[r].samples);
    cJSON_AddNumberToObject(o, "tiles", f[r].tiles);
    cJSON_AddNumberToObject(o, "bricks_acquired", f[r].acquired);
    cJSON_AddNumberToObject(o, "bricks_fetched", f[r].fetches);
    cJSON_AddNumberToObject(o, "bytes_fetched", f[r].bytes);
    cJSON_AddItemToArray(rk, o);
    rmax = fmax(rmax, f[r].render_s);
    samples += f[r].samples;
    fetched += f[r].fetches;
    bytes += f[r].bytes;
  }
  cJSON_AddNumberToObject(st, "render_s", rmax);
  cJSON_AddNumberToObject(st, "encode_s", encode_s);
  cJSON_AddNumberToObject(st, "ranks", size);
  cJSON_AddNumberToObject(st, "nodes", bv_store_nodes(s));
  cJSON_AddStringToObject(st, "transport", bv_transport_name(bv_store_transport(s)));
  cJSON_AddNumberToObject(st, "samples", samples);
  cJSON_AddNumberToObject(st, "bricks_fetched", fetched);
  cJSON_AddNumberToObject(st, "bytes_fetched", bytes);
  cJSON_AddItemToObject(st, "per_rank", rk);
  cJSON_AddItemToObject(j, "stats", st);
  if (!c->interactive) {
    char *sj = bv_scene_doc_json(doc); /* as it is, every number exact */
    if (sj) cJSON_AddItemToObject(j, "scene", cJSON_CreateRaw(sj));
    free(sj);
  }
  char *t = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  return t;
}

/* Rank 0: the next command (blocking until there is something to do). */
static cmd next_cmd(bv_view_server *srv, bv_scene_doc *doc, uint64_t shown, uint64_t refined,
                    double scale) {
  for (;;) {
    int flag = 0;
    MPI_Iprobe(MPI_ANY_SOURCE, TAG_STOP, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE);
    if (stop_asked || flag) return (cmd){OP_STOP, 0, 0, 1};
    const uint64_t g = bv_view_server_scene(srv, doc);
    if (g != shown) return (cmd){OP_RENDER, shown != UINT64_MAX, g, scale};
    if (g != refined) return (cmd){OP_RENDER, 0, g, 1};
    bv_view_server_wait(srv, g, 50);
  }
}

/* The other ranks: rank 0's command, polled so an idle job does not spin,
 * telling rank 0 once when a signal reached this rank. */
static void wait_cmd(cmd *c) {
  MPI_Request rq;
  MPI_Ibcast(c, sizeof *c, MPI_BYTE, 0, MPI_COMM_WORLD, &rq);
  int done = 0, told = 0, one = 1;
  while (MPI_Test(&rq, &done, MPI_STATUS_IGNORE) == MPI_SUCCESS && !done) {
    if (stop_asked && !told) {
      MPI_Send(&one, 1, MPI_INT, 0, TAG_STOP, MPI_COMM_WORLD);
      told = 1;
    }
    const struct timespec ts = {0, 1000000};
    nanosleep(&ts, NULL);
  }
}

static int make_token(const bv_view_opts *o, char *tok, size_t cap) {
  if (o->token) {
    snprintf(tok, cap, "%s", o->token);
    return 0;
  }
  unsigned char r[16];
  if (getrandom(r, sizeof r, 0) != (ssize_t)sizeof r) return -1;
  for (size_t i = 0; i < sizeof r; i++) snprintf(tok + 2 * i, cap - 2 * i, "%02x", r[i]);
  return 0;
}

int bv_view_run(bv_store *s, const bv_scene_doc *doc0, const bv_view_opts *o, bv_diag *d) {
  const int rank = bv_store_rank(s), size = bv_store_size(s);
  const bv_header *h = bv_file_header(bv_store_file(s));
  const double budget = o->budget_s > 0 ? o->budget_s : 0.05;
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGUSR1, &sa, NULL); /* what mpirun forwards to every rank */
  bv_view_server *srv = NULL;
  char tok[80] = "";
  int rc = 0;
  tjhandle tj = NULL;
  if (rank == 0) {
    char *hello = hello_json(h, o, doc0, size);
    bv_view_server_opts so = {o->addr, o->port, tok, o->max_clients, hello};
    if (make_token(o, tok, sizeof tok) != 0)
      rc = bv_diag_set(d, BV_EIO, "cannot make a token (getrandom)");
    else if (hello == NULL)
      rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
    else
      rc = bv_view_server_start(&so, doc0, &srv, d);
    free(hello);
    if (rc == 0 && (tj = tjInitCompress()) == NULL)
      rc = bv_diag_set(d, BV_ENOMEM, "libturbojpeg could not start");
  }
  rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d);
  uint64_t *genp = NULL;
  MPI_Win win = MPI_WIN_NULL;
  bv_scene_doc *doc = NULL;
  rank_fig *figs = NULL;
  /* The others read rank 0's scene generation from a window; with the
   * request/reply transport rank 0's tile queue answers for them instead
   * (bv_frame.h: the cancel callback runs on rank 0 only). */
  const int gen_window = size > 1 && bv_store_transport(s) == BV_TRANSPORT_RMA;
  if (rc == 0) {
    if (gen_window) {
      MPI_Win_allocate(rank == 0 ? 8 : 0, 8, MPI_INFO_NULL, MPI_COMM_WORLD, &genp, &win);
      MPI_Win_lock_all(0, win);
    }
    doc = malloc(sizeof *doc);
    figs = rank == 0 ? malloc(sizeof *figs * (size_t)size) : NULL;
    if (doc == NULL || (rank == 0 && figs == NULL)) rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
    rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d);
    if (rc == 0 && rank == 0) {
      if (gen_window) {
        *genp = 0;
        bv_view_server_set_gen_mirror(srv, genp);
      }
      atomic_store(&running, srv);
      printf("brickrender: viewer at http://%s:%d/?token=%s (%d rank%s; Ctrl-C stops)\n", o->addr,
             bv_view_server_port(srv), tok, size, size > 1 ? "s" : "");
      fflush(stdout);
    }
  }
  float *img = NULL;
  size_t img_cap = 0; /* pixels */
  /* A file with levels of detail: with levels chosen per brick (the store
   * serves them all), interactive frames choose them too, at twice the
   * projected voxel size; else from level 1, an eighth of the bricks
   * (collective; without it, level 0 throughout). */
  bv_store *coarse = NULL;
  const int auto_lod = bv_store_at_level(s, 1) != NULL && bv_store_level(s) == 0;
  if (rc == 0 && !auto_lod && bv_store_level(s) == 0 && bv_file_levels(bv_store_file(s)) > 1) {
    bv_store_options co = BV_STORE_OPTIONS_DEFAULTS;
    co.level = 1;
    co.cache_bytes = (size_t)64 << 20;
    co.share_node = bv_store_shares_node(s);
    co.transport = bv_store_transport(s);
    bv_diag e;
    if (bv_store_open(bv_file_path(bv_store_file(s)), MPI_COMM_WORLD, &co, &coarse, &e) != 0)
      coarse = NULL;
  }
  uint64_t shown = UINT64_MAX, refined = UINT64_MAX, frame_no = 0;
  double scale = 0.5;
  while (rc == 0) {
    cmd c;
    if (rank == 0) {
      c = next_cmd(srv, doc, shown, refined, scale);
      MPI_Request rq;
      MPI_Ibcast(&c, sizeof c, MPI_BYTE, 0, MPI_COMM_WORLD, &rq);
      MPI_Wait(&rq, MPI_STATUS_IGNORE);
    } else {
      wait_cmd(&c);
    }
    if (c.op == OP_STOP) break;
    bv_progress_arm(1); /* a frame: every rank must move on (brickrender's watchdog) */
    MPI_Bcast(doc, sizeof *doc, MPI_BYTE, 0, MPI_COMM_WORLD);
    bv_scene sc = doc->sc;
    sc.field = NULL, sc.field_ctx = NULL;
    if (c.interactive) {
      bv_scene_quality(&sc, "fast");
      if (auto_lod) sc.lod_pixels = 2 * fmax(sc.lod_pixels, 1);
      sc.width = (uint32_t)fmax(16, lrint(sc.width * c.scale));
      sc.height = (uint32_t)fmax(16, lrint(sc.height * c.scale));
    }
    const size_t px = (size_t)sc.width * sc.height;
    if (px > img_cap) { /* every rank knows rank 0 grows its image now, and agrees on the outcome */
      float *q = rank == 0 ? realloc(img, sizeof(float) * 4 * px) : NULL;
      if (rank == 0 && q == NULL)
        rc = bv_diag_set(d, BV_ENOMEM, "out of memory for a %ux%u image", sc.width, sc.height);
      if (q) img = q;
      if ((rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d)) != 0) break;
      img_cap = px;
    }
    bv_camera cam;
    bv_scene_doc_camera(doc, h, 0, &cam);
    cancel_ctx cc = {srv, win, c.gen, c.interactive, c.scale <= MIN_SCALE, bv_now(), budget};
    bv_frame_stats st;
    memset(&st, 0, sizeof st);
    bv_store *rs = c.interactive && coarse ? coarse : s;
    rc = bv_render_frame_cancellable(rs, &sc, &cam, img, NULL, &st, cancelled, &cc, d);
    if (rc != 0) break; /* agreed inside the frame */
    rank_fig mine = {st.render_s,
                     (double)st.samples,
                     (double)st.tiles,
                     (double)st.bricks_acquired,
                     (double)st.remote_fetches,
                     (double)st.bytes_fetched,
                     (double)st.tiles_cancelled};
    MPI_Gather(&mine, sizeof mine / sizeof(double), MPI_DOUBLE, figs, sizeof mine / sizeof(double),
               MPI_DOUBLE, 0, MPI_COMM_WORLD);
    bv_progress_arm(0);
    if (rank != 0) continue;
    int dropped = 0;
    for (int r = 0; r < size; r++) dropped |= figs[r].cancelled > 0;
    if (dropped) { /* stale: the next command has its successor */
      if (c.interactive) scale = fmax(MIN_SCALE, scale * 0.7); /* it overran: smaller next time */
      continue;
    }
    const double t1 = bv_now();
    uint8_t *enc = NULL;
    size_t n = 0;
    bv_diag e = {0};
    if (encode(img, sc.width, sc.height, c.interactive, tj, &enc, &n, &e) != 0) {
      fprintf(stderr, "brickrender: viewer: %s\n", e.msg); /* this frame only */
      continue;
    }
    const double enc_s = bv_now() - t1;
    uint32_t level = bv_store_level(rs); /* the finest level sampled */
    while (level < 15 && st.bricks_at_level[level] == 0 && st.bricks_visible > 0) level++;
    char *meta = frame_meta(++frame_no, &c, sc.width, sc.height, level, enc_s, figs, size, rs, doc);
    if (meta) bv_view_server_post(srv, enc, n, meta);
    free(meta);
    free(enc);
    shown = c.gen;
    if (!c.interactive)
      refined = c.gen;
    else { /* the next interactive frame's size, from this one's time */
      const double t = bv_now() - cc.t0, f = sqrt(budget / fmax(t, 1e-4));
      scale = fmin(1, fmax(MIN_SCALE, scale * fmin(1.4, fmax(0.7, f))));
    }
  }
  if (win != MPI_WIN_NULL) {
    MPI_Win_unlock_all(win);
    MPI_Win_free(&win);
  }
  atomic_store(&running, NULL);
  if (srv) bv_view_server_set_gen_mirror(srv, NULL);
  bv_store_close(coarse); /* collective: every rank left the loop together */
  bv_view_server_stop(srv);
  if (tj) tjDestroy(tj);
  free(doc);
  free(img);
  free(figs);
  return rc;
}
