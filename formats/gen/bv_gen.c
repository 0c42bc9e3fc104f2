/* bv_gen.c - synthetic volumes. The shapes are evaluated with per-axis or
 * per-slice tables so that a 1024^3 volume takes seconds, not minutes. */
#include "bv_gen.h"

#include <math.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#include <stdlib.h>
#include <string.h>

#define NBLOBS 8

struct bv_gen {
  bv_gen_shape shape;
  uint64_t dims[3];
  bv_type type;
  double value;
  double *ax[3]; /* normalised coordinate of each index, per axis */
  float *radial; /* marschner-lobb: alpha (1 + rho_r) term per (x, y) */
  double bc[NBLOBS][3], bs[NBLOBS], ba[NBLOBS];
  double *bt[NBLOBS][3]; /* blobs: per-axis Gaussian factors */
  int marker;            /* a series' step: the moving cone at mc */
  double mc[3];
};

static const double MARK_R = 0.2;

void bv_gen_set_step(bv_gen *g, uint32_t t, uint32_t T) {
  g->marker = T > 1;
  g->mc[0] = T > 1 ? -0.7 + 1.4 * t / (T - 1) : 0;
  g->mc[1] = g->mc[2] = 0.1;
}

/* The marker over slices [z0, z0 + nz) already filled with the shape. */
static void store(const bv_gen *g, void *dst, uint64_t i, double f);
static void add_marker(const bv_gen *g, uint64_t z0, uint64_t nz, void *dst) {
  const uint64_t nx = g->dims[0], ny = g->dims[1];
  for (uint64_t k = 0; k < nz; k++) {
    const double pz = g->ax[2][z0 + k] - g->mc[2];
    if (fabs(pz) >= MARK_R) continue;
    for (uint64_t j = 0; j < ny; j++) {
      const double py = g->ax[1][j] - g->mc[1];
      if (fabs(py) >= MARK_R) continue;
      for (uint64_t i = 0; i < nx; i++) {
        const double px = g->ax[0][i] - g->mc[0];
        const double m = 1.0 - sqrt(px * px + py * py + pz * pz) / MARK_R;
        if (m <= 0) continue;
        const double f = bv_gen_eval(g, g->ax[0][i], g->ax[1][j], g->ax[2][z0 + k]);
        if (m > f) store(g, dst, (k * ny + j) * nx + i, m);
      }
    }
  }
}

static const char *const shape_names[] = {"marschner-lobb", "sphere", "blobs", "ramp", "constant"};

int bv_gen_shape_parse(const char *s, bv_gen_shape *shape) {
  for (int i = 0; i < 5; i++)
    if (strcmp(s, shape_names[i]) == 0) {
      *shape = (bv_gen_shape)i;
      return 0;
    }
  return BV_EINVAL;
}

const char *bv_gen_shape_name(bv_gen_shape shape) {
  return (unsigned)shape < 5 ? shape_names[shape] : "?";
}

static uint64_t splitmix(uint64_t *s) {
  uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
static double uniform(uint64_t *s, double lo, double hi) {
  return lo + (hi - lo) * (double)(splitmix(s) >> 11) * 0x1.0p-53;
}

static const double ML_FM = 6.0, ML_ALPHA = 0.25;

static double ml_radial(double r) { return cos(2.0 * M_PI * ML_FM * cos(M_PI * r / 2.0)); }

double bv_gen_eval(const bv_gen *g, double x, double y, double z) {
  switch (g->shape) {
  case BV_GEN_MARSCHNER_LOBB:
    return (1.0 - sin(M_PI * z / 2.0) + ML_ALPHA * (1.0 + ml_radial(sqrt(x * x + y * y)))) /
           (2.0 * (1.0 + ML_ALPHA));
  case BV_GEN_SPHERE: {
    double v = 1.0 - sqrt(x * x + y * y + z * z);
    return v < 0 ? 0 : v;
  }
  case BV_GEN_BLOBS: {
    double v = 0;
    for (int b = 0; b < NBLOBS; b++) {
      double dx = x - g->bc[b][0], dy = y - g->bc[b][1], dz = z - g->bc[b][2];
      v += g->ba[b] * exp(-(dx * dx + dy * dy + dz * dz) / (2 * g->bs[b] * g->bs[b]));
    }
    v = v > 1 ? 1 : v;
    return v < 1.0 / 512 ? 0 : v;
  }
  case BV_GEN_RAMP: return (x + 1.0) / 2.0;
  default: return g->value;
  }
}

void bv_gen_free(bv_gen *g) {
  if (g == NULL) return;
  for (int a = 0; a < 3; a++) free(g->ax[a]);
  free(g->radial);
  for (int b = 0; b < NBLOBS; b++)
    for (int a = 0; a < 3; a++) free(g->bt[b][a]);
  free(g);
}

int bv_gen_new(bv_gen_shape shape, const uint64_t dims[3], bv_type type, double value,
               uint64_t seed, bv_gen **out, bv_diag *d) {
  *out = NULL;
  if (bv_type_size(type) == 0) return bv_diag_set(d, BV_EINVAL, "unknown voxel type");
  if (shape == BV_GEN_CONSTANT) {
    double lo = type == BV_TYPE_U8    ? 0
                : type == BV_TYPE_U16 ? 0
                : type == BV_TYPE_I16 ? -32768
                                      : -3.4e38;
    double hi = type == BV_TYPE_U8    ? 255
                : type == BV_TYPE_U16 ? 65535
                : type == BV_TYPE_I16 ? 32767
                                      : 3.4e38;
    if (!(value >= lo && value <= hi) || (type != BV_TYPE_F32 && value != floor(value)))
      return bv_diag_set(d, BV_ERANGE, "--value %g does not fit type %s", value,
                         bv_type_name(type));
  }
  bv_gen *g = calloc(1, sizeof *g);
  if (g == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  g->shape = shape;
  memcpy(g->dims, dims, sizeof g->dims);
  g->type = type;
  g->value = value;
  for (int a = 0; a < 3; a++) {
    g->ax[a] = malloc(sizeof(double) * dims[a]);
    if (g->ax[a] == NULL) goto oom;
    for (uint64_t i = 0; i < dims[a]; i++)
      g->ax[a][i] = dims[a] > 1 ? -1.0 + 2.0 * (double)i / (double)(dims[a] - 1) : 0.0;
  }
  if (shape == BV_GEN_MARSCHNER_LOBB) {
    g->radial = malloc(sizeof(float) * dims[0] * dims[1]);
    if (g->radial == NULL) goto oom;
    for (uint64_t j = 0; j < dims[1]; j++)
      for (uint64_t i = 0; i < dims[0]; i++) {
        double x = g->ax[0][i], y = g->ax[1][j];
        g->radial[j * dims[0] + i] = (float)(ML_ALPHA * (1.0 + ml_radial(sqrt(x * x + y * y))));
      }
  }
  if (shape == BV_GEN_BLOBS) {
    uint64_t s = seed;
    for (int b = 0; b < NBLOBS; b++) {
      for (int a = 0; a < 3; a++) g->bc[b][a] = uniform(&s, -0.7, 0.7);
      g->bs[b] = uniform(&s, 0.06, 0.15);
      g->ba[b] = uniform(&s, 0.5, 1.0);
      for (int a = 0; a < 3; a++) {
        g->bt[b][a] = malloc(sizeof(double) * dims[a]);
        if (g->bt[b][a] == NULL) goto oom;
        for (uint64_t i = 0; i < dims[a]; i++) {
          double t = g->ax[a][i] - g->bc[b][a];
          g->bt[b][a][i] = exp(-t * t / (2 * g->bs[b] * g->bs[b]));
        }
      }
    }
  }
  *out = g;
  return 0;
oom:
  bv_gen_free(g);
  return bv_diag_set(d, BV_ENOMEM, "out of memory");
}

static void store(const bv_gen *g, void *dst, uint64_t i, double f) {
  switch (g->type) {
  case BV_TYPE_U8: ((uint8_t *)dst)[i] = (uint8_t)lrint(f * 255.0); break;
  case BV_TYPE_U16: ((uint16_t *)dst)[i] = (uint16_t)lrint(f * 65535.0); break;
  case BV_TYPE_I16: ((int16_t *)dst)[i] = (int16_t)(lrint(f * 65535.0) - 32768); break;
  default: ((float *)dst)[i] = (float)f; break;
  }
}

int bv_gen_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  bv_gen *g = ctx;
  const uint64_t nx = g->dims[0], ny = g->dims[1];
  if (z0 > g->dims[2] || nz > g->dims[2] - z0)
    return bv_diag_set(d, BV_EINVAL, "generator: slices out of range");
  if (g->shape == BV_GEN_CONSTANT) {
    for (uint64_t i = 0; i < nx * ny * nz; i++) {
      switch (g->type) {
      case BV_TYPE_U8: ((uint8_t *)dst)[i] = (uint8_t)g->value; break;
      case BV_TYPE_U16: ((uint16_t *)dst)[i] = (uint16_t)g->value; break;
      case BV_TYPE_I16: ((int16_t *)dst)[i] = (int16_t)g->value; break;
      default: ((float *)dst)[i] = (float)g->value; break;
      }
    }
    return 0;
  }
  for (uint64_t k = 0; k < nz; k++) {
    const uint64_t z = z0 + k, base = k * nx * ny;
    const double pz = g->ax[2][z];
    switch (g->shape) {
    case BV_GEN_MARSCHNER_LOBB: {
      double zt = 1.0 - sin(M_PI * pz / 2.0), norm = 1.0 / (2.0 * (1.0 + ML_ALPHA));
      for (uint64_t i = 0; i < nx * ny; i++) store(g, dst, base + i, (zt + g->radial[i]) * norm);
      break;
    }
    case BV_GEN_SPHERE:
      for (uint64_t j = 0; j < ny; j++)
        for (uint64_t i = 0; i < nx; i++) {
          double x = g->ax[0][i], y = g->ax[1][j];
          double v = 1.0 - sqrt(x * x + y * y + pz * pz);
          store(g, dst, base + j * nx + i, v < 0 ? 0 : v);
        }
      break;
    case BV_GEN_BLOBS: {
      double wz[NBLOBS];
      for (int b = 0; b < NBLOBS; b++) wz[b] = g->ba[b] * g->bt[b][2][z];
      for (uint64_t j = 0; j < ny; j++) {
        double wyz[NBLOBS];
        int live[NBLOBS], nl = 0;
        for (int b = 0; b < NBLOBS; b++) {
          wyz[b] = wz[b] * g->bt[b][1][j];
          if (wyz[b] > 1e-12) live[nl++] = b;
        }
        for (uint64_t i = 0; i < nx; i++) {
          double v = 0;
          for (int q = 0; q < nl; q++) v += wyz[live[q]] * g->bt[live[q]][0][i];
          v = v > 1 ? 1 : v;
          store(g, dst, base + j * nx + i, v < 1.0 / 512 ? 0 : v);
        }
      }
      break;
    }
    default: /* ramp */
      for (uint64_t j = 0; j < ny; j++)
        for (uint64_t i = 0; i < nx; i++)
          store(g, dst, base + j * nx + i, (g->ax[0][i] + 1.0) / 2.0);
      break;
    }
  }
  if (g->marker) add_marker(g, z0, nz, dst);
  return 0;
}
