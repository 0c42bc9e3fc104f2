/* br_frames.c - a run of frames: rendered, written, and their statistics
 * gathered on rank 0 (brickrender.h). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "bv_image.h"
#include "bv_io.h"
#include "bv_par.h"
#include "bv_series.h"
#include "brickrender.h"

/* One rank's figures of a frame, gathered as doubles. */
typedef struct rank_stats {
  double render_s, busy_s, comm_s, fetch_wait_s, samples, tiles, acquired, skipped, fetches, bytes,
      idle_s, samples_leapt, cache_hits, cpu_s, tiles_end_s;
} rank_stats;
#define NSTAT (int)(sizeof(rank_stats) / sizeof(double))

/* A run's state on rank 0: the image and the statistics document. */
typedef struct run {
  const br_opts *o;
  bv_store *s, *base; /* the frame's store (a step's, or a blend); brickrender's */
  bv_series *ser;     /* the steps' stores */
  int size;
  float *img, *values; /* values: a slice's, for --float */
  cJSON *js, *frames;
  rank_stats *all;
  double total;
} run;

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

static int write_frame(const br_opts *o, int frame, const float *img, const float *values,
                       bv_diag *d) {
  char path[4096];
  frame_path(o->out, frame, path, sizeof path);
  uint32_t w = o->doc.sc.width, h = o->doc.sc.height;
  uint8_t *px = malloc((size_t)w * h * 3);
  if (px == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  bv_rgb8_from_premul(img, (size_t)w * h, px); /* premultiplied: over black */
  int rc = bv_png_write(path, w, h, 3, px, d);
  free(px);
  if (rc == 0 && o->npy)
    rc = values ? bv_npy_write(o->npy, w, h, 1, values, d) : bv_npy_write(o->npy, w, h, 4, img, d);
  return rc;
}

static cJSON *rank_json(int r, const rank_stats *q) {
  cJSON *o = cJSON_CreateObject();
  cJSON_AddNumberToObject(o, "rank", r);
  cJSON_AddNumberToObject(o, "render_s", q->render_s);
  cJSON_AddNumberToObject(o, "busy_s", q->busy_s);
  cJSON_AddNumberToObject(o, "cpu_s", q->cpu_s);
  cJSON_AddNumberToObject(o, "tiles_end_s", q->tiles_end_s);
  cJSON_AddNumberToObject(o, "comm_s", q->comm_s);
  cJSON_AddNumberToObject(o, "fetch_wait_s", q->fetch_wait_s);
  cJSON_AddNumberToObject(o, "idle_s", q->idle_s);
  cJSON_AddNumberToObject(o, "samples", q->samples);
  cJSON_AddNumberToObject(o, "samples_leapt", q->samples_leapt);
  cJSON_AddNumberToObject(o, "tiles", q->tiles);
  cJSON_AddNumberToObject(o, "bricks_acquired", q->acquired);
  cJSON_AddNumberToObject(o, "remote_fetches", q->fetches);
  cJSON_AddNumberToObject(o, "bytes_fetched", q->bytes);
  cJSON_AddNumberToObject(o, "cache_hits", q->cache_hits);
  return o;
}

/* Frame fi's statistics, every rank's, as one object of the document. */
static void frame_json(run *r, int fi, const bv_frame_stats *st) {
  cJSON *jf = cJSON_CreateObject(), *jr = cJSON_AddArrayToObject(jf, "ranks");
  cJSON_AddNumberToObject(jf, "frame", fi);
  cJSON_AddNumberToObject(jf, "azimuth", r->o->doc.azimuth + fi * r->o->doc.rotate);
  cJSON_AddNumberToObject(jf, "time", bv_store_time(r->s));
  cJSON_AddNumberToObject(jf, "rays", (double)st->rays);
  cJSON_AddNumberToObject(jf, "bricks_visible", (double)st->bricks_visible);
  cJSON_AddNumberToObject(jf, "bricks_skipped", (double)st->bricks_skipped);
  int top = 0; /* the visible bricks sampled at each level of detail */
  for (int l = 0; l < 16; l++)
    if (st->bricks_at_level[l]) top = l + 1;
  cJSON *jl = cJSON_AddArrayToObject(jf, "bricks_at_level");
  for (int l = 0; l < top; l++)
    cJSON_AddItemToArray(jl, cJSON_CreateNumber((double)st->bricks_at_level[l]));
  double mx[3] = {0, 0, 0}, sum[3] = {0, 0, 0};
  for (int k = 0; k < r->size; k++) {
    cJSON_AddItemToArray(jr, rank_json(k, &r->all[k]));
    const double v[3] = {r->all[k].busy_s, r->all[k].cpu_s, r->all[k].tiles_end_s};
    for (int i = 0; i < 3; i++) mx[i] = fmax(mx[i], v[i]), sum[i] += v[i];
  }
  /* The largest over the mean of the ranks': time in tiles by the wall
   * clock; by CPU time (where ranks share cores, the wall clock also counts
   * time a rank was not running); and the time until the last tile ended
   * (the ranks' idle at the frame's end, which a queue of tiles in order of
   * cost keeps short, the paper's load balancing). */
  static const char *name[3] = {"load_imbalance", "load_imbalance_cpu", "load_imbalance_end"};
  for (int i = 0; i < 3; i++)
    cJSON_AddNumberToObject(jf, name[i], sum[i] > 0 ? mx[i] / (sum[i] / r->size) : 1.0);
  cJSON_AddItemToArray(r->frames, jf);
}

/* Renders frame fi and gathers its figures; rank 0 writes it. Collective. */
static int one_frame(run *r, int fi, bv_diag *d) {
  bv_store *fs = r->s;
  const bv_header *h = bv_file_header(bv_store_file(fs));
  bv_frame_stats st;
  int rc;
  if (r->o->doc.sc.slice.on) {
    bv_slice_view view; /* in level 0's voxels, whichever level the store serves */
    bv_scene_doc_slice_view(&r->o->doc, bv_file_header(bv_store_base(fs)), &view);
    rc = bv_render_slice(fs, &r->o->doc.sc, &view, r->img, r->values, &st, d);
  } else {
    bv_camera cam;
    bv_scene_doc_camera(&r->o->doc, h, fi, &cam);
    rc = bv_render_frame(fs, &r->o->doc.sc, &cam, r->img, NULL, &st, d);
  }
  if (rc != 0) return rc;
  r->total += st.render_s;
  rank_stats mine = {st.render_s,
                     st.busy_s,
                     st.comm_s,
                     st.fetch_wait_s,
                     (double)st.samples,
                     (double)st.tiles,
                     (double)st.bricks_acquired,
                     (double)st.bricks_skipped,
                     (double)st.remote_fetches,
                     (double)st.bytes_fetched,
                     st.idle_s,
                     (double)st.samples_leapt,
                     (double)st.cache_hits,
                     st.cpu_s,
                     st.tiles_end_s};
  MPI_Gather(&mine, NSTAT, MPI_DOUBLE, r->all, NSTAT, MPI_DOUBLE, 0, MPI_COMM_WORLD);
  if (br_rank == 0) {
    if (strchr(r->o->out, '%') || fi == r->o->doc.frames - 1)
      rc = write_frame(r->o, fi, r->img, r->values, d);
    frame_json(r, fi, &st);
  }
  MPI_Bcast(&rc, 1, MPI_INT, 0, MPI_COMM_WORLD);
  return rc;
}

/* txt written to path, whole or not at all. */
static int write_text(const char *path, const char *txt, bv_diag *d) {
  bv_outfile of;
  int rc = bv_outfile_open(&of, path, d);
  if (rc) return rc;
  of.light = 1; /* figures: renamed into place whole, not fsync'd (bv_io.h) */
  if ((rc = bv_pwrite_full(of.fd, txt, strlen(txt), 0)) != 0) {
    bv_outfile_abort(&of);
    return bv_diag_set(d, rc, "%s: cannot write stats", path);
  }
  return bv_outfile_commit(&of, d);
}

/* Rank 0: the run's figures, --stats written, and the summary line. */
static int finish(run *r, br_node *nodes, bv_diag *d) {
  const br_opts *o = r->o;
  cJSON_AddStringToObject(r->js, "transport", bv_transport_name(bv_store_transport(r->s)));
  cJSON_AddStringToObject(r->js, "transport_why", bv_store_transport_why(r->s));
  cJSON_AddNumberToObject(r->js, "nodes", bv_store_nodes(r->s));
  cJSON *jn = cJSON_AddArrayToObject(r->js, "rank_nodes");
  for (int k = 0; k < r->size; k++) cJSON_AddItemToArray(jn, cJSON_CreateString(nodes[k]));
  bv_store_counters c;
  bv_store_get_counters(r->s, &c);
  char *cs = bv_store_counters_json(&c, 0);
  cJSON_AddItemToObject(r->js, "store_rank0", cJSON_Parse(cs));
  free(cs);
  int rc = 0;
  if (o->stats) {
    char *txt = cJSON_Print(r->js);
    rc = txt ? write_text(o->stats, txt, d) : bv_diag_set(d, BV_ENOMEM, "out of memory");
    free(txt);
  }
  if (!o->quiet && rc == 0)
    printf("%s: %ux%u, %d frame(s), %d rank(s) on %d node(s), transport %s, %.3f s per frame\n",
           o->out, o->doc.sc.width, o->doc.sc.height, o->doc.frames, r->size, bv_store_nodes(r->s),
           bv_transport_name(bv_store_transport(r->s)), r->total / o->doc.frames);
  return rc;
}

/* Frame fi's time: --time, or with --steps A:B, A + (B - A) fi / (frames - 1). */
static double time_of(const br_opts *o, int fi) {
  if (!o->steps_on) return o->doc.sc.time;
  const int n = o->doc.frames;
  return o->steps_a + (n > 1 ? (double)(o->steps_b - o->steps_a) * fi / (n - 1) : 0);
}

/* Frame fi's store, on every rank: its step's, or a blend of two; the next
 * frame's step opened ahead (its changed bricks fetched while fi renders). */
static int frame_store(run *r, int fi, bv_diag *d) {
  const br_opts *o = r->o;
  int rc = bv_series_seek(r->ser, time_of(o, fi), &r->s, d);
  if (rc == 0 && o->steps_on && !o->no_ahead && fi + 1 < o->doc.frames)
    rc = bv_series_ahead(r->ser, (uint32_t)floor(time_of(o, fi + 1)), d);
  return rc;
}

int br_frames_run(const br_opts *o, bv_store *s, br_node *nodes, int size, bv_diag *d) {
  run r = {.o = o, .s = s, .base = s, .size = size};
  int rc = 0;
  if (br_rank == 0) {
    r.img = malloc((size_t)o->doc.sc.width * o->doc.sc.height * 4 * sizeof(float));
    r.js = cJSON_CreateObject();
    r.frames = r.js ? cJSON_AddArrayToObject(r.js, "frames") : NULL;
    r.all = malloc(sizeof *r.all * (size_t)size);
    const int want_values = o->doc.sc.slice.on && o->npy;
    if (want_values) r.values = malloc(sizeof *r.values * o->doc.sc.width * o->doc.sc.height);
    if (r.img == NULL || r.frames == NULL || r.all == NULL || (want_values && r.values == NULL))
      rc = bv_diag_set(d, BV_ENOMEM, "out of memory for a %ux%u image", o->doc.sc.width,
                       o->doc.sc.height);
  }
  rc = bv_mpi_agree(MPI_COMM_WORLD, rc, d);
  if (rc == 0) rc = bv_series_open(s, !o->no_adopt, &r.ser, d);
  bv_progress_arm(1);
  for (int fi = 0; fi < o->doc.frames && rc == 0; fi++) {
    if ((rc = frame_store(&r, fi, d)) == 0) rc = one_frame(&r, fi, d);
    bv_series_done(r.ser);
  }
  bv_series_close(r.ser); /* collective: every rank leaves the loop together */
  r.s = r.base;
  bv_progress_arm(0);
  if (rc == 0 && br_rank == 0) rc = finish(&r, nodes, d);
  cJSON_Delete(r.js);
  free(r.all);
  free(r.img);
  free(r.values);
  return rc;
}
