/* bv_camera.c - the orbit camera and the camera basis. */
#define _GNU_SOURCE /* M_PI */
#include <math.h>

#include "bv_scene.h"

static void world_box(const bv_header *h, double lo[3], double hi[3]) {
  for (int a = 0; a < 3; a++) {
    lo[a] = h->origin[a] - 0.5 * h->spacing[a];
    hi[a] = h->origin[a] + ((double)h->dims[a] - 0.5) * h->spacing[a];
  }
}

void bv_camera_orbit(const bv_header *h, double az, double el, double dist, double fov, int ortho,
                     bv_camera *cam) {
  double lo[3], hi[3], c[3], r2 = 0;
  world_box(h, lo, hi);
  for (int a = 0; a < 3; a++) {
    c[a] = 0.5 * (lo[a] + hi[a]);
    r2 += 0.25 * (hi[a] - lo[a]) * (hi[a] - lo[a]);
  }
  double r = sqrt(r2);
  if (!(fov > 0 && fov < 179)) fov = 30;
  if (!(dist > 0)) dist = ortho ? 2 * r : r / sin(fov * M_PI / 360.0) * 1.02;
  double ar = az * M_PI / 180, er = el * M_PI / 180;
  double dir[3] = {cos(er) * cos(ar), cos(er) * sin(ar), sin(er)}, up[3] = {0, 0, 1};
  if (fabs(cos(er)) < 1e-9) { /* looking straight down or up: +y is up on screen */
    up[1] = 1;
    up[2] = 0;
  }
  cam->mirror = 0;
  if (h->flags & BV_HDR_DIRECTION) { /* world directions into the index frame: D^T v */
    bv_direction_to_index(h->direction, dir);
    bv_direction_to_index(h->direction, up);
    cam->mirror = bv_direction_det(h->direction) < 0;
  }
  for (int a = 0; a < 3; a++) {
    cam->eye[a] = c[a] + dist * dir[a];
    cam->target[a] = c[a];
    cam->up[a] = up[a];
  }
  cam->fov_deg = fov;
  cam->ortho = ortho;
  cam->ortho_height = 2 * r * 1.02;
}

void bv_camera_basis(const bv_camera *cam, double fwd[3], double right[3], double up[3]) {
  double n = 0;
  for (int a = 0; a < 3; a++) {
    fwd[a] = cam->target[a] - cam->eye[a];
    n += fwd[a] * fwd[a];
  }
  n = sqrt(n);
  for (int a = 0; a < 3; a++) fwd[a] /= n;
  right[0] = fwd[1] * cam->up[2] - fwd[2] * cam->up[1];
  right[1] = fwd[2] * cam->up[0] - fwd[0] * cam->up[2];
  right[2] = fwd[0] * cam->up[1] - fwd[1] * cam->up[0];
  n = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
  if (n < 1e-12) { /* up parallel to the view: pick any perpendicular */
    double alt[3] = {fabs(fwd[0]) < 0.9 ? 1 : 0, fabs(fwd[0]) < 0.9 ? 0 : 1, 0};
    right[0] = fwd[1] * alt[2] - fwd[2] * alt[1];
    right[1] = fwd[2] * alt[0] - fwd[0] * alt[2];
    right[2] = fwd[0] * alt[1] - fwd[1] * alt[0];
    n = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
  }
  for (int a = 0; a < 3; a++) right[a] /= n;
  up[0] = right[1] * fwd[2] - right[2] * fwd[1];
  up[1] = right[2] * fwd[0] - right[0] * fwd[2];
  up[2] = right[0] * fwd[1] - right[1] * fwd[0];
  if (cam->mirror)
    for (int a = 0; a < 3; a++) right[a] = -right[a];
}

void bv_scene_doc_camera(const bv_scene_doc *doc, const bv_header *h, int i, bv_camera *cam) {
  bv_camera_orbit(h, doc->azimuth + i * doc->rotate, doc->elevation, doc->distance, doc->fov,
                  doc->ortho, cam);
  if (doc->pan[0] == 0 && doc->pan[1] == 0) return;
  double f[3], r[3], u[3], n = 0, m = 0;
  for (int a = 0; a < 3; a++) f[a] = cam->target[a] - cam->eye[a];
  r[0] = f[1] * cam->up[2] - f[2] * cam->up[1]; /* right = forward x up */
  r[1] = f[2] * cam->up[0] - f[0] * cam->up[2];
  r[2] = f[0] * cam->up[1] - f[1] * cam->up[0];
  for (int a = 0; a < 3; a++) n += r[a] * r[a];
  n = sqrt(n);
  for (int a = 0; a < 3; a++) r[a] /= cam->mirror ? -n : n;
  u[0] = r[1] * f[2] - r[2] * f[1]; /* screen up = right x forward */
  u[1] = r[2] * f[0] - r[0] * f[2];
  u[2] = r[0] * f[1] - r[1] * f[0];
  for (int a = 0; a < 3; a++) m += u[a] * u[a];
  m = sqrt(m);
  for (int a = 0; a < 3; a++) {
    const double dv = doc->pan[0] * r[a] + doc->pan[1] * u[a] / m;
    cam->eye[a] += dv;
    cam->target[a] += dv;
  }
}

static double dot3(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void unit3(double a[3]) {
  const double n = sqrt(dot3(a, a));
  for (int i = 0; i < 3; i++) a[i] /= n;
}

/* The slice's plane in world units: a point c on it, nearest the volume's
 * centre, and its axes u (along the image's rows) and v (down its columns). */
static void slice_plane(const bv_slice *sl, const bv_header *h, double c[3], double u[3],
                        double v[3]) {
  double mid[3], n[3];
  for (int a = 0; a < 3; a++)
    mid[a] = h->origin[a] + 0.5 * ((double)h->dims[a] - 1) * h->spacing[a];
  if (sl->axis >= 0) { /* the other two axes in order */
    const int a = sl->axis, au = a == 0 ? 1 : 0, av = a == 2 ? 1 : 2;
    for (int i = 0; i < 3; i++) c[i] = mid[i], u[i] = i == au, v[i] = i == av;
    c[a] = sl->world ? sl->pos : h->origin[a] + sl->pos * h->spacing[a];
    return;
  }
  /* n . p = d in voxels: (n / spacing) . w = d + (n / spacing) . origin in world */
  double dw = sl->plane[3];
  for (int a = 0; a < 3; a++) {
    n[a] = sl->plane[a] / h->spacing[a];
    dw += n[a] * h->origin[a];
  }
  const double nn = dot3(n, n), t = (dw - dot3(n, mid)) / nn;
  for (int a = 0; a < 3; a++) c[a] = mid[a] + t * n[a];
  unit3(n);
  const double ref[3] = {fabs(n[0]) < 0.9 ? 1 : 0, fabs(n[0]) < 0.9 ? 0 : 1, 0};
  const double k = dot3(ref, n); /* world x (or y) projected onto the plane */
  for (int a = 0; a < 3; a++) u[a] = ref[a] - k * n[a];
  unit3(u);
  v[0] = n[1] * u[2] - n[2] * u[1];
  v[1] = n[2] * u[0] - n[0] * u[2];
  v[2] = n[0] * u[1] - n[1] * u[0];
}

void bv_scene_doc_slice_view(const bv_scene_doc *doc, const bv_header *h, bv_slice_view *view) {
  const bv_slice *sl = &doc->sc.slice;
  double c[3], u[3], v[3], lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
  slice_plane(sl, h, c, u, v);
  for (int k = 0; k < 8; k++) { /* the volume's box seen along the plane's axes */
    double q[3];
    for (int a = 0; a < 3; a++)
      q[a] = h->origin[a] + ((k >> a & 1) ? (double)h->dims[a] - 0.5 : -0.5) * h->spacing[a] - c[a];
    lo[0] = fmin(lo[0], dot3(q, u)), hi[0] = fmax(hi[0], dot3(q, u));
    lo[1] = fmin(lo[1], dot3(q, v)), hi[1] = fmax(hi[1], dot3(q, v));
  }
  const double W = doc->sc.width, H = doc->sc.height, zoom = sl->zoom > 0 ? sl->zoom : 1;
  const double ps = fmax((hi[0] - lo[0]) / W, (hi[1] - lo[1]) / H) / zoom;
  const double cu = 0.5 * (lo[0] + hi[0]) + doc->pan[0], cv = 0.5 * (lo[1] + hi[1]) - doc->pan[1];
  for (int a = 0; a < 3; a++) {
    const double w0 =
        c[a] + (cu + (0.5 - 0.5 * W) * ps) * u[a] + (cv + (0.5 - 0.5 * H) * ps) * v[a];
    view->o[a] = (w0 - h->origin[a]) / h->spacing[a];
    view->du[a] = ps * u[a] / h->spacing[a];
    view->dv[a] = ps * v[a] / h->spacing[a];
  }
  view->pixel = ps;
}
