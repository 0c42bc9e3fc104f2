/* bv_view_slices.c - the viewer's slice views (the quad layout) and probes.
 *
 * Three slices across x, y and z go through the scene's cursor, each
 * centred on it (as Neuroglancer's views are on its position), the volume's
 * extent in the plane fitted to the view at zoom 1; their frames follow the
 * 3-D view's progressive scheme (an interactive frame at its scale, so a
 * coarser level, then a refined one) and carry their geometry, so a page
 * maps a pixel to a voxel without asking. */
#define _GNU_SOURCE /* M_PI */
#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_par.h"
#include "bv_view_run.h"

/* The cursor (voxels of level 0): the scene's, or the volume's centre. */
static void cursor_of(const view_run *v, double p[3]) {
  for (int a = 0; a < 3; a++)
    p[a] = v->doc->cursor_set ? v->doc->cursor[a] : 0.5 * ((double)v->h->dims[a] - 1);
}

/* The slice across axis a through p, centred on it, sc's size. */
static void slice_at(const view_run *v, const bv_scene *sc, int a, const double p[3],
                     bv_slice_view *view) {
  bv_scene_doc *doc = malloc(sizeof *doc);
  if (doc == NULL) { /* (nothing sensible to show: an empty plane) */
    memset(view, 0, sizeof *view);
    return;
  }
  *doc = *v->doc;
  doc->sc = *sc;
  doc->sc.slice.on = 1, doc->sc.slice.axis = a, doc->sc.slice.pos = p[a];
  doc->sc.slice.world = 0;
  const bv_header *h = v->h;
  const int au = a == 0 ? 1 : 0, av = a == 2 ? 1 : 2; /* as bv_scene_doc_slice_view lays them */
  doc->pan[0] = (p[au] - 0.5 * ((double)h->dims[au] - 1)) * h->spacing[au];
  doc->pan[1] = -(p[av] - 0.5 * ((double)h->dims[av] - 1)) * h->spacing[av];
  bv_scene_doc_slice_view(doc, h, view);
  free(doc);
}

static cJSON *vec(const double *x, int n) { return cJSON_CreateDoubleArray(x, n); }

/* The plane across axis a through p, where the 3-D view shows it: its four
 * corners on the volume's faces in the 3-D image's pixels (of the scene's
 * full size, x right, y down), as the frame's rays see them (the camera in
 * the index frame: origin + spacing i); NULL when a corner is behind the
 * eye. */
static cJSON *outline(const view_run *v, int a, const double p[3]) {
  bv_camera cam;
  bv_scene_doc_camera(v->doc, v->h, 0, &cam);
  double f[3], r[3], u[3];
  bv_camera_basis(&cam, f, r, u);
  const bv_header *h = v->h;
  const double W = v->doc->sc.width, H = v->doc->sc.height, aspect = W / H;
  const double th = tan(cam.fov_deg * M_PI / 360.0), hh = 0.5 * cam.ortho_height;
  const int au = a == 0 ? 1 : 0, av = a == 2 ? 1 : 2;
  cJSON *pts = cJSON_CreateArray();
  for (int k = 0; k < 4; k++) {
    double i[3], d[3];
    i[a] = p[a];
    i[au] = (k == 1 || k == 2) ? (double)h->dims[au] - 0.5 : -0.5;
    i[av] = k >= 2 ? (double)h->dims[av] - 0.5 : -0.5;
    for (int b = 0; b < 3; b++) d[b] = h->origin[b] + h->spacing[b] * i[b] - cam.eye[b];
    const double z = d[0] * f[0] + d[1] * f[1] + d[2] * f[2];
    const double x = d[0] * r[0] + d[1] * r[1] + d[2] * r[2],
                 y = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
    if (!cam.ortho && !(z > 0)) {
      cJSON_Delete(pts);
      return NULL;
    }
    const double sx = cam.ortho ? x / (hh * aspect) : x / (z * th * aspect);
    const double sy = cam.ortho ? y / hh : y / (z * th);
    const double px[2] = {(sx + 1) * 0.5 * W - 0.5, (1 - sy) * 0.5 * H - 0.5};
    cJSON_AddItemToArray(pts, vec(px, 2));
  }
  return pts;
}

/* Rank 0: slice a's frame posted in slot a + 1. */
static void post_slice(view_run *v, const cmd *c, const bv_scene *sc, int a, const double p[3],
                       const bv_slice_view *view, const bv_frame_stats *st, double render_s) {
  uint8_t *enc = NULL;
  size_t n = 0;
  bv_diag e = {0};
  if (bv__view_encode(v->img, sc->width, sc->height, c->interactive, v->tj, &enc, &n, &e) != 0) {
    fprintf(stderr, "brickrender: viewer: %s\n", e.msg); /* this frame only */
    return;
  }
  uint32_t level = 0;
  while (level < 15 && st->bricks_at_level[level] == 0) level++;
  cJSON *j = cJSON_CreateObject(), *g = cJSON_CreateObject(), *fs = cJSON_CreateObject();
  cJSON_AddNumberToObject(j, "frame", (double)++v->frame_no);
  cJSON_AddStringToObject(j, "view", (const char *[]){"x", "y", "z"}[a]);
  cJSON_AddStringToObject(j, "quality", c->interactive ? "interactive" : "refined");
  cJSON_AddStringToObject(j, "format", c->interactive ? "jpeg" : "png");
  cJSON_AddNumberToObject(j, "gen", (double)c->gen);
  cJSON_AddNumberToObject(j, "width", sc->width);
  cJSON_AddNumberToObject(j, "height", sc->height);
  cJSON_AddNumberToObject(j, "level", level >= 15 ? 0 : level); /* (15: nothing sampled) */
  cJSON_AddNumberToObject(j, "time", v->doc->sc.time);
  cJSON_AddItemToObject(j, "cursor", vec(p, 3));
  /* pixel (i, j)'s centre at o + i du + j dv (voxels of level 0) */
  cJSON_AddItemToObject(g, "o", vec(view->o, 3));
  cJSON_AddItemToObject(g, "du", vec(view->du, 3));
  cJSON_AddItemToObject(g, "dv", vec(view->dv, 3));
  cJSON_AddNumberToObject(g, "pixel", view->pixel);
  cJSON_AddItemToObject(j, "slice", g);
  cJSON *ol = outline(v, a, p);
  if (ol) cJSON_AddItemToObject(j, "outline", ol);
  cJSON_AddNumberToObject(fs, "render_s", render_s);
  cJSON_AddNumberToObject(fs, "bricks_acquired", (double)st->bricks_acquired);
  cJSON_AddNumberToObject(fs, "bricks_fetched", (double)st->remote_fetches);
  cJSON_AddNumberToObject(fs, "bytes_fetched", (double)st->bytes_fetched);
  cJSON_AddItemToObject(j, "stats", fs);
  char *meta = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  if (meta) bv_view_server_post(v->srv, 1 + a, enc, n, meta);
  free(meta);
  free(enc);
}

/* Which views command c renders (bit a: the view across axis a). While
 * the cursor moves along one axis only, an interactive command renders that
 * axis' view alone (the others only re-centre by the move; the refined
 * frame after it renders all three); anything else renders all three. */
static int views_to_render(const view_run *v, const cmd *c) {
  if (!c->interactive || v->slice_doc == NULL) return 7;
  bv_scene_doc *x = malloc(sizeof *x);
  if (x == NULL) return 7;
  *x = *v->doc;
  int moved = -1, n = 0;
  for (int a = 0; a < 3; a++)
    if (x->cursor[a] != v->slice_doc->cursor[a]) moved = a, n++;
  memcpy(x->cursor, v->slice_doc->cursor, sizeof x->cursor);
  x->cursor_set = v->slice_doc->cursor_set;
  const int same = memcmp(x, v->slice_doc, sizeof *x) == 0;
  free(x);
  return same && n == 1 ? 1 << moved : 7;
}

/* Rank 0 tells every rank whether a newer scene has come (a refined
 * frame's remaining slices are then left undone). Collective. */
static int stale(const view_run *v, const cmd *c) {
  int s = v->rank == 0 && !c->interactive && bv_view_server_gen(v->srv) != c->gen;
  MPI_Bcast(&s, 1, MPI_INT, 0, MPI_COMM_WORLD);
  return s;
}

int bv__view_slices(view_run *v, const cmd *c, const bv_scene *sc, bv_diag *d) {
  double p[3];
  cursor_of(v, p);
  const int which = views_to_render(v, c);
  int done = 0;
  for (int a = 0; a < 3; a++) {
    if (!(which >> a & 1)) continue;
    if (stale(v, c)) break;
    bv_slice_view view;
    slice_at(v, sc, a, p, &view);
    bv_scene s = *sc;
    s.slice.on = 1, s.slice.axis = a, s.slice.pos = p[a], s.slice.world = 0;
    bv_frame_stats st;
    memset(&st, 0, sizeof st);
    const int rc = bv_render_slice(v->rs, &s, &view, v->img, NULL, &st, d);
    if (rc != 0) return rc; /* agreed inside */
    double worst = st.render_s;
    MPI_Reduce(v->rank == 0 ? MPI_IN_PLACE : &worst, &worst, 1, MPI_DOUBLE, MPI_MAX, 0,
               MPI_COMM_WORLD);
    if (v->rank == 0) post_slice(v, c, &s, a, p, &view, &st, worst);
    done |= 1 << a;
  }
  if (v->slice_doc == NULL && (v->slice_doc = malloc(sizeof *v->slice_doc)) == NULL)
    return bv_mpi_agree(MPI_COMM_WORLD, bv_diag_set(d, BV_ENOMEM, "out of memory"), d);
  if (done) *v->slice_doc = *v->doc;
  return 0;
}

void bv__view_probe(view_run *v, const double p[3]) {
  bv_store *s = v->rs;
  const uint32_t l = bv_store_level(s); /* a forced level's voxel holds 2^l of level 0's */
  const bv_header *h0 = v->h, *hl = bv_file_header(bv_store_file(s));
  uint64_t ijk[3];
  double vox[3], w[3];
  for (int a = 0; a < 3; a++) {
    vox[a] = fmin(fmax(floor(p[a] + 0.5), 0), (double)h0->dims[a] - 1); /* the nearest voxel */
    const double q = floor((vox[a] + 0.5) / (double)(1u << l));
    ijk[a] = (uint64_t)fmin(q, (double)hl->dims[a] - 1);
  }
  for (int a = 0; a < 3; a++) { /* voxel i's centre: origin + direction (spacing i) */
    w[a] = h0->origin[a];
    for (int b = 0; b < 3; b++) {
      const double dir = (h0->flags & BV_HDR_DIRECTION) ? h0->direction[3 * a + b] : (a == b);
      w[a] += dir * h0->spacing[b] * vox[b];
    }
  }
  double value = NAN;
  bv_diag e = {0};
  const int rc = bv_store_voxel(s, ijk, &value, &e);
  cJSON *j = cJSON_CreateObject(), *r = cJSON_CreateObject();
  cJSON_AddItemToObject(r, "at", vec(p, 3));
  cJSON_AddItemToObject(r, "voxel", vec(vox, 3));
  cJSON_AddItemToObject(r, "world", vec(w, 3));
  cJSON_AddNumberToObject(r, "level", l);
  cJSON_AddNumberToObject(r, "time", v->doc->sc.time);
  if (rc == 0 && isfinite(value))
    cJSON_AddNumberToObject(r, "value", value);
  else
    cJSON_AddNullToObject(r, "value"); /* missing, or unreadable (said in "error") */
  if (rc != 0) cJSON_AddStringToObject(r, "error", e.msg);
  cJSON_AddItemToObject(j, "probe", r);
  char *t = cJSON_PrintUnformatted(j);
  cJSON_Delete(j);
  if (t) bv_view_server_reply(v->srv, t);
  free(t);
}
