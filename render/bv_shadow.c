/* bv_shadow.c - shadows (off unless asked): a light-transmittance grid made
 * once per frame. Every 4th voxel (coarser for volumes over 1024 a side) a
 * ray marches towards the directional light through the volume (the part
 * the scene's clipping keeps), attenuating by the transfer function's
 * opacity at the scene's step; samples then look the transmittance up
 * trilinearly. The grid's points are shared out over ranks and threads and
 * summed over ranks (collective), so every rank holds all of it; the bricks
 * the light rays cross are acquired through the store like the primary
 * rays' (fetched from their owners under MPI). Chosen over a secondary ray
 * per sample: for the 64^3 test scene the grid's rays take 37 K samples,
 * secondary rays from every contributing sample of a 64^2 frame would take
 * several million. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bv_sample.h"
#include "bv_shadow.h"
#include "bv_tf_table.h"

typedef struct shadow_job {
  frame *fr;
  _Atomic uint32_t next; /* the next z-slice of grid points */
  int rank, size;
  _Atomic int err;
  bv_diag err_diag;
  pthread_mutex_t lock;
} shadow_job;

/* Whether the clipping keeps voxel-space point p. */
static int kept(const bv_clip *c, const double p[3]) {
  for (int a = 0; c->box && a < 3; a++)
    if (p[a] < c->lo[a] || p[a] > c->hi[a]) return 0;
  for (int i = 0; i < c->nplanes; i++)
    if (c->plane[i][0] * p[0] + c->plane[i][1] * p[1] + c->plane[i][2] * p[2] > c->plane[i][3])
      return 0;
  return 1;
}

/* Transmittance from voxel-space point q to the light. */
static int light_ray(frame *fr, const double q[3], bv_brick_view *v, int64_t *held, brick_ctx *bc,
                     float *out, bv_diag *d) {
  const fr_light *L = &fr->light;
  double T = 1;
  const int clip = fr->sc->clip.box || fr->sc->clip.nplanes;
  for (int k = 1;; k++) {
    double p[3];
    for (int a = 0; a < 3; a++) p[a] = q[a] + (double)k * L->ds * L->lv[a];
    int inside = 1;
    for (int a = 0; a < 3; a++) inside &= p[a] >= -0.5 && p[a] <= fr->vox.vhi[a];
    if (!inside || T < 1e-4) break;
    if (clip && !kept(&fr->sc->clip, p)) continue;
    int64_t c[3];
    for (int a = 0; a < 3; a++) {
      c[a] = (int64_t)((p[a] + 0.5) * fr->vox.invB);
      if (c[a] >= (int64_t)fr->h->grid[a]) c[a] = fr->h->grid[a] - 1;
    }
    const int64_t id = c[0] + fr->vox.gstride[1] * c[1] + fr->vox.gstride[2] * c[2];
    /* shows nothing: no opacity (with levels chosen per brick, visible
     * marks leaves: level 0's bricks are judged by their range) */
    if (fr->lod.on ? !bv__range_visible(fr, bv_file_entry(fr->f, (uint64_t)id)->vmin,
                                        bv_file_entry(fr->f, (uint64_t)id)->vmax)
                   : !fr->vis.visible[id])
      continue;
    if (id != *held) {
      if (*held >= 0) bv_store_release(fr->s, v);
      *held = -1;
      int rc = bv_store_acquire(fr->s, (uint64_t)id, v, d);
      if (rc) return rc;
      *held = id;
      *bc = (brick_ctx){v->data,
                        v->value,
                        {0, 0, 0},
                        fr->vox.E,
                        fr->vox.type,
                        fr->sc->interp,
                        fr->sc->field,
                        fr->sc->field_ctx,
                        ~0ull,
                        NULL,
                        1,
                        fr->tf.table,
                        fr->tf.table8,
                        1,
                        fr->vox.ounit};
      for (int a = 0; a < 3; a++) bc->base[a] = (double)c[a] * fr->vox.B - 2;
    }
    double a, col[3];
    bv__tf_lookup(fr, sample(bc, p), &a, col);
    T *= 1 - a;
  }
  *out = (float)T;
  return 0;
}

static void *shadow_worker(void *p) {
  shadow_job *j = p;
  frame *fr = j->fr;
  fr_light *L = &fr->light;
  bv_brick_view v;
  int64_t held = -1;
  brick_ctx bc;
  memset(&bc, 0, sizeof bc); /* set when a brick is held, before any sample */
  bv_diag d = {0};
  int rc = 0;
  for (uint32_t k; rc == 0 && !j->err && (k = atomic_fetch_add(&j->next, 1)) < L->gd[2];) {
    if ((int)(k % (uint32_t)j->size) != j->rank) continue;
    for (uint32_t y = 0; rc == 0 && y < L->gd[1]; y++, bv_progress()) /* a row done: progress */
      for (uint32_t x = 0; rc == 0 && x < L->gd[0]; x++) {
        const double q[3] = {fmin(x * L->g, fr->vox.vhi[0] - 0.5),
                             fmin(y * L->g, fr->vox.vhi[1] - 0.5),
                             fmin(k * L->g, fr->vox.vhi[2] - 0.5)};
        rc = light_ray(fr, q, &v, &held, &bc, &L->T[((size_t)k * L->gd[1] + y) * L->gd[0] + x], &d);
      }
  }
  if (held >= 0) bv_store_release(fr->s, &v);
  if (rc) {
    pthread_mutex_lock(&j->lock);
    if (!j->err) {
      j->err = rc;
      j->err_diag = d;
    }
    pthread_mutex_unlock(&j->lock);
  }
  return NULL;
}

int bv__shadow_build(frame *fr, const bv_camera *cam, MPI_Comm comm, int rank, int size, int rc,
                     bv_diag *d) {
  fr_light *L = &fr->light;
  const bv_header *h = fr->h;
  /* the light's world direction: the scene's, or towards the camera */
  double lw[3], n = 0;
  for (int a = 0; a < 3; a++)
    lw[a] = fr->sc->shade.light_set ? fr->sc->shade.light[a] : -fr->view.fwd[a];
  (void)cam;
  for (int a = 0; a < 3; a++) n += lw[a] * lw[a];
  double vn = 0;
  for (int a = 0; a < 3; a++) {
    L->lv[a] = lw[a] / sqrt(n) * fr->vox.inv_spacing[a];
    vn += L->lv[a] * L->lv[a];
  }
  vn = sqrt(vn);
  for (int a = 0; a < 3; a++) L->lv[a] /= vn;
  L->ds = fr->sc->step * fr->vox.smin * vn; /* the scene's step along the light (as ray_init's s) */
  uint64_t big = h->dims[0] > h->dims[1] ? h->dims[0] : h->dims[1];
  big = big > h->dims[2] ? big : h->dims[2];
  L->g = big > 1024 ? (double)big / 256 : 4;
  size_t cells = 1;
  for (int a = 0; a < 3; a++) {
    L->gd[a] = (uint32_t)ceil((double)(h->dims[a] - 1) / L->g) + 1;
    cells *= L->gd[a];
  }
  L->T = calloc(cells, sizeof *L->T);
  if (rc == 0 && L->T == NULL) rc = bv_diag_set(d, BV_ENOMEM, "out of memory for the shadow grid");
  if (rc == 0) {
    shadow_job j;
    memset(&j, 0, sizeof j);
    j.fr = fr;
    j.rank = rank;
    j.size = size;
    pthread_mutex_init(&j.lock, NULL);
    int nt = fr->sc->threads > 0 ? fr->sc->threads : 2;
    bv_run_threads(nt > 256 ? 256 : nt, shadow_worker, &j, 0);
    pthread_mutex_destroy(&j.lock);
    if (j.err) {
      rc = j.err;
      *d = j.err_diag;
    }
  }
  /* every rank's share into every rank's grid (the same call on all) */
  if ((rc = bv_mpi_agree(comm, rc, d)) != 0) return rc;
  if (size > 1 &&
      MPI_Allreduce(MPI_IN_PLACE, L->T, (int)cells, MPI_FLOAT, MPI_SUM, comm) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "sharing the shadow grid failed");
  return 0;
}

double bv__shadow_at(const frame *fr, const double p[3]) {
  const fr_light *L = &fr->light;
  double f[3];
  uint32_t i[3];
  for (int a = 0; a < 3; a++) {
    double x = p[a] / L->g;
    x = x < 0 ? 0 : x > L->gd[a] - 1 ? L->gd[a] - 1 : x;
    i[a] = (uint32_t)x;
    if (i[a] >= L->gd[a] - 1) i[a] = L->gd[a] > 1 ? L->gd[a] - 2 : 0;
    f[a] = L->gd[a] > 1 ? x - i[a] : 0;
  }
  const size_t sx = 1, sy = L->gd[0], sz = (size_t)L->gd[0] * L->gd[1];
  const float *t = L->T + i[2] * sz + i[1] * sy + i[0];
  const size_t ox = L->gd[0] > 1 ? sx : 0, oy = L->gd[1] > 1 ? sy : 0, oz = L->gd[2] > 1 ? sz : 0;
  const double c00 = t[0] + f[0] * (t[ox] - t[0]), c10 = t[oy] + f[0] * (t[oy + ox] - t[oy]);
  const double c01 = t[oz] + f[0] * (t[oz + ox] - t[oz]),
               c11 = t[oz + oy] + f[0] * (t[oz + oy + ox] - t[oz + oy]);
  const double c0 = c00 + f[1] * (c10 - c00), c1 = c01 + f[1] * (c11 - c01);
  return c0 + f[2] * (c1 - c0);
}
