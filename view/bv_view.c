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
#include <turbojpeg.h>

#include "bv_image.h"
#include "bv_par.h"
#include "bv_series.h"
#include "bv_render.h"
#include "bv_view_run.h"

enum { OP_RENDER = 1, OP_STOP = 2, TAG_STOP = 4711 };
#define MIN_SCALE      0.125 /* the interactive image's smallest edge, of the scene's */
#define REFINE_WAIT_MS 25    /* after an interactive frame, the pause that makes a refined one */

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
                        int size, uint32_t steps) {
  cJSON *j = cJSON_CreateObject();
  cJSON_AddNumberToObject(j, "steps", steps);
  cJSON_AddStringToObject(j, "name", o->name ? o->name : "");
  const double dims[3] = {(double)h->dims[0], (double)h->dims[1], (double)h->dims[2]};
  cJSON_AddItemToObject(j, "dims", cJSON_CreateDoubleArray(dims, 3));
  cJSON_AddStringToObject(j, "type", bv_type_name(h->type));
  cJSON_AddItemToObject(j, "spacing", cJSON_CreateDoubleArray(h->spacing, 3));
  /* The world the camera turns in: its axes' names and the voxel axes' codes. */
  char codes[4] = "";
  if (h->flags & BV_HDR_DIRECTION) bv_axis_codes(h->direction, (bv_space)h->space, codes);
  cJSON_AddStringToObject(j, "space",
                          h->flags & BV_HDR_DIRECTION ? bv_space_name((bv_space)h->space) : "");
  cJSON_AddStringToObject(j, "axes", codes);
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

int bv__view_encode(const float *img, uint32_t w, uint32_t h, int jpeg, tjhandle tj, uint8_t **out,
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
  cJSON_AddStringToObject(j, "view", "3d");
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
  cJSON_AddNumberToObject(j, "time", doc->sc.time);
  if (!c->interactive) {
    char *sj = bv_scene_doc_json(doc); /* as it is, every number exact */
    if (sj) cJSON_AddItemToObject(j, "scene", cJSON_CreateRaw(sj));
    free(sj);
  }
  char *t = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  return t;
}

/* Rank 0: the next command (blocking until there is something to do;
 * probes answered meanwhile). */
static cmd next_cmd(view_run *v) {
  for (;;) {
    int flag = 0;
    MPI_Iprobe(MPI_ANY_SOURCE, TAG_STOP, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE);
    if (stop_asked || flag) return (cmd){OP_STOP, 0, 0, 0, 0, 1};
    double p[3];
    if (bv_view_server_take_probe(v->srv, p)) bv__view_probe(v, p);
    uint64_t g3;
    const uint64_t g = bv_view_server_scene(v->srv, v->doc, &g3);
    const int quad = v->doc->layout == BV_LAYOUT_QUAD;
    if (g != v->shown) {
      const int inter = v->shown != UINT64_MAX;
      return (cmd){OP_RENDER, inter, !quad || g3 != (inter ? v->shown3 : v->refined3),
                   g,         g3,    v->scale};
    }
    if (g != v->refined) {
      /* Still moving? A refined frame waits a moment for the next input
       * first (work a newer scene would only abandon). */
      if (v->shown != v->refined && bv_view_server_wait(v->srv, g, REFINE_WAIT_MS) != g) continue;
      return (cmd){OP_RENDER, 0, !quad || g3 != v->refined3, g, g3, 1};
    }
    bv_view_server_wait(v->srv, g, 50);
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

static void catch_signals(void) {
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);
  sigaction(SIGUSR1, &sa, NULL); /* what mpirun forwards to every rank */
}

/* Rank 0: the token, the server and the JPEG encoder. */
static int start_server(view_run *v, const bv_scene_doc *doc0, bv_diag *d) {
  const bv_view_opts *o = v->o;
  char *hello = hello_json(v->h, o, doc0, v->size, v->steps);
  bv_view_server_opts so = {o->addr,
                            o->port,
                            v->tok,
                            o->max_clients,
                            hello,
                            v->steps,
                            {(double)v->h->dims[0], (double)v->h->dims[1], (double)v->h->dims[2]}};
  int rc;
  if (make_token(o, v->tok, sizeof v->tok) != 0)
    rc = bv_diag_set(d, BV_EIO, "cannot make a token (getrandom)");
  else if (hello == NULL)
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
  else
    rc = bv_view_server_start(&so, doc0, &v->srv, d);
  free(hello);
  if (rc == 0 && (v->tj = tjInitCompress()) == NULL)
    rc = bv_diag_set(d, BV_ENOMEM, "libturbojpeg could not start");
  return rc;
}

/* Everything a session needs, agreed on every rank. The others read rank
 * 0's scene generation from a window; with the request/reply transport rank
 * 0's tile queue answers for them instead (bv_render.h: the cancel callback
 * runs on rank 0 only). */
static int start(view_run *v, const bv_scene_doc *doc0, bv_diag *d) {
  int rc = v->rank == 0 ? start_server(v, doc0, d) : 0;
  if ((rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d)) != 0) return rc;
  const int gen_window = v->size > 1 && bv_store_transport(v->s) == BV_TRANSPORT_RMA;
  if (gen_window) {
    MPI_Win_allocate(v->rank == 0 ? 8 : 0, 8, MPI_INFO_NULL, MPI_COMM_WORLD, &v->genp, &v->win);
    MPI_Win_lock_all(0, v->win);
  }
  v->doc = malloc(sizeof *v->doc);
  v->figs = v->rank == 0 ? malloc(sizeof *v->figs * (size_t)v->size) : NULL;
  if (v->doc == NULL || (v->rank == 0 && v->figs == NULL))
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory");
  if ((rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d)) != 0 || v->rank != 0) return rc;
  if (gen_window) {
    *v->genp = 0;
    bv_view_server_set_gen_mirror(v->srv, v->genp);
  }
  atomic_store(&running, v->srv);
  printf("brickrender: viewer at http://%s:%d/?token=%s (%d rank%s; Ctrl-C stops)\n", v->o->addr,
         bv_view_server_port(v->srv), v->tok, v->size, v->size > 1 ? "s" : "");
  fflush(stdout);
  return 0;
}

/* A file with levels of detail: with levels chosen per brick (the store
 * serves them all), interactive frames choose them too, at twice the
 * projected voxel size; else from level 1, an eighth of the bricks
 * (collective; without it, level 0 throughout). */
static void open_coarse(view_run *v) {
  bv_store *s = v->cur;
  v->auto_lod = bv_store_at_level(s, 1) != NULL && bv_store_level(s) == 0;
  if (v->auto_lod || bv_store_level(s) != 0 || bv_file_levels(bv_store_file(s)) <= 1) return;
  bv_store_options co = BV_STORE_OPTIONS_DEFAULTS;
  co.level = 1;
  co.cache_bytes = (size_t)64 << 20;
  co.share_node = bv_store_shares_node(s);
  co.transport = bv_store_transport(s);
  co.step = bv_store_step(s);
  bv_diag e;
  if (bv_store_open(bv_file_path(bv_store_top(s)), MPI_COMM_WORLD, &co, &v->coarse, &e) != 0)
    v->coarse = NULL;
}

/* The scene of command c: interactive frames fast and scaled. */
static bv_scene frame_scene(const view_run *v, const cmd *c) {
  bv_scene sc = v->doc->sc;
  sc.field = NULL, sc.field_ctx = NULL;
  if (c->interactive) {
    bv_scene_quality(&sc, "fast");
    if (v->auto_lod) sc.lod_pixels = 2 * fmax(sc.lod_pixels, 1);
    sc.width = (uint32_t)fmax(16, lrint(sc.width * c->scale));
    sc.height = (uint32_t)fmax(16, lrint(sc.height * c->scale));
  }
  return sc;
}

/* Every rank knows rank 0 grows its image now, and agrees on the outcome. */
static int grow_image(view_run *v, const bv_scene *sc, bv_diag *d) {
  const size_t px = (size_t)sc->width * sc->height;
  if (px <= v->img_cap) return 0;
  float *q = v->rank == 0 ? realloc(v->img, sizeof(float) * 4 * px) : NULL;
  int rc = 0;
  if (v->rank == 0 && q == NULL)
    rc = bv_diag_set(d, BV_ENOMEM, "out of memory for a %ux%u image", sc->width, sc->height);
  if (q) v->img = q;
  if ((rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d)) == 0) v->img_cap = px;
  return rc;
}

/* Rank 0: a 3-D frame no rank dropped, encoded and posted; the next
 * interactive frame's size from this one's time. Returns 1 when dropped. */
static int post(view_run *v, const cmd *c, const bv_scene *sc, const bv_frame_stats *st,
                bv_store *rs, double t0) {
  int dropped = 0;
  for (int r = 0; r < v->size; r++) dropped |= v->figs[r].cancelled > 0;
  if (dropped) { /* stale: the next command has its successor */
    if (c->interactive) v->scale = fmax(MIN_SCALE, v->scale * 0.7); /* it overran: smaller next */
    return 1;
  }
  const double t1 = bv_now();
  uint8_t *enc = NULL;
  size_t n = 0;
  bv_diag e = {0};
  if (bv__view_encode(v->img, sc->width, sc->height, c->interactive, v->tj, &enc, &n, &e) != 0) {
    fprintf(stderr, "brickrender: viewer: %s\n", e.msg); /* this frame only */
    return 0;
  }
  const double enc_s = bv_now() - t1;
  uint32_t level = bv_store_level(rs); /* the finest level sampled */
  while (level < 15 && st->bricks_at_level[level] == 0 && st->bricks_visible > 0) level++;
  char *meta = frame_meta(++v->frame_no, c, sc->width, sc->height, level, enc_s, v->figs, v->size,
                          rs, v->doc);
  if (meta) bv_view_server_post(v->srv, 0, enc, n, meta);
  free(meta);
  free(enc);
  if (c->interactive) {
    const double t = bv_now() - t0, f = sqrt(v->budget / fmax(t, 1e-4));
    v->scale = fmin(1, fmax(MIN_SCALE, v->scale * fmin(1.4, fmax(0.7, f))));
  }
  return 0;
}

/* The time the scene asks for, on every rank (collective): its step's
 * store (brickrender's for its own step, else one opened with the same
 * options), for a time between two steps their blend, and the step's
 * coarse level. */
static int use_time(view_run *v, bv_diag *d) {
  const uint32_t was = bv_store_step(v->cur);
  int rc = bv_series_seek(v->ser, v->doc->sc.time, &v->rs, d);
  if (rc != 0) return rc; /* agreed: every rank */
  v->cur = bv_series_store(v->ser);
  const uint32_t now = bv_store_step(v->cur);
  if (now == was) return 0;
  v->forward = now == was + 1;
  bv_store *old_coarse = v->coarse;
  v->coarse = NULL;
  open_coarse(v);
  bv_store_adopt(v->coarse, old_coarse);
  bv_store_close(old_coarse);
  return 0;
}

/* The 3-D frame of command c on every rank, posted by rank 0 (*dropped:
 * a newer scene cancelled it). */
static int frame_3d(view_run *v, const cmd *c, const bv_scene *sc, int *dropped, bv_diag *d) {
  bv_camera cam;
  bv_scene_doc_camera(v->doc, v->h, 0, &cam);
  cancel_ctx cc = {v->srv,   v->win,   c->gen, c->interactive, c->scale <= MIN_SCALE,
                   bv_now(), v->budget};
  bv_frame_stats st;
  memset(&st, 0, sizeof st);
  bv_store *rs = c->interactive && v->coarse && v->rs == v->cur ? v->coarse : v->rs;
  int rc = bv_render_frame_cancellable(rs, sc, &cam, v->img, NULL, &st, cancelled, &cc, d);
  if (rc != 0) return rc; /* agreed inside the frame */
  rank_fig mine = {st.render_s,
                   (double)st.samples,
                   (double)st.tiles,
                   (double)st.bricks_acquired,
                   (double)st.remote_fetches,
                   (double)st.bytes_fetched,
                   (double)st.tiles_cancelled};
  MPI_Gather(&mine, sizeof mine / sizeof(double), MPI_DOUBLE, v->figs, sizeof mine / sizeof(double),
             MPI_DOUBLE, 0, MPI_COMM_WORLD);
  if (v->rank == 0) *dropped = post(v, c, sc, &st, rs, cc.t0);
  return 0;
}

/* The frame of command c on every rank, posted by rank 0: the 3-D view
 * (with the quad layout, only when something it shows changed since it
 * was last posted at this quality) and the slices. */
static int one_frame(view_run *v, const cmd *c, bv_diag *d) {
  bv_progress_arm(1); /* a frame: every rank must move on (brickrender's watchdog) */
  MPI_Bcast(v->doc, sizeof *v->doc, MPI_BYTE, 0, MPI_COMM_WORLD);
  int rc = use_time(v, d);
  if (rc != 0) return rc;
  bv_scene sc = frame_scene(v, c);
  rc = grow_image(v, &sc, d);
  if (rc != 0) return rc;
  const int quad = v->doc->layout == BV_LAYOUT_QUAD, want3 = c->want3;
  int dropped = 0;
  if (want3 && (rc = frame_3d(v, c, &sc, &dropped, d)) != 0) return rc;
  if (quad && (rc = bv__view_slices(v, c, &sc, d)) != 0) return rc;
  bv_progress_arm(0);
  if (v->rank == 0 && !dropped) {
    v->shown = c->gen;
    if (!c->interactive) v->refined = c->gen;
    if (want3) v->shown3 = c->gen3;
    if (want3 && !c->interactive) v->refined3 = c->gen3;
  }
  bv_series_done(v->ser);
  /* Playing: the next step's changed bricks fetched while the page asks for it. */
  if (!v->forward || v->rs != v->cur || v->o->no_ahead) return 0;
  bv_progress_arm(1);
  rc = bv_series_ahead(v->ser, bv_store_step(v->cur) + 1, d);
  bv_progress_arm(0);
  return rc;
}

static void finish(view_run *v) {
  if (v->win != MPI_WIN_NULL) {
    MPI_Win_unlock_all(v->win);
    MPI_Win_free(&v->win);
  }
  atomic_store(&running, NULL);
  if (v->srv) bv_view_server_set_gen_mirror(v->srv, NULL);
  bv_store_close(v->coarse); /* collective: every rank left the loop together */
  bv_series_close(v->ser);
  bv_view_server_stop(v->srv);
  if (v->tj) tjDestroy(v->tj);
  free(v->doc);
  free(v->slice_doc);
  free(v->img);
  free(v->figs);
}

int bv_view_run(bv_store *s, const bv_scene_doc *doc0, const bv_view_opts *o, bv_diag *d) {
  view_run v;
  memset(&v, 0, sizeof v);
  v.s = v.cur = v.rs = s;
  v.o = o;
  v.steps = bv_file_steps(bv_store_top(s));
  bv_file_series_header(bv_store_top(s), bv_store_step(s), &v.series);
  v.h = &v.series;
  v.rank = bv_store_rank(s), v.size = bv_store_size(s);
  v.budget = o->budget_s > 0 ? o->budget_s : 0.05;
  v.win = MPI_WIN_NULL;
  v.shown = v.refined = v.shown3 = v.refined3 = UINT64_MAX;
  v.scale = 0.5;
  catch_signals();
  int rc = start(&v, doc0, d);
  if (rc == 0) rc = bv_series_open(s, !o->no_keep, &v.ser, d);
  if (rc == 0) open_coarse(&v);
  while (rc == 0) {
    cmd c;
    if (v.rank == 0) {
      c = next_cmd(&v);
      MPI_Request rq;
      MPI_Ibcast(&c, sizeof c, MPI_BYTE, 0, MPI_COMM_WORLD, &rq);
      MPI_Wait(&rq, MPI_STATUS_IGNORE);
    } else {
      wait_cmd(&c);
    }
    if (c.op == OP_STOP) break;
    rc = one_frame(&v, &c, d);
  }
  finish(&v);
  return rc;
}
