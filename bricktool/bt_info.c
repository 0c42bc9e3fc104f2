/* bt_info.c - bricktool info: what a brick file, or a volume to build, holds. */
#define _GNU_SOURCE
#include <cjson/cJSON.h>
#include <getopt.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bt.h"
#include "bv_codec.h"
#include "bv_file.h"
#include "bv_format.h"
#include "bv_source.h"

/* A brick file by its magic, or a name ending in .bv (whose open then says
 * what is wrong with it). */
static int is_brick_file(const char *path) {
  unsigned char head[8];
  FILE *fp = fopen(path, "rb");
  size_t n = fp ? fread(head, 1, sizeof head, fp) : 0;
  if (fp) fclose(fp);
  size_t len = strlen(path);
  return (n == 8 && memcmp(head, "BRICKVOL", 8) == 0) ||
         (len > 3 && !strcmp(path + len - 3, ".bv")) || (fp == NULL && !strpbrk(path, "*?[,:"));
}

/* What a volume file holds before it is built. */
static int info_source(const char *path, const char *series, int json) {
  bv_diag d = {0};
  bv_source *src;
  bv_source_opts so;
  memset(&so, 0, sizeof so);
  so.series = series;
  if (import_load(path, &d) != 0 || imp.open(path, &so, &src, &d) != 0) return fail("%s", d.msg);
  const bv_source_info *i = imp.info(src);
  if (json) {
    cJSON *o = cJSON_CreateObject(), *a;
    cJSON_AddStringToObject(o, "file", path);
    cJSON_AddStringToObject(o, "format", i->format);
    a = cJSON_AddArrayToObject(o, "dims");
    for (int k = 0; k < 3; k++) cJSON_AddItemToArray(a, cJSON_CreateNumber((double)i->dims[k]));
    cJSON_AddStringToObject(o, "type", bv_type_name(i->type));
    cJSON_AddStringToObject(o, "file_type", i->file_type);
    cJSON_AddStringToObject(o, "endian", i->big_endian ? "big" : "little");
    a = cJSON_AddArrayToObject(o, "spacing");
    for (int k = 0; k < 3; k++) cJSON_AddItemToArray(a, cJSON_CreateNumber(i->spacing[k]));
    cJSON_AddBoolToObject(o, "spacing_from_file", i->spacing_known);
    a = cJSON_AddArrayToObject(o, "origin");
    for (int k = 0; k < 3; k++) cJSON_AddItemToArray(a, cJSON_CreateNumber(i->origin[k]));
    cJSON_AddBoolToObject(o, "origin_from_file", i->origin_known);
    cJSON_AddStringToObject(o, "encoding", i->encoding);
    cJSON_AddNumberToObject(o, "scale", i->scale);
    cJSON_AddNumberToObject(o, "inter", i->inter);
    cJSON_AddNumberToObject(o, "data_files", (double)i->data_files);
    cJSON_AddStringToObject(o, "note", i->note);
    cJSON_AddNumberToObject(o, "steps", (double)i->steps);
    char *s = cJSON_Print(o);
    puts(s ? s : "{}");
    free(s);
    cJSON_Delete(o);
  } else {
    printf("file         %s (%s)\n", path, i->format);
    printf("volume       %" PRIu64 " x %" PRIu64 " x %" PRIu64 " %s (stored as %s, %s-endian)\n",
           i->dims[0], i->dims[1], i->dims[2], bv_type_name(i->type), i->file_type,
           i->big_endian ? "big" : "little");
    printf("spacing      %g %g %g%s\n", i->spacing[0], i->spacing[1], i->spacing[2],
           i->spacing_known ? "" : " (not in the file)");
    printf("origin       %g %g %g%s\n", i->origin[0], i->origin[1], i->origin[2],
           i->origin_known ? "" : " (not in the file)");
    printf("encoding     %s%s\n", i->encoding, i->data_files > 1 ? "" : "");
    if (i->data_files > 1) printf("data files   %" PRIu64 "\n", i->data_files);
    if (i->scale != 1 || i->inter != 0)
      printf("scaling      value = stored * %g + %g (applied)\n", i->scale, i->inter);
    if (i->steps > 1) printf("time steps   %" PRIu64 " (built into one file of steps)\n", i->steps);
    if (i->note[0]) printf("note         %s\n", i->note);
  }
  imp.close(src);
  return 0;
}

/* A level's stored bricks and their bytes. */
static void level_stored(const bv_file *fl, uint64_t *n, uint64_t *bytes) {
  *n = *bytes = 0;
  for (uint64_t i = 0; i < bv_file_header(fl)->nbricks; i++)
    if (bv_file_entry(fl, i)->stored_size) ++*n, *bytes += bv_file_entry(fl, i)->stored_size;
}

/* Prints a JSON document and frees it. */
static void print_json(cJSON *j) {
  char *s = cJSON_Print(j);
  if (s) puts(s);
  free(s);
  cJSON_Delete(j);
}

/* An OpenVDB file's grids. */
static int info_vdb(const char *path, int json) {
#ifdef BV_HAVE_OPENVDB
  bv_diag d = {0};
  bv_vdb *v;
  if (vdb_load(path, &d) != 0 || vdb.open(path, &v, &d) != 0) return fail("%s", d.msg);
  cJSON *arr = json ? cJSON_CreateArray() : NULL;
  if (!json) printf("%-24s %-14s %-12s %s\n", "grid", "type", "class", "bricks");
  for (int i = 0; i < vdb.grid_count(v); i++) {
    const bv_vdb_grid_info *g = vdb.grid(v, i);
    if (!json) {
      printf("%-24s %-14s %-12s %s\n", g->name, g->type, g->grid_class,
             g->scalar ? "yes" : "no (not a scalar grid)");
      continue;
    }
    cJSON *o = cJSON_CreateObject();
    cJSON_AddStringToObject(o, "name", g->name);
    cJSON_AddStringToObject(o, "type", g->type);
    cJSON_AddStringToObject(o, "class", g->grid_class);
    cJSON_AddBoolToObject(o, "scalar", g->scalar);
    cJSON_AddItemToArray(arr, o);
  }
  if (json) print_json(arr);
  vdb.close(v);
  return 0;
#else
  (void)json;
  return fail("%s: this build has no OpenVDB support", path);
#endif
}

/* A brick file's counts: bricks empty, homogeneous and stored, and the
 * stored bytes. */
typedef struct brick_counts {
  uint64_t empty, homog, stored, sbytes, rawp, vol;
  double ratio;
} brick_counts;

static void count_bricks(const bv_file *f, brick_counts *n) {
  const bv_header *h = bv_file_header(f);
  memset(n, 0, sizeof *n);
  for (uint64_t i = 0; i < h->nbricks; i++) {
    const bv_brick_entry *e = bv_file_entry(f, i);
    if (e->flags & BV_BRICK_EMPTY) {
      n->empty++;
    } else if (e->flags & BV_BRICK_HOMOGENEOUS) {
      n->homog++;
    } else {
      n->stored++;
      n->sbytes += e->stored_size;
    }
  }
  n->rawp = n->stored * bv_file_brick_bytes(f);
  n->vol = h->dims[0] * h->dims[1] * h->dims[2] * bv_type_size(h->type);
  n->ratio = n->sbytes ? (double)n->rawp / (double)n->sbytes : 1.0;
}

/* A file of time steps: payloads stored and referenced over every step and
 * level, the references' bytes (what storing them again would cost), and
 * the value range over every step. */
typedef struct step_counts {
  uint32_t steps;
  uint64_t stored, sbytes, refs, rbytes;
  double vmin, vmax;
} step_counts;

static void count_steps(const bv_file *f, step_counts *c) {
  memset(c, 0, sizeof *c);
  c->steps = bv_file_steps(f);
  bv_header sh;
  bv_file_series_header(f, 0, &sh);
  c->vmin = sh.vmin, c->vmax = sh.vmax;
  for (uint32_t t = 0; t < c->steps; t++)
    for (uint32_t l = 0; l < bv_file_levels(f); l++) {
      const bv_file *g = bv_file_level(bv_file_step(f, t), l);
      const bv_header *h = bv_file_header(g);
      for (uint64_t i = 0; i < h->nbricks; i++) {
        const bv_brick_entry *e = bv_file_entry(g, i);
        if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
        const int ref = e->offset < h->data_offset;
        c->refs += ref, c->rbytes += ref ? e->stored_size : 0;
        c->stored += !ref, c->sbytes += ref ? 0 : e->stored_size;
      }
    }
}

static cJSON *steps_json(const bv_file *f) {
  step_counts c;
  count_steps(f, &c);
  cJSON *o = cJSON_CreateObject();
  cJSON_AddNumberToObject(o, "steps", c.steps);
  cJSON_AddNumberToObject(o, "stored", (double)c.stored);
  cJSON_AddNumberToObject(o, "stored_bytes", (double)c.sbytes);
  cJSON_AddNumberToObject(o, "referenced", (double)c.refs);
  cJSON_AddNumberToObject(o, "referenced_bytes", (double)c.rbytes);
  cJSON_AddNumberToObject(o, "min", c.vmin);
  cJSON_AddNumberToObject(o, "max", c.vmax);
  return o;
}

static void steps_text(const bv_file *f) {
  step_counts c;
  count_steps(f, &c);
  printf("time steps   %u (every level): %" PRIu64 " payloads stored (%" PRIu64 " bytes), %" PRIu64
         " kept once and referenced (%" PRIu64 " bytes saved, %.1f%%)\n",
         c.steps, c.stored, c.sbytes, c.refs, c.rbytes,
         c.sbytes + c.rbytes ? 100.0 * (double)c.rbytes / (double)(c.sbytes + c.rbytes) : 0.0);
  printf("             values over every step: min %g, max %g; the figures above are step 0's\n",
         c.vmin, c.vmax);
}

static cJSON *json_dims(const uint64_t d[3]) {
  return cJSON_CreateDoubleArray((double[]){(double)d[0], (double)d[1], (double)d[2]}, 3);
}
static cJSON *json_grid(const uint32_t g[3]) {
  return cJSON_CreateDoubleArray((double[]){g[0], g[1], g[2]}, 3);
}

/* Each level of detail as JSON. */
static cJSON *levels_json(const bv_file *f) {
  cJSON *lv = cJSON_CreateArray();
  for (uint32_t l = 0; l < bv_file_levels(f); l++) {
    const bv_file *fl = bv_file_level(f, l);
    const bv_header *hl = bv_file_header(fl);
    uint64_t st_n, st_b;
    level_stored(fl, &st_n, &st_b);
    cJSON *e = cJSON_CreateObject();
    cJSON_AddNumberToObject(e, "level", l);
    cJSON_AddItemToObject(e, "dims", json_dims(hl->dims));
    cJSON_AddItemToObject(e, "grid", json_grid(hl->grid));
    cJSON_AddItemToObject(e, "spacing", cJSON_CreateDoubleArray(hl->spacing, 3));
    cJSON_AddNumberToObject(e, "bricks", (double)hl->nbricks);
    cJSON_AddNumberToObject(e, "stored", (double)st_n);
    cJSON_AddNumberToObject(e, "payload_bytes", (double)st_b);
    cJSON_AddNumberToObject(e, "min", hl->vmin);
    cJSON_AddNumberToObject(e, "max", hl->vmax);
    cJSON_AddItemToArray(lv, e);
  }
  return lv;
}

static void info_brick_json(const char *path, const bv_file *f, const brick_counts *n) {
  const bv_header *h = bv_file_header(f);
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "file", path);
  cJSON_AddNumberToObject(o, "version", h->version);
  cJSON_AddItemToObject(o, "dims", json_dims(h->dims));
  cJSON_AddStringToObject(o, "type", bv_type_name(h->type));
  cJSON_AddItemToObject(o, "spacing", cJSON_CreateDoubleArray(h->spacing, 3));
  cJSON_AddItemToObject(o, "origin", cJSON_CreateDoubleArray(h->origin, 3));
  cJSON_AddItemToObject(o, "direction", cJSON_CreateDoubleArray(h->direction, 9));
  const int framed = (h->flags & BV_HDR_DIRECTION) != 0;
  char codes[4];
  bv_axis_codes(h->direction, (bv_space)h->space, codes);
  cJSON_AddStringToObject(o, "space", framed ? bv_space_name((bv_space)h->space) : "");
  cJSON_AddStringToObject(o, "axes", framed ? codes : "");
  cJSON_AddNumberToObject(o, "brick", h->brick);
  cJSON_AddNumberToObject(o, "ghost", h->ghost);
  cJSON_AddItemToObject(o, "grid", json_grid(h->grid));
  cJSON_AddStringToObject(o, "codec", bv_codec_name(h->codec));
  cJSON_AddBoolToObject(o, "level_set", (h->flags & BV_HDR_LEVEL_SET) != 0);
  cJSON_AddNumberToObject(o, "bricks", (double)h->nbricks);
  cJSON_AddNumberToObject(o, "empty", (double)n->empty);
  cJSON_AddNumberToObject(o, "homogeneous", (double)n->homog);
  cJSON_AddNumberToObject(o, "stored", (double)n->stored);
  cJSON_AddNumberToObject(o, "file_bytes", (double)h->file_size);
  cJSON_AddNumberToObject(o, "volume_bytes", (double)n->vol);
  cJSON_AddNumberToObject(o, "payload_bytes", (double)n->sbytes);
  cJSON_AddNumberToObject(o, "payload_raw_bytes", (double)n->rawp);
  cJSON_AddNumberToObject(o, "compression_ratio", n->ratio);
  cJSON_AddNumberToObject(o, "min", h->vmin);
  cJSON_AddNumberToObject(o, "max", h->vmax);
  cJSON_AddNumberToObject(o, "background", h->background);
  cJSON_AddNumberToObject(o, "missing", (double)h->missing);
  cJSON_AddNumberToObject(o, "pyramid_levels", h->pyramid_levels);
  cJSON_AddNumberToObject(o, "data_offset", (double)h->data_offset);
  cJSON *hist = cJSON_AddArrayToObject(o, "histogram");
  for (unsigned i = 0; i < BV_HIST_BINS; i++)
    cJSON_AddItemToArray(hist, cJSON_CreateNumber((double)h->hist[i]));
  cJSON_AddStringToObject(o, "source", h->source);
  cJSON_AddItemToObject(o, "levels", levels_json(f));
  cJSON_AddItemToObject(o, "time_steps", steps_json(f));
  print_json(o);
}

static void info_brick_text(const char *path, const bv_file *f, const brick_counts *n) {
  const bv_header *h = bv_file_header(f);
  printf("file         %s (%" PRIu64 " bytes, brick file v%u)\n", path, h->file_size, h->version);
  printf("volume       %" PRIu64 " x %" PRIu64 " x %" PRIu64 " %s (%" PRIu64 " bytes raw)%s\n",
         h->dims[0], h->dims[1], h->dims[2], bv_type_name(h->type), n->vol,
         (h->flags & BV_HDR_LEVEL_SET) ? ", level set" : "");
  printf("spacing      %g %g %g\norigin       %g %g %g\n", h->spacing[0], h->spacing[1],
         h->spacing[2], h->origin[0], h->origin[1], h->origin[2]);
  if (h->flags & BV_HDR_DIRECTION) {
    const bv_space sp = (bv_space)h->space;
    char codes[4];
    bv_axis_codes(h->direction, sp, codes);
    printf("frame        %s, voxel axes %s%s; direction", sp ? bv_space_name(sp) : "unnamed", codes,
           bv_direction_det(h->direction) < 0 ? " (a reflection)" : "");
    for (int k = 0; k < 9; k++) printf("%s%g", k % 3 ? " " : k ? " / " : " ", h->direction[k]);
    printf("\n");
  }
  printf("bricks       %u^3 + %u ghost, grid %u x %u x %u = %" PRIu64 "\n", h->brick, h->ghost,
         h->grid[0], h->grid[1], h->grid[2], h->nbricks);
  printf("             %" PRIu64 " empty, %" PRIu64 " homogeneous, %" PRIu64 " stored\n", n->empty,
         n->homog, n->stored);
  printf("payload      %s: %" PRIu64 " bytes stored for %" PRIu64 " raw (ratio %.2f)\n",
         bv_codec_name(h->codec), n->sbytes, n->rawp, n->ratio);
  printf("file/volume  %.3f\n", n->vol ? (double)h->file_size / (double)n->vol : 0.0);
  printf("values       min %g, max %g, background %g\n", h->vmin, h->vmax, h->background);
  if (h->flags & BV_HDR_MISSING)
    printf("missing      %" PRIu64
           " voxels (%.3g %%) hold no value (NaN or infinite in the input)\n",
           h->missing, 100.0 * (double)h->missing / (double)(h->dims[0] * h->dims[1] * h->dims[2]));
  printf("pyramid      %u levels\n", h->pyramid_levels);
  for (uint32_t l = 1; l < bv_file_levels(f); l++) {
    const bv_file *fl = bv_file_level(f, l);
    const bv_header *hl = bv_file_header(fl);
    uint64_t st_n, st_b;
    level_stored(fl, &st_n, &st_b);
    printf("level %-2u     %" PRIu64 " x %" PRIu64 " x %" PRIu64 ", grid %u x %u x %u, %" PRIu64
           " stored (%" PRIu64 " bytes), values %g .. %g\n",
           l, hl->dims[0], hl->dims[1], hl->dims[2], hl->grid[0], hl->grid[1], hl->grid[2], st_n,
           st_b, hl->vmin, hl->vmax);
  }
  if (bv_file_steps(f) > 1) steps_text(f);
  printf("source       %s\n", h->source);
}

int cmd_info(int argc, char **argv) {
  static const struct option opts[] = {{"json", no_argument, 0, 'j'},
                                       {"series", required_argument, 0, 'E'},
                                       {"help", no_argument, 0, 'h'},
                                       {0, 0, 0, 0}};
  int json = 0, c;
  const char *series = NULL;
  while ((c = getopt_long(argc, argv, ":h", opts, NULL)) != -1) {
    switch (c) {
    case 'j': json = 1; break;
    case 'E': series = optarg; break;
    case 'h':
      puts(
          "usage: bricktool info FILE [--json] [--series N|UID]\nFor a brick file: the header, "
          "brick counts, sizes, compression ratio and value range.\nFor a volume to build (NRRD, "
          "NIfTI, TIFF, HDF5, MRC, DICOM, raw): dims, type, byte order, spacing, origin and "
          "encoding (DICOM: modality and series; a directory of several series lists them).");
      return 0;
    default: return bad_option(c, argv);
    }
  }
  if (optind != argc - 1) return fail("expected one FILE (see --help)");
  const char *path = argv[optind];
  if (is_vdb(path)) return info_vdb(path, json);
  if (!is_brick_file(path)) return info_source(path, series, json);
  bv_diag d = {0};
  bv_file *f;
  if (bv_file_open(path, &f, &d) != 0) return fail("%s", d.msg);
  brick_counts n;
  count_bricks(f, &n);
  if (json)
    info_brick_json(path, f, &n);
  else
    info_brick_text(path, f, &n);
  bv_file_close(f);
  return 0;
}
