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
  double dir[3] = {cos(er) * cos(ar), cos(er) * sin(ar), sin(er)};
  for (int a = 0; a < 3; a++) {
    cam->eye[a] = c[a] + dist * dir[a];
    cam->target[a] = c[a];
  }
  cam->up[0] = 0;
  cam->up[1] = 0;
  cam->up[2] = 1;
  if (fabs(cos(er)) < 1e-9) { /* looking straight down or up: +y is up on screen */
    cam->up[1] = 1;
    cam->up[2] = 0;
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
  for (int a = 0; a < 3; a++) r[a] /= n;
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
