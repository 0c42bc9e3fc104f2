/* bv_tiff.c - TIFF stacks through libtiff: one multi-page TIFF or BigTIFF, or
 * a sorted list of single-page files (a directory, a glob pattern or names
 * separated by commas); 8- and 16-bit grayscale and 32-bit float pages,
 * stripped or tiled, compressed as libtiff reads them; one page per z-slice.
 * Spacing from --spacing, or from the ImageJ description (spacing=) and the
 * resolution tags when the file was written by ImageJ. */
#define _GNU_SOURCE
#include <dirent.h>
#include <glob.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include <tiffio.h>

#include "bv_source_internal.h"

typedef struct tiff_src {
  char **files;
  uint64_t nfiles;
  uint64_t *first; /* per file: its first slice; first[nfiles] = slices */
  TIFF *tif;       /* the open file */
  uint64_t open_file, open_page;
  bv_elem elem;
  unsigned char *buf;
  size_t cap;
  uint64_t page0; /* an ImageJ hyperstack's step: its first page */
} tiff_src;

static _Thread_local char tiff_msg[256];

static void tiff_error(const char *module, const char *fmt, va_list ap)
    __attribute__((format(printf, 2, 0)));
static void tiff_error(const char *module, const char *fmt, va_list ap) {
  (void)module;
  vsnprintf(tiff_msg, sizeof tiff_msg, fmt, ap);
}

/* libtiff with a bound on any one allocation (a hostile directory can ask
 * for gigabytes): 256 MiB, more than any page or tile brickvol reads. */
static TIFF *tiff_open_file(const char *path) {
  TIFFOpenOptions *opt = TIFFOpenOptionsAlloc();
  if (opt == NULL) return NULL;
  TIFFOpenOptionsSetMaxSingleMemAlloc(opt, (tmsize_t)1 << 28);
  TIFF *tif = TIFFOpenExt(path, "r", opt);
  TIFFOpenOptionsFree(opt);
  return tif;
}

static int cmp_str(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

/* The files of a stack: one file, a directory's .tif/.tiff files, a glob,
 * or a comma-separated list; sorted by name except for an explicit list. */
static int stack_files(const char *path, char ***out, uint64_t *n, bv_diag *d) {
  char **f = NULL;
  size_t k = 0, cap = 0;
  struct stat sb;
#define ADD(name)                                                                                  \
  do {                                                                                             \
    if (k == cap) {                                                                                \
      char **nf = realloc(f, sizeof *f * (cap = cap ? 2 * cap : 64));                              \
      if (nf == NULL) goto nomem;                                                                  \
      f = nf;                                                                                      \
    }                                                                                              \
    if ((f[k] = strdup(name)) == NULL) goto nomem;                                                 \
    k++;                                                                                           \
  } while (0)
  if (strchr(path, ',')) {
    char *copy = strdup(path), *save = NULL;
    if (copy == NULL) goto nomem;
    for (char *t = strtok_r(copy, ",", &save); t; t = strtok_r(NULL, ",", &save)) {
      if (k == cap) {
        char **nf = realloc(f, sizeof *f * (cap = cap ? 2 * cap : 64));
        if (nf == NULL) {
          free(copy);
          goto nomem;
        }
        f = nf;
      }
      if ((f[k] = strdup(t)) == NULL) {
        free(copy);
        goto nomem;
      }
      k++;
    }
    free(copy);
  } else if (strpbrk(path, "*?[")) {
    glob_t g;
    int r = glob(path, 0, NULL, &g);
    if (r != 0) return bv_diag_set(d, BV_EIO, "%s: no file matches the pattern", path);
    for (size_t i = 0; i < g.gl_pathc; i++) ADD(g.gl_pathv[i]);
    globfree(&g);
    qsort(f, k, sizeof *f, cmp_str);
  } else if (stat(path, &sb) == 0 && S_ISDIR(sb.st_mode)) {
    DIR *dir = opendir(path);
    if (dir == NULL) return bv_diag_set(d, BV_EIO, "%s: cannot list the directory", path);
    struct dirent *e;
    while ((e = readdir(dir)) != NULL) {
      size_t l = strlen(e->d_name);
      if ((l > 4 && !strcasecmp(e->d_name + l - 4, ".tif")) ||
          (l > 5 && !strcasecmp(e->d_name + l - 5, ".tiff"))) {
        char p[4096];
        snprintf(p, sizeof p, "%s/%s", path, e->d_name);
        ADD(p);
      }
    }
    closedir(dir);
    qsort(f, k, sizeof *f, cmp_str);
    if (k == 0)
      return bv_diag_set(d, BV_EIO, "%s: the directory holds no .tif or .tiff file", path);
  } else {
    ADD(path);
  }
#undef ADD
  *out = f;
  *n = k;
  return 0;
nomem:
  for (size_t i = 0; i < k; i++) free(f[i]);
  free(f);
  return bv_diag_set(d, BV_ENOMEM, "out of memory");
}

/* A page's layout: 0 when it matches the stack's (w, h, elem; set from
 * the first page when elem is NONE). */
static int page_layout(tiff_src *t, TIFF *tif, const char *file, uint64_t page, bv_source_info *i,
                       bv_diag *d) {
  uint32_t w = 0, h = 0;
  uint16_t bps = 0, spp = 1, fmt = SAMPLEFORMAT_UINT;
  TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &w);
  TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &h);
  TIFFGetFieldDefaulted(tif, TIFFTAG_BITSPERSAMPLE, &bps);
  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLESPERPIXEL, &spp);
  TIFFGetFieldDefaulted(tif, TIFFTAG_SAMPLEFORMAT, &fmt);
  if (w == 0 || h == 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: page %" PRIu64 ": no image width or length", file, page);
  if (spp != 1)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: page %" PRIu64
                       ": %u samples per pixel (colour); brickvol reads grayscale",
                       file, page, spp);
  bv_elem e = BV_ELEM_NONE;
  if (bps == 8 && fmt == SAMPLEFORMAT_UINT)
    e = BV_ELEM_U8;
  else if (bps == 8 && fmt == SAMPLEFORMAT_INT)
    e = BV_ELEM_I8;
  else if (bps == 16 && fmt == SAMPLEFORMAT_UINT)
    e = BV_ELEM_U16;
  else if (bps == 16 && fmt == SAMPLEFORMAT_INT)
    e = BV_ELEM_I16;
  else if (bps == 32 && fmt == SAMPLEFORMAT_IEEEFP)
    e = BV_ELEM_F32;
  if (e == BV_ELEM_NONE)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: page %" PRIu64
                       ": %u-bit %s samples; brickvol reads 8- and 16-bit integer and 32-bit float",
                       file, page, bps,
                       fmt == SAMPLEFORMAT_IEEEFP ? "float"
                       : fmt == SAMPLEFORMAT_INT  ? "signed"
                                                  : "unsigned");
  if (t->elem == BV_ELEM_NONE) {
    t->elem = e;
    i->dims[0] = w;
    i->dims[1] = h;
    snprintf(i->file_type, sizeof i->file_type, "%s%u",
             fmt == SAMPLEFORMAT_IEEEFP ? "float"
             : fmt == SAMPLEFORMAT_INT  ? "int"
                                        : "uint",
             bps);
    uint16_t comp = COMPRESSION_NONE;
    TIFFGetFieldDefaulted(tif, TIFFTAG_COMPRESSION, &comp);
    const TIFFCodec *c = TIFFFindCODEC(comp);
    snprintf(i->encoding, sizeof i->encoding, "%s%s", TIFFIsTiled(tif) ? "tiled, " : "",
             comp == COMPRESSION_NONE ? "raw"
             : c                      ? c->name
                                      : "compressed");
    i->big_endian = TIFFIsBigEndian(tif) && bps > 8;
  } else if (e != t->elem || w != i->dims[0] || h != i->dims[1]) {
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: page %" PRIu64 " is %ux%u %u-bit, the stack's first is %" PRIu64
                       "x%" PRIu64 " %s",
                       file, page, w, h, bps, i->dims[0], i->dims[1], i->file_type);
  }
  return 0;
}

/* ImageJ's spacing: "spacing=Z" in the description, x and y from the
 * resolution tags (pixels per unit). */
static void imagej_spacing(TIFF *tif, bv_source_info *i) {
  char *desc = NULL;
  if (!TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &desc) || desc == NULL ||
      strncmp(desc, "ImageJ=", 7) != 0)
    return;
  float xr = 0, yr = 0;
  if (TIFFGetField(tif, TIFFTAG_XRESOLUTION, &xr) && xr > 0 && isfinite(xr))
    i->spacing[0] = 1.0 / xr;
  if (TIFFGetField(tif, TIFFTAG_YRESOLUTION, &yr) && yr > 0 && isfinite(yr))
    i->spacing[1] = 1.0 / yr;
  const char *sp = strstr(desc, "\nspacing=");
  if (sp) {
    double z = strtod(sp + 9, NULL);
    if (z > 0 && isfinite(z)) i->spacing[2] = z;
  }
  const char *u = strstr(desc, "\nunit=");
  int w = snprintf(i->note, sizeof i->note, "ImageJ description");
  if (u) {
    int len = (int)strcspn(u + 6, "\n");
    snprintf(i->note + w, sizeof i->note - (size_t)w, ", unit %.*s", len > 32 ? 32 : len, u + 6);
  }
  i->spacing_known = 1;
}

/* An ImageJ description's "\nkey=N" (0 when absent or not a count). */
static uint64_t imagej_count(const char *desc, const char *key) {
  char k[32];
  snprintf(k, sizeof k, "\n%s=", key);
  const char *p = strstr(desc, k);
  if (p == NULL) return 0;
  char *end;
  const unsigned long long v = strtoull(p + strlen(k), &end, 10);
  return end != p + strlen(k) && (*end == '\n' || *end == '\0') && v <= UINT32_MAX ? v : 0;
}

/* An ImageJ hyperstack of one file (frames=T > 1): T time steps of slices=Z
 * pages each, in ImageJ's order (z within t); one channel only. (Pages that
 * ImageJ calls channels, without frames, stay slices, as before.) */
static int imagej_frames(tiff_src *t, const bv_source_opts *o, bv_source_info *i, bv_diag *d) {
  TIFF *tif = tiff_open_file(t->files[0]);
  char *desc = NULL;
  int rc = 0;
  if (tif != NULL && TIFFGetField(tif, TIFFTAG_IMAGEDESCRIPTION, &desc) && desc != NULL &&
      strncmp(desc, "ImageJ=", 7) == 0) {
    const uint64_t frames = imagej_count(desc, "frames"), slices = imagej_count(desc, "slices"),
                   channels = imagej_count(desc, "channels"), pages = t->first[1];
    if (channels > 1 && frames > 1)
      rc = bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: an ImageJ hyperstack of %" PRIu64 " channels: brickvol reads one",
                       t->files[0], channels);
    else if (frames > 1 && (slices ? slices : 1) * frames != pages)
      rc = bv_diag_set(d, BV_EFORMAT,
                       "%s: the ImageJ description says %" PRIu64 " frames of %" PRIu64
                       " slices, the file has %" PRIu64 " pages",
                       t->files[0], frames, slices ? slices : 1, pages);
    else if (frames > 1) {
      i->steps = frames;
      t->first[1] = slices ? slices : 1;
      t->page0 = (o ? o->step : 0) * t->first[1]; /* a step past the last: refused by the caller */
      if (t->page0 >= pages) t->page0 = 0;
      const int w = (int)strlen(i->note);
      snprintf(i->note + w, sizeof i->note - (size_t)w, "%s%" PRIu64 " frames (time steps)",
               w ? ", " : "ImageJ description, ", frames);
    }
  }
  if (tif != NULL) TIFFClose(tif);
  return rc;
}

static int tiff_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  tiff_src *t = calloc(1, sizeof *t);
  if (t == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = t;
  TIFFSetErrorHandler(tiff_error);
  TIFFSetWarningHandler(NULL);
  int rc = stack_files(path, &t->files, &t->nfiles, d);
  if (rc) return rc;
  t->first = calloc(t->nfiles + 1, sizeof *t->first);
  if (t->first == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  bv_source_info *i = &s->info;
  i->format = "tiff";
  for (uint64_t f = 0; f < t->nfiles; f++) {
    tiff_msg[0] = '\0';
    TIFF *tif = tiff_open_file(t->files[f]);
    if (tif == NULL)
      return bv_diag_set(d, BV_EFORMAT, "%s: not a TIFF libtiff reads%s%s", t->files[f],
                         tiff_msg[0] ? ": " : "", tiff_msg);
    uint64_t pages = 0;
    do {
      if ((rc = page_layout(t, tif, t->files[f], pages, i, d)) != 0) break;
      if (f == 0 && pages == 0) imagej_spacing(tif, i);
      pages++;
    } while (TIFFReadDirectory(tif));
    if (rc == 0 && tiff_msg[0] && pages == 0)
      rc = bv_diag_set(d, BV_EFORMAT, "%s: %s", t->files[f], tiff_msg);
    TIFFClose(tif);
    if (rc) return rc;
    t->first[f + 1] = t->first[f] + pages;
  }
  i->steps = 1;
  if (t->nfiles == 1 && (rc = imagej_frames(t, o, i, d)) != 0) return rc;
  i->dims[2] = t->first[t->nfiles];
  i->type = bv__elem_type(t->elem);
  i->data_files = t->nfiles;
  t->open_file = t->nfiles;
  return 0;
}

/* Reads page p of the open file into dst (w * h elements, native order). */
static int read_page(tiff_src *t, const bv_source_info *i, const char *file, uint64_t page,
                     unsigned char *dst, bv_diag *d) {
  TIFF *tif = t->tif;
  const unsigned es = bv__elem_size(t->elem);
  const uint32_t w = (uint32_t)i->dims[0], h = (uint32_t)i->dims[1];
  const size_t row = (size_t)w * es;
  tiff_msg[0] = '\0';
  if (TIFFIsTiled(tif)) {
    uint32_t tw = 0, th = 0;
    TIFFGetField(tif, TIFFTAG_TILEWIDTH, &tw);
    TIFFGetField(tif, TIFFTAG_TILELENGTH, &th);
    const tmsize_t tsize = TIFFTileSize(tif);
    /* a tile is at most 256 MiB and exactly its pixels (hostile sizes are
     * refused before anything is allocated for them) */
    if (tw == 0 || th == 0 || tw > 65536 || th > 65536 || tsize <= 0 ||
        (uint64_t)tsize != (uint64_t)tw * th * es || tsize > ((tmsize_t)1 << 28))
      return bv_diag_set(d, BV_EFORMAT, "%s: page %" PRIu64 ": bad tile size", file, page);
    if (t->cap < (size_t)tsize) {
      free(t->buf);
      t->cap = 0;
      if ((t->buf = malloc((size_t)tsize)) == NULL)
        return bv_diag_set(d, BV_ENOMEM, "out of memory");
      t->cap = (size_t)tsize;
    }
    for (uint32_t y = 0; y < h; y += th)
      for (uint32_t x = 0; x < w; x += tw) {
        if (TIFFReadTile(tif, t->buf, x, y, 0, 0) < 0)
          return bv_diag_set(d, BV_EFORMAT, "%s: page %" PRIu64 ": tile at (%u, %u) unreadable: %s",
                             file, page, x, y, tiff_msg);
        const uint32_t cw = x + tw > w ? w - x : tw, ch = y + th > h ? h - y : th;
        for (uint32_t r = 0; r < ch; r++)
          memcpy(dst + (size_t)(y + r) * row + (size_t)x * es, t->buf + (size_t)r * tw * es,
                 (size_t)cw * es);
      }
    return 0;
  }
  uint32_t rps = h;
  TIFFGetFieldDefaulted(tif, TIFFTAG_ROWSPERSTRIP, &rps);
  if (rps == 0 || rps > h) rps = h;
  const uint32_t strips = TIFFNumberOfStrips(tif);
  for (uint32_t k = 0, y = 0; y < h; k++, y += rps) {
    const uint32_t rows = y + rps > h ? h - y : rps;
    if (k >= strips)
      return bv_diag_set(d, BV_EFORMAT, "%s: page %" PRIu64 ": %u strips, too few for %u rows",
                         file, page, strips, h);
    const tmsize_t want = (tmsize_t)rows * (tmsize_t)row;
    const tmsize_t got = TIFFReadEncodedStrip(tif, k, dst + (size_t)y * row, want);
    if (got != want)
      return bv_diag_set(d, got < 0 ? BV_EFORMAT : BV_ETRUNCATED,
                         "%s: page %" PRIu64 ": strip %u %s%s%s", file, page, k,
                         got < 0 ? "unreadable" : "shorter than its rows", tiff_msg[0] ? ": " : "",
                         tiff_msg);
  }
  return 0;
}

static int tiff_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  tiff_src *t = s->impl;
  const bv_source_info *i = &s->info;
  const size_t slice = (size_t)(i->dims[0] * i->dims[1]) * bv__elem_size(t->elem);
  for (uint64_t z = z0; z < z0 + nz; z++) {
    uint64_t f =
        t->open_file < t->nfiles && z >= t->first[t->open_file] && z < t->first[t->open_file + 1]
            ? t->open_file
            : 0;
    while (!(z >= t->first[f] && z < t->first[f + 1])) f++;
    const uint64_t page = z - t->first[f] + t->page0;
    if (f != t->open_file) {
      if (t->tif) TIFFClose(t->tif);
      t->open_file = t->nfiles;
      tiff_msg[0] = '\0';
      if ((t->tif = tiff_open_file(t->files[f])) == NULL)
        return bv_diag_set(d, BV_EIO, "%s: cannot reopen: %s", t->files[f], tiff_msg);
      t->open_file = f;
      t->open_page = 0;
    }
    if (page != t->open_page) {
      int ok = page == t->open_page + 1 ? TIFFReadDirectory(t->tif)
                                        : TIFFSetDirectory(t->tif, (tdir_t)page);
      if (!ok)
        return bv_diag_set(d, BV_EFORMAT, "%s: page %" PRIu64 " unreadable", t->files[f], page);
      t->open_page = page;
    }
    int rc = read_page(t, i, t->files[f], page, (unsigned char *)dst + (z - z0) * slice, d);
    if (rc) return rc;
  }
  /* libtiff returns native byte order; i8 pages widen to i16 */
  if (t->elem == BV_ELEM_I8)
    return bv__convert(dst, t->elem, 0, 1, 0, (uint64_t)(slice * nz), dst, s->path, 0, d);
  return 0;
}

static void tiff_close(bv_source *s) {
  tiff_src *t = s->impl;
  if (t == NULL) return;
  if (t->tif) TIFFClose(t->tif);
  for (uint64_t f = 0; f < t->nfiles; f++) free(t->files[f]);
  free(t->files);
  free(t->first);
  free(t->buf);
  free(t);
}

const bv_source_format bv__tiff_format = {"tiff", tiff_open, tiff_read, tiff_close};
