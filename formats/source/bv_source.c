/* bv_source.c - format detection, the shared byte stream and voxel
 * conversion, and the dispatch to each format's reader (bv_source.h). */
#define _GNU_SOURCE
#include "bv_source_internal.h"

#include <bzlib.h>
#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <inttypes.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include "bv_io.h"
#include "bv_raw.h"

/* ---- elements ---- */

unsigned bv__elem_size(bv_elem e) {
  static const unsigned s[] = {0, 1, 1, 2, 2, 4, 8};
  return e <= BV_ELEM_F64 ? s[e] : 0;
}

bv_type bv__elem_type(bv_elem e) {
  switch (e) {
  case BV_ELEM_U8: return BV_TYPE_U8;
  case BV_ELEM_I8:
  case BV_ELEM_I16: return BV_TYPE_I16;
  case BV_ELEM_U16: return BV_TYPE_U16;
  default: return BV_TYPE_F32;
  }
}

static inline uint64_t load_be(const unsigned char *p, unsigned n, int big) {
  uint64_t v = 0;
  for (unsigned i = 0; i < n; i++) v |= (uint64_t)p[big ? n - 1 - i : i] << (8 * i);
  return v;
}

int bv__convert(const void *src, bv_elem e, int big_endian, double scale, double inter, uint64_t n,
                void *dst, const char *path, uint64_t first, bv_diag *d) {
  const unsigned char *s = src;
  const unsigned es = bv__elem_size(e);
  const int scaled = scale != 1.0 || inter != 0.0;
  const int swap = es > 1 && big_endian != bv_host_big_endian();
  if (!scaled && !swap && bv__elem_type(e) != BV_TYPE_F32 && es == bv_type_size(bv__elem_type(e))) {
    if (dst != src) memmove(dst, src, n * es);
    return 0;
  }
  if (!scaled && e == BV_ELEM_F32) {
    if (dst != src) memmove(dst, src, n * es);
    if (swap) bv_swap_bytes(dst, n, 4);
    return 0;
  }
  if (!scaled && !swap && e == BV_ELEM_I8) { /* widening: back to front, so in place works */
    for (uint64_t i = n; i-- > 0;) ((int16_t *)dst)[i] = (int8_t)s[i];
    return 0;
  }
  /* General case: element by element, into float when scaled or f64. */
  for (uint64_t i = 0; i < n; i++) {
    const uint64_t raw = load_be(s + i * es, es, big_endian);
    double v;
    switch (e) {
    case BV_ELEM_U8: v = (double)(uint8_t)raw; break;
    case BV_ELEM_I8: v = (double)(int8_t)(uint8_t)raw; break;
    case BV_ELEM_U16: v = (double)(uint16_t)raw; break;
    case BV_ELEM_I16: v = (double)(int16_t)(uint16_t)raw; break;
    case BV_ELEM_F32: {
      uint32_t u = (uint32_t)raw;
      float f;
      memcpy(&f, &u, 4);
      v = f;
      break;
    }
    default: memcpy(&v, &raw, 8); break;
    }
    if (scaled || e == BV_ELEM_F64) {
      if (scaled) v = v * scale + inter;
      if (!isfinite(v) || fabs(v) > FLT_MAX)
        return bv_diag_set(d, BV_ERANGE, "%s: voxel %" PRIu64 " = %g does not fit a 32-bit float",
                           path, first + i, v);
      ((float *)dst)[i] = (float)v;
    } else if (e == BV_ELEM_U8) {
      ((uint8_t *)dst)[i] = (uint8_t)v;
    } else if (e == BV_ELEM_U16) {
      ((uint16_t *)dst)[i] = (uint16_t)v;
    } else if (e == BV_ELEM_F32) {
      ((float *)dst)[i] = (float)v;
    } else {
      ((int16_t *)dst)[i] = (int16_t)v;
    }
  }
  return 0;
}

int bv__check_dims(const char *path, const uint64_t dims[3], unsigned esize, bv_diag *d) {
  uint64_t prod = esize ? esize : 1;
  for (int a = 0; a < 3; a++) {
    if (dims[a] == 0 || dims[a] > ((uint64_t)1 << 40))
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: size along %c = %" PRIu64 " is out of range (1 .. 2^40)", path,
                         "xyz"[a], dims[a]);
    if (prod > UINT64_MAX / dims[a])
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: dims %" PRIu64 " x %" PRIu64 " x %" PRIu64 " overflow 64 bits", path,
                         dims[0], dims[1], dims[2]);
    prod *= dims[a];
  }
  return 0;
}

/* ---- the byte stream ---- */

struct bv_stream {
  char **files;
  uint64_t nfiles, per_file, line_skip;
  uint64_t *start; /* per file: where its (encoded) data begin, before line and byte skips */
  int64_t *skip;   /* per file: data bytes to skip (decoded for gzip/bzip2); -1: from the end */
  bv_enc enc;
  uint64_t fi;   /* the open file's index, nfiles: none open */
  uint64_t at;   /* compressed: data bytes before the open file's current position */
  int fd;        /* raw */
  uint64_t base; /* raw: where the open file's data start */
  gzFile gz;
  FILE *bzf;
  BZFILE *bz;
};

static void stream_close_file(bv_stream *st) {
  if (st->gz)
    gzclose(st->gz); /* closes the fd it was given */
  else if (st->fd >= 0)
    close(st->fd);
  if (st->bz) {
    int e;
    BZ2_bzReadClose(&e, st->bz);
  }
  if (st->bzf) fclose(st->bzf);
  st->fd = -1;
  st->gz = NULL;
  st->bz = NULL;
  st->bzf = NULL;
  st->fi = st->nfiles;
}

/* Reads exactly n decoded bytes of the open compressed file. */
static int zread(bv_stream *st, void *dst, size_t n, bv_diag *d) {
  unsigned char *p = dst;
  while (n > 0) {
    const unsigned chunk = n > (1u << 30) ? 1u << 30 : (unsigned)n;
    int got;
    if (st->enc == BV_ENC_GZIP) {
      got = gzread(st->gz, p, chunk);
      if (got < 0) {
        int e;
        const char *m = gzerror(st->gz, &e);
        return bv_diag_set(d, BV_EFORMAT, "%s: gzip data damaged: %s", st->files[st->fi], m);
      }
    } else {
      int e;
      got = BZ2_bzRead(&e, st->bz, p, (int)chunk);
      if (e != BZ_OK && e != BZ_STREAM_END)
        return bv_diag_set(d, BV_EFORMAT, "%s: bzip2 data damaged (error %d)", st->files[st->fi],
                           e);
      if (e == BZ_STREAM_END && (size_t)got < n) {
        p += got;
        n -= (size_t)got;
        got = 0;
      }
    }
    if (got == 0)
      return bv_diag_set(d, BV_ETRUNCATED, "%s: %s stream ends before the data the header says",
                         st->files[st->fi], st->enc == BV_ENC_GZIP ? "gzip" : "bzip2");
    p += got;
    n -= (size_t)got;
  }
  return 0;
}

/* Skips n decoded bytes of the open compressed file. */
static int zskip(bv_stream *st, uint64_t n, bv_diag *d) {
  unsigned char buf[1 << 16];
  while (n > 0) {
    const size_t k = n < sizeof buf ? (size_t)n : sizeof buf;
    int rc = zread(st, buf, k, d);
    if (rc) return rc;
    n -= k;
  }
  return 0;
}

/* Where file fd's data begin after line_skip lines from byte at. */
static int skip_lines(bv_stream *st, int fd, uint64_t *at, bv_diag *d) {
  for (uint64_t l = 0; l < st->line_skip; l++)
    for (;;) {
      unsigned char c;
      if (bv_pread_full(fd, &c, 1, (*at)++) != 0)
        return bv_diag_set(d, BV_ETRUNCATED, "%s: ends within the %" PRIu64 " lines to skip",
                           st->files[st->fi], st->line_skip);
      if (c == '\n') break;
    }
  return 0;
}

static int stream_open_file(bv_stream *st, uint64_t i, bv_diag *d) {
  stream_close_file(st);
  const char *f = st->files[i];
  const int64_t skip = st->skip ? st->skip[i] : 0;
  st->fi = i;
  st->fd = open(f, O_RDONLY | O_CLOEXEC);
  if (st->fd < 0)
    return bv_diag_set(d, BV_EIO, "%s: cannot open data file: %s", f, strerror(errno));
  struct stat sb;
  if (fstat(st->fd, &sb) != 0) return bv_diag_set(d, BV_EIO, "%s: cannot stat", f);
  uint64_t at = st->start ? st->start[i] : 0;
  int rc = skip_lines(st, st->fd, &at, d);
  if (rc) return rc;
  const uint64_t size = (uint64_t)sb.st_size;
  if (st->enc == BV_ENC_RAW) {
    if (skip < 0) { /* the data are the file's last per_file bytes */
      if (size < st->per_file)
        return bv_diag_set(d, BV_ETRUNCATED,
                           "%s: %" PRIu64 " bytes, shorter than the %" PRIu64
                           " bytes of data the header says",
                           f, size, st->per_file);
      st->base = size - st->per_file;
    } else {
      st->base = at + (uint64_t)skip;
      if (size < st->base || size - st->base < st->per_file)
        return bv_diag_set(d, BV_ETRUNCATED,
                           "%s: %" PRIu64 " bytes, shorter than the %" PRIu64
                           " bytes of data (from byte %" PRIu64 ") the header says",
                           f, size, st->per_file, st->base);
    }
    return 0;
  }
  if (skip < 0)
    return bv_diag_set(d, BV_EUNSUPPORTED, "%s: a byte skip of -1 needs raw encoding", f);
  if (lseek(st->fd, (off_t)at, SEEK_SET) < 0) return bv_diag_set(d, BV_EIO, "%s: cannot seek", f);
  if (st->enc == BV_ENC_GZIP) {
    st->gz = gzdopen(st->fd, "rb");
    if (st->gz == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: cannot start gzip decoding", f);
    gzbuffer(st->gz, 1 << 17);
  } else {
    st->bzf = fdopen(st->fd, "rb");
    if (st->bzf == NULL) return bv_diag_set(d, BV_EIO, "%s: cannot open", f);
    st->fd = -1; /* the FILE owns it */
    int e;
    st->bz = BZ2_bzReadOpen(&e, st->bzf, 0, 0, NULL, 0);
    if (st->bz == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: cannot start bzip2 decoding", f);
  }
  /* A byte skip counts decoded bytes (NRRD's rule for compressed data). */
  return zskip(st, (uint64_t)skip, d);
}

int bv__stream_open(char **files, uint64_t nfiles, const uint64_t *start, const int64_t *skip,
                    uint64_t line_skip, bv_enc enc, uint64_t per_file, bv_stream **out,
                    bv_diag *d) {
  bv_stream *st = calloc(1, sizeof *st);
  if (st == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  st->files = files;
  st->nfiles = nfiles;
  st->per_file = per_file;
  st->line_skip = line_skip;
  st->enc = enc;
  st->fd = -1;
  st->fi = nfiles;
  st->skip = skip ? malloc(sizeof *st->skip * (nfiles ? nfiles : 1)) : NULL;
  st->start = start ? malloc(sizeof *st->start * (nfiles ? nfiles : 1)) : NULL;
  if ((skip && !st->skip) || (start && !st->start)) {
    bv__stream_close(st);
    return bv_diag_set(d, BV_ENOMEM, "out of memory");
  }
  if (skip) memcpy(st->skip, skip, sizeof *st->skip * nfiles);
  if (start) memcpy(st->start, start, sizeof *st->start * nfiles);
  /* Every data file must be there and, raw, long enough, before the build. */
  for (uint64_t i = 0; i < nfiles; i++) {
    int rc = stream_open_file(st, i, d);
    if (rc) {
      bv__stream_close(st);
      return rc;
    }
  }
  stream_close_file(st);
  *out = st;
  return 0;
}

int bv__stream_read(bv_stream *st, uint64_t pos, void *dst, size_t n, bv_diag *d) {
  unsigned char *p = dst;
  while (n > 0) {
    const uint64_t fi = pos / st->per_file, off = pos % st->per_file;
    if (fi >= st->nfiles) return bv_diag_set(d, BV_EINTERNAL, "read past the data");
    size_t k = (size_t)(st->per_file - off < n ? st->per_file - off : n);
    int rc;
    if (st->enc == BV_ENC_RAW) {
      if (st->fi != fi && (rc = stream_open_file(st, fi, d)) != 0) return rc;
      rc = bv_pread_full(st->fd, p, k, st->base + off);
      if (rc)
        return bv_diag_set(
            d, rc == BV_ETRUNCATED ? BV_ETRUNCATED : BV_EIO, "%s: %s", st->files[fi],
            rc == BV_ETRUNCATED ? "ends before the data the header says" : "read error");
    } else {
      /* Sequential: (re)open the file when it is not the open one or the
       * position lies behind the stream's. */
      if (st->fi != fi || st->at > pos) {
        if ((rc = stream_open_file(st, fi, d)) != 0) return rc;
        st->at = fi * st->per_file;
      }
      if (st->at < pos && (rc = zskip(st, pos - st->at, d)) != 0) return rc;
      if ((rc = zread(st, p, k, d)) != 0) return rc;
      st->at = pos + k;
    }
    p += k;
    pos += k;
    n -= k;
  }
  return 0;
}

void bv__stream_close(bv_stream *st) {
  if (st == NULL) return;
  stream_close_file(st);
  free(st->skip);
  free(st->start);
  free(st);
}

int bv__stream_slices(bv_stream *st, const bv_source *s, bv_elem e, double scale, double inter,
                      uint64_t z0, uint64_t nz, void *dst, unsigned char **buf, size_t *cap,
                      bv_diag *d) {
  const bv_source_info *i = &s->info;
  const unsigned es = bv__elem_size(e), ts = bv_type_size(i->type);
  const uint64_t slice = i->dims[0] * i->dims[1], count = slice * nz;
  /* In place when the sizes match or the element widens (back to front);
   * narrowing (f64) and scaling into a wider float go through *buf. */
  void *raw = dst;
  if (es > ts || (ts > es && (scale != 1 || inter != 0))) {
    if (*cap < count * es) {
      free(*buf);
      *cap = 0;
      if ((*buf = malloc(count * es)) == NULL)
        return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", s->path);
      *cap = count * es;
    }
    raw = *buf;
  }
  int rc = bv__stream_read(st, z0 * slice * es, raw, count * es, d);
  return rc ? rc
            : bv__convert(raw, e, i->big_endian, scale, inter, count, dst, s->path, z0 * slice, d);
}

/* ---- a library's first look, in a child ---- */

typedef struct probe_result {
  int code;
  char msg[sizeof(((bv_diag *)0)->msg)];
} probe_result;

int bv__probe_in_child(int (*fn)(void *ctx, bv_diag *d), void *ctx, int quiet, int *status,
                       bv_diag *d) {
  int fds[2];
  *status = -1;
  if (pipe(fds) != 0) return 0;
  fflush(NULL);
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return 0;
  }
  if (pid == 0) {
    close(fds[0]);
    const int null = quiet ? open("/dev/null", O_WRONLY) : -1;
    if (null >= 0) dup2(null, 2);
    probe_result res = {0, ""};
    bv_diag cd = {0, ""};
    res.code = fn(ctx, &cd);
    snprintf(res.msg, sizeof res.msg, "%s", cd.msg);
    ssize_t w = write(fds[1], &res, sizeof res);
    (void)w;
    _exit(0);
  }
  close(fds[1]);
  probe_result res = {0, ""};
  size_t got = 0;
  while (got < sizeof res) {
    const ssize_t n = read(fds[0], (char *)&res + got, sizeof res - got);
    if (n <= 0) break;
    got += (size_t)n;
  }
  close(fds[0]);
  int st = 0;
  while (waitpid(pid, &st, 0) < 0 && errno == EINTR) {}
  if (got != sizeof res || !WIFEXITED(st) || WEXITSTATUS(st) != 0) {
    *status = WIFSIGNALED(st) ? WTERMSIG(st) : -1;
    return BV_ECHILD;
  }
  return res.code ? bv_diag_set(d, res.code, "%s", res.msg) : 0;
}

/* ---- detection ---- */

static const bv_source_format *const formats[] = {
    &bv__nrrd_format, &bv__nifti_format, &bv__tiff_format,    &bv__hdf5_format,
    &bv__mrc_format,  &bv__zarr_format,  &bv__rawname_format, &bv__dicom_format};

const char *bv_source_magic(const unsigned char *h, size_t n) {
  if (n >= 8 && memcmp(h, "BRICKVOL", 8) == 0) return "brickvol";
  /* first: DICOM's 128-byte preamble may hold a TIFF header (dual-format files) */
  if (n >= 132 && memcmp(h + 128, "DICM", 4) == 0) return "dicom";
  if (n >= 7 && memcmp(h, "NRRD000", 7) == 0) return "nrrd";
  if (n >= 8 && memcmp(h, "\x89HDF\r\n\x1a\n", 8) == 0) return "hdf5";
  if (n >= 4 && (memcmp(h, "II*\0", 4) == 0 || memcmp(h, "MM\0*", 4) == 0 ||
                 memcmp(h, "II+\0", 4) == 0 || memcmp(h, "MM\0+", 4) == 0))
    return "tiff";
  if (n >= 348 && (memcmp(h + 344, "n+1\0", 4) == 0 || memcmp(h + 344, "ni1\0", 4) == 0))
    return "nifti";
  if (n >= 12 && (memcmp(h + 4, "n+2\0", 4) == 0 || memcmp(h + 4, "ni2\0", 4) == 0)) return "nifti";
  if (n >= 212 && memcmp(h + 208, "MAP ", 4) == 0) return "mrc";
  if (n >= 4 && memcmp(h, " BDV", 4) == 0) return "openvdb";
  if (n >= 2 && h[0] == 0x1f && h[1] == 0x8b) return "gzip";
  return NULL;
}

/* The format a file's name says, or NULL. */
static const char *name_format(const char *path) {
  if (bv__ends_with(path, ".nrrd") || bv__ends_with(path, ".nhdr")) return "nrrd";
  if (bv__ends_with(path, ".nii") || bv__ends_with(path, ".nii.gz") ||
      bv__ends_with(path, ".hdr") || bv__ends_with(path, ".hdr.gz") ||
      bv__ends_with(path, ".img") || bv__ends_with(path, ".img.gz"))
    return "nifti";
  if (bv__ends_with(path, ".tif") || bv__ends_with(path, ".tiff") || bv__ends_with(path, ".btf") ||
      strchr(path, '*') || strchr(path, ','))
    return "tiff";
  if (bv__ends_with(path, ".h5") || bv__ends_with(path, ".hdf5") || bv__ends_with(path, ".hdf") ||
      strstr(path, ".h5:") || strstr(path, ".hdf5:"))
    return "hdf5";
  if (bv__ends_with(path, ".mrc") || bv__ends_with(path, ".map") || bv__ends_with(path, ".ccp4") ||
      bv__ends_with(path, ".mrcs"))
    return "mrc";
  if (bv__ends_with(path, ".zarr") || bv__ends_with(path, ".zarr/")) return "zarr";
  if (bv__ends_with(path, ".dcm") || bv__ends_with(path, ".dicom")) return "dicom";
  if (bv__ends_with(path, ".raw")) return "raw";
  if (bv__ends_with(path, ".vdb")) return "openvdb";
  return NULL;
}

/* The file whose bytes decide: for HDF5 FILE:/path the FILE, for a stack
 * pattern or list its first entry (the TIFF reader expands it). */
static void first_file(const char *path, char *out, size_t cap) {
  snprintf(out, cap, "%s", path);
  char *c = strstr(out, ".h5:");
  if (c == NULL) c = strstr(out, ".hdf5:");
  if (c != NULL) *strchr(c, ':') = '\0';
  char *comma = strchr(out, ',');
  if (comma) *comma = '\0';
}

static const bv_source_format *by_name(const char *name) {
  for (size_t i = 0; i < sizeof formats / sizeof formats[0]; i++)
    if (!strcmp(formats[i]->name, name)) return formats[i];
  return NULL;
}

/* A message about a data file names the file the user gave too. */
static int name_input(const char *path, int rc, bv_diag *d) {
  if (rc != 0 && d != NULL && strstr(d->msg, path) == NULL) {
    char m[sizeof d->msg];
    snprintf(m, sizeof m, "%s", d->msg);
    bv_diag_set(d, rc, "%s: %s", path, m);
  }
  return rc;
}

/* Whether directory dir is a Zarr array or group (its .zarray or .zgroup). */
static int has_zarr_metadata(const char *dir) {
  char p[4200];
  struct stat st;
  snprintf(p, sizeof p, "%s/.zarray", dir);
  if (stat(p, &st) == 0) return 1;
  snprintf(p, sizeof p, "%s/.zgroup", dir);
  return stat(p, &st) == 0;
}

/* A directory of TIFF pages ("tiff", also when it holds neither), or of
 * DICOM files: one whose name ends in .dcm, or with the DICM magic. */
static const char *dir_kind(const char *dir) {
  DIR *dp = opendir(dir);
  if (dp == NULL) return "tiff";
  int tif = 0, dcm = 0;
  struct dirent *e;
  while ((e = readdir(dp)) != NULL && !tif) {
    if (e->d_name[0] == '.') continue;
    if (bv__ends_with(e->d_name, ".tif") || bv__ends_with(e->d_name, ".tiff")) tif = 1;
    if (dcm || bv__ends_with(e->d_name, ".dcm")) {
      dcm = 1;
      continue;
    }
    char p[4400];
    unsigned char h[132];
    snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
    FILE *fp = fopen(p, "rb");
    if (fp && fread(h, 1, sizeof h, fp) == sizeof h && memcmp(h + 128, "DICM", 4) == 0) dcm = 1;
    if (fp) fclose(fp);
  }
  closedir(dp);
  return dcm && !tif ? "dicom" : "tiff";
}

/* The time step asked for against those the file holds (1 for a volume). */
static int check_step(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  if (s->info.steps == 0) s->info.steps = 1;
  if (o && o->step >= s->info.steps)
    return bv_diag_set(d, BV_EINVAL, "%s: time step %u: the file holds %llu step%s", path, o->step,
                       (unsigned long long)s->info.steps, s->info.steps > 1 ? "s" : "");
  return 0;
}

int bv_source_open(const char *path, const bv_source_opts *o, bv_source **out, bv_diag *d) {
  *out = NULL;
  bv_source_opts none;
  memset(&none, 0, sizeof none);
  if (o == NULL) o = &none;
  const char *want = o->format, *by_name_fmt = name_format(path);
  if (want == NULL) {
    char f[4096];
    first_file(path, f, sizeof f);
    unsigned char head[1024];
    size_t n = 0;
    FILE *fp = strchr(f, '*') ? NULL : fopen(f, "rb");
    if (fp) {
      n = fread(head, 1, sizeof head, fp);
      fclose(fp);
    }
    struct stat sb;
    if (fp == NULL && !strchr(f, '*') && !(stat(f, &sb) == 0 && S_ISDIR(sb.st_mode)))
      return bv_diag_set(d, BV_EIO, "%s: cannot open: %s", f, strerror(errno));
    const char *magic = n ? bv_source_magic(head, n) : NULL;
    if (by_name_fmt && !strcmp(by_name_fmt, "raw") &&
        bv_source_raw_name(path, (uint64_t[3]){0}, &(bv_type){0}) == 0)
      magic = NULL; /* named as raw with its layout: raw, whatever its first bytes look like */
    if (magic && !strcmp(magic, "gzip")) magic = NULL; /* the name says what is inside */
    if (magic && (!strcmp(magic, "brickvol") || !strcmp(magic, "openvdb")))
      return bv_diag_set(d, BV_EUNSUPPORTED, "%s: a %s file, not a volume to import here", path,
                         magic);
    if (magic && by_name_fmt && strcmp(magic, by_name_fmt) != 0 && strcmp(by_name_fmt, "raw") != 0)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: the name says %s but the content is %s (its first bytes)", path,
                         by_name_fmt, magic);
    want = magic ? magic : by_name_fmt;
    struct stat ds;
    if (want == NULL && stat(f, &ds) == 0 && S_ISDIR(ds.st_mode))
      want = has_zarr_metadata(f) ? "zarr" : dir_kind(f); /* Zarr, DICOM slices or TIFF pages */
    if (want && !strcmp(want, "nifti") && !magic && !bv__ends_with(path, ".gz") &&
        !bv__ends_with(path, ".hdr") && !bv__ends_with(path, ".img"))
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: the name says NIfTI but the content is not (no NIfTI magic)", path);
    if (want && !strcmp(want, "nrrd") && !magic)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: the name says NRRD but the content is not (no NRRD000 magic)", path);
    if (want && (!strcmp(want, "hdf5") || !strcmp(want, "tiff")) && !magic && n > 0)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: the name says %s but the content is not (its first bytes)", path,
                         want);
    if (want && !strcmp(want, "raw") &&
        bv_source_raw_name(path, (uint64_t[3]){0}, &(bv_type){0}) != 0 && !o->dims_set)
      return bv_diag_set(
          d, BV_EINVAL,
          "%s: a raw file needs --dims and --type (or a name like vol_256x256x128_uint16.raw)",
          path);
    if (want == NULL)
      return bv_diag_set(d, BV_EUNSUPPORTED,
                         "%s: unknown format (not NRRD, NIfTI, TIFF, HDF5, MRC, DICOM, OpenVDB or "
                         "a brick file by its "
                         "first bytes or name); for raw data give --dims and --type",
                         path);
  }
  const bv_source_format *fmt = by_name(want);
  if (fmt == NULL) return bv_diag_set(d, BV_EINVAL, "--format '%s': unknown", want);
  bv_source *s = calloc(1, sizeof *s);
  if (s == NULL || (s->path = strdup(path)) == NULL) {
    free(s);
    return bv_diag_set(d, BV_ENOMEM, "out of memory");
  }
  s->fmt = fmt;
  s->info.scale = 1;
  for (int a = 0; a < 3; a++) s->info.spacing[a] = 1;
  int rc = fmt->open(s, path, o, d);
  if (rc == 0) rc = check_step(s, path, o, d);
  if (rc == 0) rc = bv__check_dims(path, s->info.dims, bv_type_size(s->info.type), d);
  if (rc != 0) {
    bv_source_close(s);
    return name_input(path, rc, d);
  }
  *out = s;
  return 0;
}

void bv_source_close(bv_source *s) {
  if (s == NULL) return;
  if (s->fmt && s->fmt->close) s->fmt->close(s);
  free(s->path);
  free(s);
}

const bv_source_info *bv_source_get_info(const bv_source *s) { return &s->info; }

int bv_source_read_slices(void *vs, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  bv_source *s = vs;
  if (z0 > s->info.dims[2] || nz > s->info.dims[2] - z0)
    return bv_diag_set(d, BV_EINVAL, "%s: slices %" PRIu64 "+%" PRIu64 " past the volume", s->path,
                       z0, nz);
  return name_input(s->path, s->fmt->read(s, z0, nz, dst, d), d);
}

void bv_source_describe(const bv_source *s, char *out, size_t cap) {
  const bv_source_info *i = &s->info;
  const char *base = strrchr(s->path, '/') ? strrchr(s->path, '/') + 1 : s->path;
  snprintf(out, cap, "%s %.100s %" PRIu64 "x%" PRIu64 "x%" PRIu64 " %s (%s, %s%s)%s%s", i->format,
           base, i->dims[0], i->dims[1], i->dims[2], bv_type_name(i->type), i->file_type,
           i->encoding,
           bv_type_size(i->type) > 1 || strcmp(i->file_type, "uint8")
               ? (i->big_endian ? ", big-endian" : ", little-endian")
               : "",
           i->note[0] ? "; " : "", i->note);
}

typedef struct rawname {
  bv_raw *raw;
} rawname;

static int raw_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  bv_type t = 0;
  uint64_t dims[3] = {0, 0, 0};
  if (bv_source_raw_name(path, dims, &t) != 0 && !o->dims_set)
    return bv_diag_set(
        d, BV_EINVAL,
        "%s: a raw file needs --dims and --type (or a name like vol_256x256x128_uint16.raw)", path);
  if (o->dims_set) memcpy(dims, o->dims, sizeof dims);
  if (o->type) t = (bv_type)o->type;
  if (t == 0) return bv_diag_set(d, BV_EINVAL, "%s: --type is required for raw input", path);
  rawname *r = calloc(1, sizeof *r);
  if (r == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  s->impl = r;
  int rc = bv_raw_open(path, dims, t, o->big_endian, o->offset, &r->raw, d);
  if (rc) return rc;
  bv_source_info *i = &s->info;
  i->format = "raw";
  memcpy(i->dims, dims, sizeof dims);
  i->type = t;
  snprintf(i->file_type, sizeof i->file_type, "%s", bv_type_name(t));
  i->big_endian = o->big_endian && bv_type_size(t) > 1;
  snprintf(i->encoding, sizeof i->encoding, "raw");
  i->data_files = 1;
  if (!o->dims_set) snprintf(i->note, sizeof i->note, "dims and type from the file's name");
  return 0;
}

static int raw_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  return bv_raw_read_slices(((rawname *)s->impl)->raw, z0, nz, dst, d);
}

static void raw_close(bv_source *s) {
  rawname *r = s->impl;
  if (r) bv_raw_close(r->raw);
  free(r);
}

const bv_source_format bv__rawname_format = {"raw", raw_open, raw_read, raw_close};
