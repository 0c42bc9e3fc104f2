/* bv_scene.h - what to render: the scene, its camera, and every rule about
 * them in one place (defaults, quality presets, the names of modes and
 * filters, each field's type and range, and scene documents).
 *
 * A scene document is a JSON object of scene fields. The fields, with their
 * types, ranges, defaults, flags and who may set them, are the rows of one
 * table (bv_scene_fields.c; `brickrender --help` lists them). A "quality"
 * preset is applied before the other fields, so they override it. Unknown
 * fields, wrong types and values out of range are refused with a message
 * naming the field. Command-line flags set the same fields through the same
 * table, so a flag and a document field accept exactly the same values.
 */
#ifndef BV_SCENE_H
#define BV_SCENE_H

#include <stdint.h>
#include <stdio.h>

#include "bv_error.h"
#include "bv_file.h"
#include "bv_tf.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum bv_mode { BV_MODE_DVR = 0, BV_MODE_ISO = 1, BV_MODE_MIP = 2 } bv_mode;
/* Reconstruction filter. CUBIC is the Catmull-Rom spline (interpolating,
 * 4x4x4 voxels, within the two-voxel ghost shell). */
typedef enum bv_interp {
  BV_INTERP_NEAREST = 0,
  BV_INTERP_LINEAR = 1,
  BV_INTERP_CUBIC = 2
} bv_interp;
/* FLOAT: positions, interpolation (trilinear/nearest), the tabulated transfer
 * function and compositing in single precision, compositing in blocks so
 * long thin rays keep their digits. DOUBLE: everything in double and the
 * transfer function evaluated exactly at every sample. */
typedef enum bv_precision { BV_PRECISION_FLOAT = 0, BV_PRECISION_DOUBLE = 1 } bv_precision;
/* Which DVR kernel runs where the scene allows a wide one (u8/u16/i16,
 * linear filter, float precision): the widest the CPU has (16 lanes with
 * AVX-512, else 8 with AVX2), the 8-wide one even where AVX-512 is there,
 * or the scalar one only. The pictures agree bit for bit across the two
 * widths, and with the scalar kernel to float rounding. Names: "auto",
 * "avx2", "off". */
typedef enum bv_simd { BV_SIMD_SCALAR = 0, BV_SIMD_AUTO = 1, BV_SIMD_8 = 2 } bv_simd;

/* A continuous field sampled instead of the bricks (verification against an
 * analytic function): p in voxel coordinates. */
typedef double (*bv_field_fn)(void *ctx, const double p[3]);

typedef struct bv_camera {
  double eye[3], target[3], up[3]; /* world space */
  double fov_deg;                  /* vertical field of view (perspective) */
  int ortho;
  double ortho_height; /* world height of the view (orthographic) */
  /* The camera is in the volume's index frame (origin + spacing * i): a
   * volume with a direction matrix (BV_HDR_DIRECTION) turns the world's
   * camera into it; mirror: that matrix is a reflection, so the screen's
   * right is the other way round (bv_camera_basis). */
  int mirror;
} bv_camera;

/* Clipping (off unless asked): rays start and end at the region kept, and
 * bricks wholly outside it are neither sampled nor fetched; DVR, iso and
 * MIP alike. Voxel coordinates of level 0 (voxel i's centre at i), also
 * when a level of detail is rendered. */
#define BV_CLIP_PLANES 6
typedef struct bv_clip {
  int box;             /* the box below is set */
  double lo[3], hi[3]; /* keeps lo <= p <= hi */
  int nplanes;
  double plane[BV_CLIP_PLANES + 6][4]; /* keeps n . p <= d: (nx, ny, nz, d); the 6 more
                                        * are a world box's (bv__clip_world) */
  int world; /* box and planes in world coordinates (the file's frame), else level 0's voxels */
} bv_clip;

/* Shaded DVR (off unless asked): Blinn-Phong at every sample that adds
 * opacity, on the gradient from central differences (the paper's eqs. 5-7,
 * inside the ghost shell): colour (ambient + diffuse |n.l|) + specular
 * |n.h|^shininess, two-sided; l the light direction (world space, towards
 * the light) or, unless set, the viewer's (a headlight). Where the gradient
 * is zero the sample is lit as if it faced the light, without a highlight.
 * gradient_opacity scales opacity by min(1, |grad f| / (0.1 (vmax - vmin)))
 * per voxel, as Levoy's and VTK's gradient opacity do. Shaded frames run
 * the wide kernels (the scalar kernel in double precision without them). */
typedef struct bv_shading {
  int on;
  double ambient, diffuse, specular, shininess;
  int light_set;
  double light[3];
  int gradient_opacity;
} bv_shading;

/* Several iso-surfaces at once (iso mode; off unless asked: nisos 0 keeps
 * the single iso value): each with a colour (unset: the transfer
 * function's at its value) and an opacity, composited front to back in the
 * order the ray meets them, each hit refined by bisection. */
#define BV_ISOS 8
typedef struct bv_isosurface {
  double value, rgb[3], opacity;
  int rgb_set;
} bv_isosurface;

/* A slice instead of a 3-D view (off unless asked): a plane through the
 * volume, each pixel the value at its point (the scene's filter: nearest or
 * trilinear) at the level of detail whose voxel the pixel covers, shown in
 * grey through a window (centre, width) or in the transfer function's
 * colours. Axis-aligned planes ("slice": x=, y= or z= a position in voxels,
 * or world units with world) show the other two axes in order, the first
 * along the image's rows, the second down its columns (z=k is the array
 * vol[k] of a C-ordered volume); an oblique plane (n . p = d in level 0's
 * voxel coordinates) shows world x projected on it along the rows. The
 * image shows the plane's extent over the volume, zoom times larger, moved
 * by the scene's pan. */
typedef struct bv_slice {
  int on;
  int axis;        /* 0, 1, 2; -1: the oblique plane */
  double pos;      /* axis-aligned: the position as given */
  int world;       /* pos in world units (else voxels of level 0) */
  double plane[4]; /* oblique: nx, ny, nz, d */
  int window_set;
  double window[2]; /* centre, width: grey from centre - width / 2 to centre + width / 2 */
  double zoom;
} bv_slice;

typedef struct bv_scene {
  uint32_t width, height;
  bv_mode mode;
  bv_tf tf;
  double iso;
  double step; /* sample distance in voxels */
  bv_interp interp;
  double ert;           /* early ray termination opacity; 1 disables */
  uint32_t tile;        /* tile edge in pixels */
  int threads;          /* per rank; 0: one per CPU */
  int skip;             /* skip invisible bricks (1) or not (0) */
  int prefer_neighbors; /* take a free tile next to the previous one first (1) */
  bv_simd simd;
  int walk_tiles; /* find each tile's bricks by walking its rays through the grid, as
                   * with several ranks (1), or on one rank from the bricks' projected
                   * boxes (0, the default; the same picture) */
  bv_precision precision;
  double jitter;     /* 0..1: each ray's samples move by jitter * (u - 1/2) * step from the */
                     /* step midpoints, */
  uint64_t seed;     /* u in [0, 1) a hash of (seed, pixel): reproducible */
  bv_field_fn field; /* NULL: the bricks */
  void *field_ctx;
  bv_clip clip;
  bv_shading shade;
  int nisos;
  bv_isosurface isos[BV_ISOS];
  /* Adaptive steps (DVR, off unless asked): where a brick's value range
   * maps to low opacity, or little transparency is left, one sample stands
   * for a run of up to 8 steps (its opacity corrected exactly for the run's
   * length), chosen so that the run's opacity times the transparency left
   * stays at most adaptive_tolerance: no run can change a pixel by more. */
  int adaptive;
  double adaptive_tolerance;
  /* Shadows (DVR, off unless asked): light from the shading's direction
   * (towards the camera when unset) attenuated by the volume between each
   * sample and the light, from a transmittance grid made per frame; with
   * shading the diffuse and specular terms are attenuated, without it the
   * colour. */
  int shadows;
  /* The length opacity is per (world units; 0: the smallest voxel spacing of
   * the volume's level 0, also when a level of detail is rendered). */
  double opacity_unit;
  /* Levels of detail chosen per brick (a store opened with all_levels on a
   * file with levels): each brick is sampled at the coarsest level whose
   * voxel, projected at the brick's nearest point, spans at most lod_pixels
   * pixels (default 1; 0: level 0 throughout). */
  double lod_pixels;
  /* The time step rendered (0 for a store of one volume). */
  double time;
  /* Missing samples (a f32 store's NaN): transparent, or with nan_color_set
   * this colour and opacity per opacity unit (DVR). */
  int nan_color_set;
  double nan_color[4];
  bv_slice slice;
} bv_scene;

/* Defaults: 512x512 DVR, the "balanced" quality, tile 32, skip on; the
 * transfer function must still be set. */
void bv_scene_defaults(bv_scene *sc);

/* Sets step, interpolation, termination, precision and jitter from a named
 * preset: "fast", "balanced" or "exact" (README.md, "Speed against
 * accuracy", gives each one's measured error and time). Returns 0, or -1 for
 * an unknown name. */
int bv_scene_quality(bv_scene *sc, const char *name);

/* An orbit camera around the volume's world centre: azimuth about the z axis
 * from +x, elevation above the xy plane, both in degrees. distance <= 0 picks
 * the distance that frames the whole volume (its bounding sphere) at any
 * angle. */
void bv_camera_orbit(const bv_header *h, double azimuth, double elevation, double distance,
                     double fov_deg, int ortho, bv_camera *cam);
/* The world camera basis (forward, right, up; unit vectors) of cam. */
void bv_camera_basis(const bv_camera *cam, double fwd[3], double right[3], double up[3]);

/* Who sets a field: a scene file, the command line, a viewer over the
 * network. Each field says which of them may. */
enum { BV_FROM_FILE = 1, BV_FROM_CLI = 2, BV_FROM_NET = 4 };

/* A scene with its orbit camera, its run (frames turning by rotate degrees)
 * and the cache budget: what a scene document or the command line holds. */
typedef struct bv_scene_doc {
  bv_scene sc;
  double azimuth, elevation, distance, fov, rotate, cache_mb;
  double pan[2]; /* the orbit centre moved along the view's right and up (world) */
  int lod;       /* the level of detail the store serves, -1: auto, every level
                  * (a run's field, like cache_mb) */
  int ortho, frames;
  int iso_set, mode_set; /* the document set iso / mode */
  char tf_path[1024];    /* "tf" named a file ("" otherwise) */
  /* The viewer's layout: the 3-D view alone (BV_LAYOUT_3D) or beside three
   * slices (BV_LAYOUT_QUAD) across x, y and z through cursor (voxels of level
   * 0; the volume's centre unless cursor_set), each fitted to its view and
   * magnified by sc.slice.zoom, in sc.slice.window's grey or the transfer
   * function's colours. */
  int layout;
  double cursor[3];
  int cursor_set;
} bv_scene_doc;
enum { BV_LAYOUT_3D = 0, BV_LAYOUT_QUAD = 1 };

/* The defaults: bv_scene_defaults, azimuth 30, elevation 25, a distance
 * that frames the volume, fov 30, one frame, a 256 MiB cache. */
void bv_scene_doc_defaults(bv_scene_doc *doc);

/* Applies the JSON text to doc. name labels messages (a file name).
 * keep_preset: ignore the document's "quality" (a flag chose one). from:
 * BV_FROM_FILE (a scene file: "tf" may name a file, left in tf_path) or
 * BV_FROM_NET (a viewer: the fields it may set, "tf" only inline). */
int bv_scene_doc_parse(const char *json, const char *name, int keep_preset, unsigned from,
                       bv_scene_doc *doc, bv_diag *d);

/* The same for a parsed cJSON object (every number as parsed; what the
 * viewer applies a message's scene with). */
struct cJSON;
int bv_scene_doc_apply(const struct cJSON *obj, const char *name, int keep_preset, unsigned from,
                       bv_scene_doc *doc, bv_diag *d);

/* Sets field name from text, as a command-line flag gives it: a number for
 * numeric fields, a name for named ones, "true"/"false" for booleans, a
 * file name for "tf" (loaded at once), numbers separated by commas for
 * clip_box, and for clip_planes one more plane (nx,ny,nz,d). The same checks and effect as the
 * field in a document; errors read "LABEL TEXT: expected ..." (label: the
 * flag, e.g. "--width"). */
int bv_scene_doc_set(bv_scene_doc *doc, const char *name, const char *text, const char *label,
                     bv_diag *d);

/* The command line's scene flags, from the same table: flag i's name
 * (without "--"; NULL past the last) and whether it takes a value; setting
 * it (text: its value, ignored for flags that take none); and their --help
 * entries. */
int bv_scene_flag_count(void);
const char *bv_scene_flag_name(int i, int *takes_value);
int bv_scene_flag_apply(bv_scene_doc *doc, int i, const char *text, bv_diag *d);
void bv_scene_help(FILE *out);

/* What depends on the store, for fields nobody set: the transfer function
 * (bv_tf_default), iso mode for a level set, the iso value (0 for level
 * sets, else mid-range); and the fields checked against the store (time
 * against its steps). 0, or BV_EINVAL with d saying why. */
int bv_scene_doc_resolve(bv_scene_doc *doc, const bv_header *h, uint32_t steps, bv_diag *d);

/* The document as JSON text (malloc'ed; NULL when out of memory): every
 * field that shapes the picture, the transfer function inline, so that
 * bv_scene_doc_parse of it on the defaults gives the same picture. Not the
 * run's own fields (threads, frames, rotate, cache_mb). */
char *bv_scene_doc_json(const bv_scene_doc *doc);

/* Where a slice's pixels lie: pixel (i, j)'s centre at o + i du + j dv in
 * level 0's voxel coordinates (bv_camera.c). */
typedef struct bv_slice_view {
  double o[3], du[3], dv[3];
  double pixel; /* a pixel's size in world units */
} bv_slice_view;
void bv_scene_doc_slice_view(const bv_scene_doc *doc, const bv_header *h, bv_slice_view *v);

/* The camera of frame i of the run (bv_camera.c). */
void bv_scene_doc_camera(const bv_scene_doc *doc, const bv_header *h, int i, bv_camera *cam);

/* Checks value v for the numeric scene field name against the same type and
 * range a document gets: 0, or BV_EINVAL with d saying what is expected,
 * e.g. "expected [1, 16384]". */
int bv_scene_field_check(const char *name, double v, bv_diag *d);

/* Names to enums: 0, or -1 for an unknown name. */
int bv_mode_parse(const char *s, bv_mode *m);
int bv_interp_parse(const char *s, bv_interp *i);
int bv_precision_parse(const char *s, bv_precision *p);

#ifdef __cplusplus
}
#endif

#endif
