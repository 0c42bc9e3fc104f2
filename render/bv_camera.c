/* bv_camera.c - the orbit camera and the camera basis. */
#define _GNU_SOURCE /* M_PI */
#include <math.h>

#include "bv_render_internal.h"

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

void bv__camera_basis(const bv_camera *cam, double fwd[3], double right[3], double up[3]) {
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

