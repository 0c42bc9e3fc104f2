/* bv_footprint.c - screen projection: the volume's footprint, per-tile
 * brick lists from projected boxes, and the traversal-consistent brick order. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bv_footprint.h"
#include "bv_lod.h"

/* The screen rectangle (in the rays' screen coordinates) that holds every
 * ray meeting the voxel box [lo, hi]: the bounding box of its projected
 * corners, widened by two pixels against rounding. Returns 0 with the
 * rectangle, 1 when a corner lies on or behind the eye's plane (perspective,
 * where projecting says nothing: the whole screen), -1 when every corner lies
 * behind it (no ray, which starts at the eye, meets the box). */
static int box_rect(const frame *fr, const bv_camera *cam, const double lo[3], const double hi[3],
                    double rect[4]) {
  const bv_header *h = fr->h;
  const bv_scene *sc = fr->sc;
  double l[2] = {INFINITY, INFINITY}, u[2] = {-INFINITY, -INFINITY};
  int behind = 0, on = 0;
  for (int c = 0; c < 8; c++) {
    double x = 0, y = 0, z = 0;
    for (int a = 0; a < 3; a++) {
      const double v = h->origin[a] + ((c >> a & 1) ? hi[a] : lo[a]) * h->spacing[a] - cam->eye[a];
      x += v * fr->view.right[a];
      y += v * fr->view.up[a];
      z += v * fr->view.fwd[a];
    }
    double sx, sy;
    if (cam->ortho) {
      const double hh = 0.5 * cam->ortho_height;
      sx = x / (hh * fr->view.aspect);
      sy = y / hh;
    } else {
      if (!(z > 0)) {
        behind += z < 0;
        on = 1;
        continue;
      }
      sx = x / (z * fr->view.tanh_ * fr->view.aspect);
      sy = y / (z * fr->view.tanh_);
    }
    l[0] = fmin(l[0], sx), u[0] = fmax(u[0], sx);
    l[1] = fmin(l[1], sy), u[1] = fmax(u[1], sy);
  }
  if (behind == 8) return -1;
  if (on || !(isfinite(l[0]) && isfinite(u[0]) && isfinite(l[1]) && isfinite(u[1]))) return 1;
  const double mx = 4.0 / sc->width, my = 4.0 / sc->height; /* two pixels */
  rect[0] = l[0] - mx, rect[1] = u[0] + mx;
  rect[2] = l[1] - my, rect[3] = u[1] + my;
  return 0;
}

/* The screen rectangle outside which every ray misses the volume. */
void bv__footprint(frame *fr, const bv_camera *cam) {
  const double lo[3] = {-0.5, -0.5, -0.5};
  if (box_rect(fr, cam, lo, fr->vox.vhi, fr->view.foot) != 0) {
    fr->view.foot[0] = fr->view.foot[2] = -INFINITY;
    fr->view.foot[1] = fr->view.foot[3] = INFINITY;
  }
}

/* On one rank, where every brick is local and nothing is fetched, each
 * tile's bricks come from projecting the visible bricks' boxes onto the
 * screen, once per frame, instead of from walking every ray of the tile
 * through the grid first. The lists may hold bricks no ray of the tile
 * meets; those are never acquired. Returns 0, or -1 (no lists: the tiles
 * walk) when memory is short or the lists would grow past 2^26 entries
 * (a camera inside a large volume, whose bricks across the eye's plane
 * would be listed by every tile). */
int bv__tile_lists(frame *fr, const bv_camera *cam) {
  const bv_header *h = fr->h;
  const bv_scene *sc = fr->sc;
  const uint32_t T = sc->tile;
  uint32_t(*span)[4] = malloc(sizeof *span * (fr->vis.nvisible ? fr->vis.nvisible : 1));
  uint64_t *ids = malloc(sizeof *ids * (fr->vis.nvisible ? fr->vis.nvisible : 1));
  uint32_t *off = calloc((size_t)fr->screen.ntiles + 1, sizeof *off);
  if (span == NULL || ids == NULL || off == NULL || fr->nb > UINT32_MAX) goto fail;
  size_t nb = 0, total = 0;
  for (uint64_t i = 0; i < (fr->lod.on ? fr->lod.nvlist : h->nbricks) && nb < fr->vis.nvisible;
       i++) {
    const uint64_t id = fr->lod.on ? fr->lod.vlist[i] : i;
    if (!fr->vis.visible[id]) continue;
    double lo[3], hi[3], rc[4];
    bv__gid_box(fr, id, lo, hi);
    const int k = box_rect(fr, cam, lo, hi, rc);
    if (k < 0) continue;
    /* pixel x sits at sx = 2 (x + 1/2) / W - 1, row y at sy = 1 - 2 (y + 1/2) / H */
    double x0 = 0, x1 = sc->width - 1.0, y0 = 0, y1 = sc->height - 1.0;
    if (k == 0) {
      x0 = fmax(x0, ceil((rc[0] + 1) * 0.5 * sc->width - 0.5));
      x1 = fmin(x1, floor((rc[1] + 1) * 0.5 * sc->width - 0.5));
      y0 = fmax(y0, ceil((1 - rc[3]) * 0.5 * sc->height - 0.5));
      y1 = fmin(y1, floor((1 - rc[2]) * 0.5 * sc->height - 0.5));
      if (!(x0 <= x1 && y0 <= y1)) continue; /* off screen */
    }
    uint32_t *sp = span[nb];
    sp[0] = (uint32_t)x0 / T, sp[1] = (uint32_t)x1 / T, sp[2] = (uint32_t)y0 / T,
    sp[3] = (uint32_t)y1 / T;
    total += (size_t)(sp[1] - sp[0] + 1) * (sp[3] - sp[2] + 1);
    if (total > ((size_t)1 << 26)) goto fail;
    for (uint32_t ty = sp[2]; ty <= sp[3]; ty++)
      for (uint32_t tx = sp[0]; tx <= sp[1]; tx++) off[ty * fr->screen.tx + tx + 1]++;
    ids[nb++] = id;
  }
  for (uint32_t t = 0; t < fr->screen.ntiles; t++) off[t + 1] += off[t];
  uint32_t *tid = malloc(sizeof *tid * (total ? total : 1)),
           *fill = malloc(sizeof *fill * fr->screen.ntiles);
  if (tid == NULL || fill == NULL) {
    free(tid);
    free(fill);
    goto fail;
  }
  memcpy(fill, off, sizeof *fill * fr->screen.ntiles);
  for (size_t i = 0; i < nb; i++)
    for (uint32_t ty = span[i][2]; ty <= span[i][3]; ty++)
      for (uint32_t tx = span[i][0]; tx <= span[i][1]; tx++)
        tid[fill[ty * fr->screen.tx + tx]++] = (uint32_t)ids[i];
  free(fill);
  free(span);
  free(ids);
  fr->screen.tl_off = off;
  fr->screen.tl_id = tid;
  return 0;
fail:
  free(span);
  free(ids);
  free(off);
  return -1;
}

/* Sort key consistent with every ray's brick order: it grows by one at each
 * DDA step (Manhattan distance from the eye's brick, or for parallel rays the
 * signed brick index sum along the view direction). */
int64_t bv__brick_key(const frame *fr, const bv_camera *cam, int64_t id) {
  if (fr->lod.on) return fr->lod.key[id]; /* bv_lod.c's front-to-back order */
  const bv_header *h = fr->h;
  uint32_t c[3];
  bv_file_brick_coords(fr->f, (uint64_t)id, c);
  int64_t k = 0;
  for (int a = 0; a < 3; a++) {
    const int64_t ca = c[a];
    if (cam->ortho) {
      double dv = fr->view.fwd[a] / h->spacing[a];
      k += dv > 0 ? ca : dv < 0 ? -ca : 0;
    } else {
      int64_t e = (int64_t)floor((fr->view.eye_v[a] + 0.5) / fr->vox.B);
      k += ca > e ? ca - e : e - ca;
    }
  }
  return k;
}
