/* bv_cells.c - cells and leaps: per-brick value ranges of 4x4x4
 * cells and of fine cells, and the distances the wide kernels leap by. */
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include <xxhash.h>

#include "bv_cells.h"
#include "bv_keep.h"
#include "bv_tf_table.h"

#define MAX_EDGE (128 + 4) /* the largest brick edge with its ghosts */

/* Cells: each brick is cut into 4x4x4 cells of G = B/4 voxels a side, so
 * that the wide kernels can leap over the part of a brick the transfer
 * function makes invisible. Cell c along an axis holds the samples at local
 * positions [1.5 + G c, 1.5 + G (c + 1)); their trilinear support is voxels
 * 1 + G c .. 2 + G (c + 1), and the range kept is over G c .. G (c + 1) + 3,
 * one voxel more each side, so a leap that rounds a hair past a cell's face
 * still lands on what the range covers. Values as uint16 (i16 offset by
 * 32768). The ranges come from blocks of 4x4x4 voxels (G is a multiple of
 * 4 and E = B + 4): cell c spans blocks G c / 4 .. G (c + 1) / 4 on each
 * axis, exactly its voxels. */
/* The range over blocks x0 .. x0 + n (and the same in y, z) of the N^3
 * block ranges lo, hi: out[0] the minimum, out[1] the maximum. */
static void blocks_range(const uint16_t *lo, const uint16_t *hi, uint32_t N, uint32_t x0,
                         uint32_t y0, uint32_t z0, uint32_t n, uint16_t out[2]) {
  uint16_t mn = UINT16_MAX, mx = 0;
  for (uint32_t z = z0; z <= z0 + n; z++)
    for (uint32_t y = y0; y <= y0 + n; y++)
      for (uint32_t x = x0; x <= x0 + n; x++) {
        const size_t q = ((size_t)z * N + y) * N + x;
        mn = lo[q] < mn ? lo[q] : mn;
        mx = hi[q] > mx ? hi[q] : mx;
      }
  out[0] = mn;
  out[1] = mx;
}

/* The 4x4x4-voxel block ranges in two steps that vectorize: per row of
 * blocks, the elementwise range of its 16 voxel rows (4 rows of 4
 * slices), then each block's 4 columns of it. */
#define DEFINE_CELLS(NAME, T, OFF)                                                                 \
  static int NAME(const void *vb, uint32_t E, uint32_t B, uint16_t out[64][2], uint16_t *fine) {   \
    const T *b = (const T *)vb;                                                                    \
    const uint32_t G = B / 4, N = E / 4; /* blocks per axis */                                     \
    uint16_t *lo = malloc(sizeof *lo * 2 * N * N * N), *hi = lo + N * N * N;                       \
    T rmn[MAX_EDGE], rmx[MAX_EDGE];                                                                \
    if (lo == NULL) return -1;                                                                     \
    for (uint32_t kb = 0; kb < N; kb++)                                                            \
      for (uint32_t jb = 0; jb < N; jb++) {                                                        \
        const T *r0 = b + ((size_t)(4 * kb) * E + 4 * jb) * E;                                     \
        for (uint32_t i = 0; i < E; i++) rmn[i] = rmx[i] = r0[i];                                  \
        for (uint32_t k = 0; k < 4; k++)                                                           \
          for (uint32_t j = 0; j < 4; j++) {                                                       \
            const T *row = b + ((size_t)(4 * kb + k) * E + 4 * jb + j) * E;                        \
            for (uint32_t i = 0; i < E; i++) {                                                     \
              rmn[i] = row[i] < rmn[i] ? row[i] : rmn[i];                                          \
              rmx[i] = row[i] > rmx[i] ? row[i] : rmx[i];                                          \
            }                                                                                      \
          }                                                                                        \
        uint16_t *l = lo + ((size_t)kb * N + jb) * N, *h = hi + (l - lo);                          \
        for (uint32_t bx = 0; bx < N; bx++) {                                                      \
          T mn = rmn[4 * bx], mx = rmx[4 * bx];                                                    \
          for (uint32_t i = 4 * bx + 1; i < 4 * bx + 4; i++) {                                     \
            mn = rmn[i] < mn ? rmn[i] : mn;                                                        \
            mx = rmx[i] > mx ? rmx[i] : mx;                                                        \
          }                                                                                        \
          l[bx] = (uint16_t)((int32_t)mn + (OFF));                                                 \
          h[bx] = (uint16_t)((int32_t)mx + (OFF));                                                 \
        }                                                                                          \
      }                                                                                            \
    const uint32_t g = G / 4;                                                                      \
    for (uint32_t cz = 0; cz < 4; cz++)                                                            \
      for (uint32_t cy = 0; cy < 4; cy++)                                                          \
        for (uint32_t cx = 0; cx < 4; cx++)                                                        \
          blocks_range(lo, hi, N, g *cx, g *cy, g *cz, g, out[cx + 4 * cy + 16 * cz]);             \
    /* Fine cell c (4 voxels a side, K = B / 4 per axis): voxels 4c .. 4c + 7,                     \
     * blocks c and c + 1 on each axis. */                                                         \
    const uint32_t K = B / 4;                                                                      \
    for (uint32_t cz = 0; fine != NULL && cz < K; cz++)                                            \
      for (uint32_t cy = 0; cy < K; cy++)                                                          \
        for (uint32_t cx = 0; cx < K; cx++)                                                        \
          blocks_range(lo, hi, N, cx, cy, cz, 1, fine + 2 * (((size_t)cz * K + cy) * K + cx));     \
    free(lo);                                                                                      \
    return 0;                                                                                      \
  }
DEFINE_CELLS(cells_u8, uint8_t, 0)
DEFINE_CELLS(cells_u16, uint16_t, 0)
DEFINE_CELLS(cells_i16, int16_t, 32768)

/* Whether a cell whose value keys (uint16, i16 offset by 32768) span
 * [lo, hi] may show something: range_visible, by two table lookups for u8. */
static inline int cell_visible(const frame *fr, uint16_t lo, uint16_t hi) {
  if (fr->vox.type == BV_TYPE_U8) return fr->tf.key_hi[hi] > fr->tf.key_lo[lo];
  const double off = fr->vox.type == BV_TYPE_I16 ? -32768.0 : 0.0;
  return bv__range_visible(fr, lo + off, hi + off);
}

/* Bit c set: cell c of brick id may show something. The cell ranges are
 * made on the brick's first use and kept; a thread that finds another one
 * making them (or no memory to make them) samples the brick whole. */
uint64_t bv__brick_cells(const frame *fr, uint64_t id, const void *data) {
  if (fr->cells.cell_rng == NULL) return ~0ull;
  _Atomic uint8_t *st = &fr->cells.cell_state[id];
  uint8_t state = atomic_load_explicit(st, memory_order_acquire);
  if (state != 2) {
    uint8_t zero = 0;
    if (state != 0 || !atomic_compare_exchange_strong(st, &zero, 1)) return ~0ull;
    int rc;
    uint16_t *fine = fr->cells.fine_rng ? fr->cells.fine_rng + 2 * (size_t)id * fr->cells.K *
                                                                   fr->cells.K * fr->cells.K
                                        : NULL;
    switch (fr->vox.type) {
    case BV_TYPE_U8: rc = cells_u8(data, fr->vox.E, fr->vox.B, fr->cells.cell_rng[id], fine); break;
    case BV_TYPE_U16:
      rc = cells_u16(data, fr->vox.E, fr->vox.B, fr->cells.cell_rng[id], fine);
      break;
    default: rc = cells_i16(data, fr->vox.E, fr->vox.B, fr->cells.cell_rng[id], fine); break;
    }
    atomic_store_explicit(st, rc == 0 ? 2 : 0, memory_order_release); /* 0: try again later */
    if (rc != 0) return ~0ull;
  }
  uint64_t m = 0;
  for (int c = 0; c < 64; c++)
    if (cell_visible(fr, fr->cells.cell_rng[id][c][0], fr->cells.cell_rng[id][c][1]))
      m |= 1ull << c;
  return m;
}

/* Chessboard distance transform of a K^3 grid of bytes (0: a cell that may
 * show something, 255: dark; K <= 32) in two raster passes over the 3x3x3
 * half neighbourhoods: each dark cell gets its distance in cells to the
 * nearest 0 (cells outside the grid impose nothing), at most 255. The grid
 * sits in a border of 255s, which impose nothing either, so no position
 * needs a bounds test; per row, the 12 neighbours in the rows already done
 * are taken at once (minimum of the four rows, then of three columns), and
 * only the row's own previous cell in sequence. */
static inline uint8_t inc_sat(uint8_t v) { return v == 255 ? 255 : (uint8_t)(v + 1); }
static inline uint8_t min8(uint8_t a, uint8_t b) { return a < b ? a : b; }
static void chess_distance(uint8_t *d, uint32_t K) {
  enum { PMAX = 32 + 2 };
  uint8_t g[PMAX * PMAX * PMAX], m4[PMAX], t[PMAX];
  const size_t P = K + 2, S = P * P;
  memset(g, 255, P * S);
  for (uint32_t z = 0; z < K; z++)
    for (uint32_t y = 0; y < K; y++)
      memcpy(g + (z + 1) * S + (y + 1) * P + 1, d + ((size_t)z * K + y) * K, K);
  for (int s = 1; s >= -1; s -= 2)
    for (uint32_t i = 0; i < K; i++)
      for (uint32_t j = 0; j < K; j++) {
        const size_t z = s > 0 ? i + 1 : K - i, y = s > 0 ? j + 1 : K - j;
        uint8_t *row = g + z * S + y * P;
        /* the plane behind (three rows) and the row behind in this plane */
        const uint8_t *p0 = row - s * (ptrdiff_t)S - P, *p1 = p0 + P, *p2 = p1 + P,
                      *q = row - s * (ptrdiff_t)P;
        for (uint32_t x = 0; x < P; x++) m4[x] = min8(min8(p0[x], p1[x]), min8(p2[x], q[x]));
        for (uint32_t x = 1; x <= K; x++) t[x] = inc_sat(min8(min8(m4[x - 1], m4[x]), m4[x + 1]));
        if (s > 0)
          for (uint32_t x = 1; x <= K; x++) row[x] = min8(row[x], min8(t[x], inc_sat(row[x - 1])));
        else
          for (uint32_t x = K; x >= 1; x--) row[x] = min8(row[x], min8(t[x], inc_sat(row[x + 1])));
      }
  for (uint32_t z = 0; z < K; z++)
    for (uint32_t y = 0; y < K; y++)
      memcpy(d + ((size_t)z * K + y) * K, g + (z + 1) * S + (y + 1) * P + 1, K);
}

/* The fine cells of brick id under this frame's transfer function, one byte
 * per cell (0: may show something; d > 0: every cell within d - 1 of it is
 * dark); NULL when there are no fine ranges for it yet, when another thread
 * is making the bytes, or when too few fine cells are dark to be worth
 * testing. Made once per brick and serial (a brick is held by many tiles,
 * and a rotation keeps its transfer function), with the verdict in the tag;
 * call after brick_cells. */
const uint8_t *bv__brick_fine(const frame *fr, uint64_t id) {
  if (fr->cells.fine_rng == NULL ||
      atomic_load_explicit(&fr->cells.cell_state[id], memory_order_acquire) != 2)
    return NULL;
  const size_t n = (size_t)fr->cells.K * fr->cells.K * fr->cells.K;
  uint8_t *dark = fr->cells.fine_dark + id * n;
  const uint32_t mine = fr->cells.serial << 2;
  uint32_t tag = atomic_load_explicit(&fr->cells.fine_tag[id], memory_order_acquire);
  if ((tag & ~3u) != mine || (tag & 3) == 1) {
    if ((tag & ~3u) == mine ||
        !atomic_compare_exchange_strong(&fr->cells.fine_tag[id], &tag, mine | 1))
      return NULL; /* another thread is making them */
    const uint16_t *rg = fr->cells.fine_rng + 2 * (size_t)id * n;
    size_t nd = 0;
    for (size_t c = 0; c < n; c++) {
      dark[c] = cell_visible(fr, rg[2 * c], rg[2 * c + 1]) ? 0 : 0xff;
      nd += dark[c] & 1;
    }
    if (4 * nd > n) chess_distance(dark, fr->cells.K);
    /* Testing the fine cells costs every sample of the brick a little; below
     * a quarter of them dark that cost more than the leaps saved (measured:
     * a dense Marschner-Lobb volume stays as fast, the chest CT gains). */
    tag = mine | (4 * nd > n ? 3 : 2);
    atomic_store_explicit(&fr->cells.fine_tag[id], tag, memory_order_release);
  }
  return (tag & 3) == 3 ? dark : NULL;
}

/* The cell ranges live in memory the renderer keeps with the store: made
 * once per brick, whatever the frame. Without the memory, no leaps. */
void bv__cells_setup(frame *fr) {
  const uint64_t nb = fr->lod.ntotal;
  const size_t head = (nb + 63) / 64 * 64;
  const size_t coarse = nb * sizeof *fr->cells.cell_rng;
  /* Fine cells of 4 voxels for bricks of 32 and more (of 16 they would be
   * the 4x4x4 cells again), while their ranges and bits take at most
   * 256 MiB (5 bytes per 64 voxels: a 1024^3 volume needs 80 MiB). */
  fr->cells.K = fr->vox.B / 4;
  for (fr->cells.lgK = 0; (1u << fr->cells.lgK) < fr->cells.K; fr->cells.lgK++) {}
  const size_t nf = (size_t)fr->cells.K * fr->cells.K * fr->cells.K, per = 5 * nf + 4;
  const size_t fine = fr->vox.B >= 32 && nb <= (256u << 20) / per ? nb * per : 0;
  unsigned char *p = bv__keep_scratch(fr->keep, head + coarse + fine);
  if (p == NULL && fine > 0) {
    p = bv__keep_scratch(fr->keep, head + coarse);
  } else if (p != NULL && fine > 0) {
    unsigned char *q = p + head + coarse;
    fr->cells.fine_rng = (uint16_t *)(void *)q;
    fr->cells.fine_dark = q + nb * 4 * nf;
    fr->cells.fine_tag = (_Atomic uint32_t *)(void *)(q + nb * 5 * nf);
  }
  if (p != NULL) {
    fr->cells.cell_state = (_Atomic uint8_t *)(void *)p;
    fr->cells.cell_rng = (uint16_t(*)[64][2])(void *)(p + head);
  }
}

/* For u8, range visibility split into its two ends (cell_visible); the fine
 * cells' serial. Their bytes depend on which value ranges the transfer
 * function hides, and are kept while that stays the same: consecutive
 * frames whose table (its non-zero opacities and value range) hashes alike
 * share a serial, any other frame gets a new one (1 .. 2^30 - 1; tags start
 * at 0). */
void bv__cells_prepare(frame *fr) {
  if (fr->cells.cell_rng != NULL && fr->vox.type == BV_TYPE_U8)
    for (int v = 0; v < 256; v++) {
      fr->tf.key_lo[v] = fr->tf.nzc[tf_lo_entry(fr, v)];
      fr->tf.key_hi[v] = fr->tf.nzc[tf_hi_entry(fr, v) + 1];
    }
  if (fr->cells.fine_rng == NULL) return;
  fr_keep *k = fr->keep;
  const double range[3] = {fr->tf.tlo, fr->tf.tscale, (double)fr->vox.type};
  const uint64_t key =
      XXH3_64bits_withSeed(fr->tf.nzc, sizeof fr->tf.nzc, XXH3_64bits(range, sizeof range));
  if (k->serial == 0 || key != k->serial_key) {
    k->serial = k->serial % 0x3fffffffu + 1;
    k->serial_key = key;
  }
  fr->cells.serial = k->serial;
}
