// bv_dicom.cc - DICOM series and multi-frame files through GDCM (bv_source.h).
//
// A directory is scanned with gdcm::Scanner (headers only); its image files
// are grouped by series instance UID. With more than one series the caller
// must choose (--series: a number from the list, or the UID). The slices of
// a series are sorted by their position along the slice normal (never by
// file name or instance number), their spacing taken from those positions;
// uneven gaps (a missing slice) and repeated positions are refused, naming
// the positions. A single file holding several frames (enhanced CT/MR, RT
// dose) is one volume as GDCM lays it out. Pixel data are decoded by GDCM
// (every transfer syntax it knows, JPEG, JPEG-LS, JPEG 2000 and RLE
// included), rescale slope and intercept applied (per file where they
// differ). Nothing that identifies the patient (name, ID, birth date) is read
// into anything this reader reports. Every GDCM exception stays here.
#include <gdcmDirectory.h>
#include <gdcmImage.h>
#include <gdcmImageReader.h>
#include <gdcmScanner.h>
#include <gdcmTrace.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <sys/stat.h>
#include <vector>

extern "C" {
#include "bv_source_internal.h"
}

namespace {

const gdcm::Tag T_UID(0x0020, 0x000e), T_SERIES_NO(0x0020, 0x0011), T_MODALITY(0x0008, 0x0060),
    T_DESC(0x0008, 0x103e), T_IPP(0x0020, 0x0032), T_IOP(0x0020, 0x0037), T_ROWS(0x0028, 0x0010),
    T_COLS(0x0028, 0x0011), T_FRAMES(0x0028, 0x0008), T_SLOPE(0x0028, 0x1053),
    T_INTER(0x0028, 0x1052);

struct Slice {
  std::string file;
  double pos = 0, slope = 1, inter = 0;
};

struct Dicom {
  std::vector<Slice> slices; // one per z (a multi-frame file: one entry, frames = dims[2])
  bool multiframe = false, rescaled = false;
  uint64_t dims[3] = {0, 0, 0};
  gdcm::PixelFormat pf;
  std::vector<char> whole; // a multi-frame file, decoded on first read
  std::vector<char> buf;   // one slice's decoded bytes
  std::string modality, desc;
};

// What a message names: the input, and the file of a directory's.
std::string where(const char *path, const std::string &file) {
  return file == path ? std::string(path) : std::string(path) + ": " + file;
}

// Scanner values: trailing spaces and NULs trimmed; "" when absent.
std::string value(const gdcm::Scanner &sc, const std::string &f, const gdcm::Tag &t) {
  const char *v = sc.GetValue(f.c_str(), t);
  std::string s = v ? v : "";
  while (!s.empty() && (s.back() == ' ' || s.back() == '\0')) s.pop_back();
  return s;
}

// n backslash-separated numbers of a DICOM decimal string; false if fewer.
bool numbers(const std::string &s, int n, double *out) {
  const char *p = s.c_str();
  for (int i = 0; i < n; i++) {
    char *end;
    out[i] = strtod(p, &end);
    if (end == p || !std::isfinite(out[i])) return false;
    p = end;
    while (*p == ' ') p++;
    if (i + 1 < n) {
      if (*p != '\\') return false;
      p++;
    }
  }
  return true;
}

// The regular files of dir (not recursing), or path itself.
int list_files(const char *path, std::vector<std::string> &files, bv_diag *d) {
  struct stat st;
  if (stat(path, &st) != 0) return bv_diag_set(d, BV_EIO, "%s: cannot open", path);
  if (!S_ISDIR(st.st_mode)) {
    files.push_back(path);
    return 0;
  }
  gdcm::Directory dir;
  dir.Load(path, false);
  files = dir.GetFilenames();
  std::sort(files.begin(), files.end());
  if (files.empty()) return bv_diag_set(d, BV_EFORMAT, "%s: the directory holds no file", path);
  return 0;
}

struct Series {
  std::string uid, modality, desc;
  long number = 0;
  std::vector<std::string> files;
};

// The image files the scanner read, grouped by series (in series number order).
std::vector<Series> group(const gdcm::Scanner &sc, const std::vector<std::string> &files) {
  std::map<std::string, Series> by;
  for (const std::string &f : files) {
    if (!sc.IsKey(f.c_str()) || value(sc, f, T_ROWS).empty() || value(sc, f, T_COLS).empty())
      continue;
    Series &s = by[value(sc, f, T_UID)];
    if (s.files.empty()) {
      s.uid = value(sc, f, T_UID);
      s.modality = value(sc, f, T_MODALITY);
      s.desc = value(sc, f, T_DESC);
      s.number = atol(value(sc, f, T_SERIES_NO).c_str());
    }
    s.files.push_back(f);
  }
  std::vector<Series> out;
  for (auto &kv : by) out.push_back(kv.second);
  std::stable_sort(out.begin(), out.end(),
                   [](const Series &a, const Series &b) { return a.number < b.number; });
  return out;
}

// The series --series names (its number in the list, from 1, or its UID).
int choose(const std::vector<Series> &all, const char *want, const char *path, size_t *pick,
           bv_diag *d) {
  if (all.empty())
    return bv_diag_set(d, BV_EFORMAT, "%s: no DICOM image (no file with pixel rows and columns)",
                       path);
  if (want == nullptr && all.size() == 1) {
    *pick = 0;
    return 0;
  }
  for (size_t i = 0; want && i < all.size(); i++)
    if (all[i].uid == want || std::to_string(i + 1) == want) {
      *pick = i;
      return 0;
    }
  std::string list;
  for (size_t i = 0; i < all.size() && list.size() < 600; i++)
    list += "; " + std::to_string(i + 1) + ": " + all[i].uid + " (" + all[i].modality + ", '" +
            all[i].desc + "', " + std::to_string(all[i].files.size()) + " files)";
  if (want)
    return bv_diag_set(d, BV_EINVAL, "%s: --series %s: no such series (it holds %zu%s)", path, want,
                       all.size(), list.c_str());
  return bv_diag_set(d, BV_EINVAL, "%s: %zu series: choose one with --series N or UID%s", path,
                     all.size(), list.c_str());
}

// Slices sorted along the normal of their common orientation, evenly spaced.
int sort_slices(const gdcm::Scanner &sc, const Series &se, Dicom *m, double *dz, double iop[6],
                const char *path, bv_diag *d) {
  if (!numbers(value(sc, se.files[0], T_IOP), 6, iop))
    return bv_diag_set(d, BV_EFORMAT, "%s: no image orientation (0020,0037)",
                       where(path, se.files[0]).c_str());
  const double n[3] = {iop[1] * iop[5] - iop[2] * iop[4], iop[2] * iop[3] - iop[0] * iop[5],
                       iop[0] * iop[4] - iop[1] * iop[3]};
  for (const std::string &f : se.files) {
    double o[6], p[3];
    if (!numbers(value(sc, f, T_IOP), 6, o) || !numbers(value(sc, f, T_IPP), 3, p))
      return bv_diag_set(d, BV_EFORMAT, "%s: no image position or orientation",
                         where(path, f).c_str());
    for (int k = 0; k < 6; k++)
      if (std::fabs(o[k] - iop[k]) > 1e-4)
        return bv_diag_set(d, BV_EFORMAT, "%s: its orientation differs from the series'",
                           where(path, f).c_str());
    Slice s;
    s.file = f;
    s.pos = p[0] * n[0] + p[1] * n[1] + p[2] * n[2];
    double v;
    if (numbers(value(sc, f, T_SLOPE), 1, &v) && v != 0) s.slope = v;
    if (numbers(value(sc, f, T_INTER), 1, &v)) s.inter = v;
    m->slices.push_back(s);
  }
  std::sort(m->slices.begin(), m->slices.end(),
            [](const Slice &a, const Slice &b) { return a.pos < b.pos; });
  const size_t N = m->slices.size();
  for (size_t i = 0; i + 1 < N; i++)
    if (!(m->slices[i + 1].pos - m->slices[i].pos > 1e-6))
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: slices %zu and %zu: two slices at one position (%g mm along the "
                         "normal): %s and %s",
                         path, i, i + 1, m->slices[i].pos, m->slices[i].file.c_str(),
                         m->slices[i + 1].file.c_str());
  *dz = N > 1 ? (m->slices[N - 1].pos - m->slices[0].pos) / double(N - 1) : 1;
  for (size_t i = 0; i + 1 < N; i++) {
    const double g = m->slices[i + 1].pos - m->slices[i].pos;
    if (!(g > 1e-6) || std::fabs(g - *dz) > 0.01 * *dz)
      return bv_diag_set(
          d, BV_EFORMAT,
          "%s: slices %zu and %zu (at %g and %g mm along the normal) are %g mm "
          "apart, the series' spacing is %g mm: %s",
          path, i, i + 1, m->slices[i].pos, m->slices[i + 1].pos, g, *dz,
          g <= 1e-6 ? "two slices at one position" : "a slice missing or uneven gaps");
  }
  return 0;
}

// The voxel type of the pixel format (rescaled: f32).
int voxel_type(const gdcm::PixelFormat &pf, bool rescaled, bv_source_info *i, const char *path,
               bv_diag *d) {
  if (pf.GetSamplesPerPixel() != 1)
    return bv_diag_set(d, BV_EUNSUPPORTED, "%s: %u samples per pixel (colour): not a volume", path,
                       (unsigned)pf.GetSamplesPerPixel());
  snprintf(i->file_type, sizeof i->file_type, "%s", pf.GetScalarTypeAsString());
  switch (pf.GetScalarType()) {
  case gdcm::PixelFormat::UINT8: i->type = BV_TYPE_U8; break;
  case gdcm::PixelFormat::INT8: i->type = BV_TYPE_I16; break;
  case gdcm::PixelFormat::UINT16: i->type = BV_TYPE_U16; break;
  case gdcm::PixelFormat::INT16: i->type = BV_TYPE_I16; break;
  case gdcm::PixelFormat::UINT32:
  case gdcm::PixelFormat::INT32:
  case gdcm::PixelFormat::FLOAT32:
  case gdcm::PixelFormat::FLOAT64: i->type = BV_TYPE_F32; break;
  default:
    return bv_diag_set(d, BV_EUNSUPPORTED, "%s: pixels of %s: not read", path,
                       pf.GetScalarTypeAsString());
  }
  if (rescaled) i->type = BV_TYPE_F32;
  return 0;
}

// Spacing, origin and the frame from the orientation: rows, columns and the
// slice normal as the voxel axes (LPS, DICOM's patient space).
int frame(const double iop[6], const double ipp0[3], const double sp[3], bv_source_info *i,
          const char *path, bv_diag *d) {
  const double n[3] = {iop[1] * iop[5] - iop[2] * iop[4], iop[2] * iop[3] - iop[0] * iop[5],
                       iop[0] * iop[4] - iop[1] * iop[3]};
  const double c[3][3] = {{iop[0], iop[1], iop[2]}, {iop[3], iop[4], iop[5]}, {n[0], n[1], n[2]}};
  if (bv__frame_direction(c, i->direction) != 0)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: image orientation (0020,0037) %g\\%g\\%g\\%g\\%g\\%g: rows and columns "
                       "are not perpendicular unit vectors",
                       path, iop[0], iop[1], iop[2], iop[3], iop[4], iop[5]);
  for (int a = 0; a < 3; a++) {
    i->spacing[a] = sp[a];
    i->origin[a] = ipp0[a];
    if (!(sp[a] > 0) || !std::isfinite(sp[a]))
      return bv_diag_set(d, BV_EFORMAT, "%s: voxel spacing %g along %c", path, sp[a], "xyz"[a]);
  }
  i->spacing_known = i->origin_known = i->direction_known = 1;
  i->space = BV_SPACE_LPS;
  return 0;
}

// One image file decoded (its header and pixel data) by GDCM.
// GDCM reads a file cut short inside its pixel data, pads it, and says so
// only as a warning: the warnings are caught to refuse such a file.
int decode(const std::string &file, gdcm::ImageReader &r, const char *path, bv_diag *d) {
  r.SetFileName(file.c_str());
  std::ostringstream warnings;
  gdcm::Trace::SetWarningStream(warnings);
  gdcm::Trace::SetWarning(true);
  const bool ok = r.Read();
  gdcm::Trace::SetWarning(false);
  if (!ok)
    return bv_diag_set(d, BV_EFORMAT, "%s: GDCM cannot read it as a DICOM image",
                       where(path, file).c_str());
  if (warnings.str().find("Incomplete Pixel Data") != std::string::npos)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: the pixel data are cut short (truncated)",
                       where(path, file).c_str());
  return 0;
}

void note(Dicom *m, bv_source_info *i, size_t nfiles, double slope, double inter) {
  int w = snprintf(i->note, sizeof i->note, "modality %s, series '%.60s', %zu file%s",
                   m->modality.empty() ? "?" : m->modality.c_str(), m->desc.c_str(), nfiles,
                   nfiles > 1 ? "s" : "");
  if (m->rescaled)
    w += snprintf(i->note + w, sizeof i->note - size_t(w),
                  ", rescale slope %g intercept %g applied%s", slope, inter,
                  m->multiframe ? "" : " (per file)");
  w += bv__frame_note(i, i->note + w, sizeof i->note - size_t(w));
}

int open_series(Dicom *m, bv_source_info *i, const gdcm::Scanner &sc, const Series &se,
                const char *path, bv_diag *d) {
  gdcm::ImageReader r;
  int rc = decode(se.files[0], r, path, d);
  if (rc) return rc;
  const gdcm::Image &im = r.GetImage();
  m->pf = im.GetPixelFormat();
  m->modality = se.modality, m->desc = se.desc;
  double iop[6], dz = 1, ipp0[3];
  bool no_frame = false;
  m->multiframe = se.files.size() == 1 && im.GetNumberOfDimensions() == 3 && im.GetDimension(2) > 1;
  if (m->multiframe) {
    m->slices.push_back(Slice{se.files[0], 0, im.GetSlope(), im.GetIntercept()});
    for (int k = 0; k < 6; k++) iop[k] = im.GetDirectionCosines(k);
    for (int a = 0; a < 3; a++) ipp0[a] = im.GetOrigin(a);
    dz = im.GetSpacing(2);
  } else if (se.files.size() == 1 && value(sc, se.files[0], T_IOP).empty()) {
    // one image without a place in the world (a secondary capture): as stored
    m->slices.push_back(Slice{se.files[0], 0, im.GetSlope(), im.GetIntercept()});
    const double id[6] = {1, 0, 0, 0, 1, 0};
    std::copy(id, id + 6, iop);
    ipp0[0] = ipp0[1] = ipp0[2] = 0;
    no_frame = true;
  } else {
    if ((rc = sort_slices(sc, se, m, &dz, iop, path, d)) != 0) return rc;
    gdcm::ImageReader r0;
    if ((rc = decode(m->slices[0].file, r0, path, d)) != 0) return rc;
    for (int a = 0; a < 3; a++) ipp0[a] = r0.GetImage().GetOrigin(a);
  }
  m->dims[0] = im.GetDimension(0), m->dims[1] = im.GetDimension(1);
  m->dims[2] = m->multiframe ? im.GetDimension(2) : m->slices.size();
  for (const Slice &s : m->slices) m->rescaled |= s.slope != 1 || s.inter != 0;
  if ((rc = voxel_type(m->pf, m->rescaled, i, path, d)) != 0) return rc;
  const double sp[3] = {im.GetSpacing(0), im.GetSpacing(1), dz};
  if ((rc = frame(iop, ipp0, sp, i, path, d)) != 0) return rc;
  if (no_frame) i->direction_known = i->origin_known = 0; /* axis-aligned, as stored */
  for (int a = 0; a < 3; a++) i->dims[a] = m->dims[a];
  i->format = "dicom";
  i->data_files = se.files.size();
  const gdcm::TransferSyntax &tsx = r.GetFile().GetHeader().GetDataSetTransferSyntax();
  const char *tn = gdcm::TransferSyntax::GetTSString(tsx);
  snprintf(i->encoding, sizeof i->encoding, "%s", tn ? tn : "DICOM");
  i->big_endian = m->pf.GetPixelSize() > 1 && tsx == gdcm::TransferSyntax::ExplicitVRBigEndian;
  note(m, i, se.files.size(), m->slices[0].slope, m->slices[0].inter);
  return 0;
}

int dicom_open_impl(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d,
                    bool check_all) {
  gdcm::Trace::SetDebug(false);
  gdcm::Trace::SetWarning(false);
  gdcm::Trace::SetError(false); // its messages go to stderr; ours name the file
  auto *m = new Dicom;
  s->impl = m;
  std::vector<std::string> files;
  int rc = list_files(path, files, d);
  if (rc) return rc;
  gdcm::Scanner sc;
  for (const gdcm::Tag &t : {T_UID, T_SERIES_NO, T_MODALITY, T_DESC, T_IPP, T_IOP, T_ROWS, T_COLS,
                             T_FRAMES, T_SLOPE, T_INTER})
    sc.AddTag(t);
  if (!sc.Scan(files)) return bv_diag_set(d, BV_EFORMAT, "%s: GDCM cannot scan the files", path);
  const std::vector<Series> all = group(sc, files);
  size_t pick = 0;
  if ((rc = choose(all, o ? o->series : nullptr, path, &pick, d)) != 0) return rc;
  rc = open_series(m, &s->info, sc, all[pick], path, d);
  for (size_t k = 1; rc == 0 && check_all && k < m->slices.size(); k++) {
    gdcm::ImageReader r; // every file read whole once (in the checking child)
    rc = decode(m->slices[k].file, r, path, d);
  }
  return rc;
}

// Debian's GDCM asserts (aborts) on a file cut short inside its header, in
// the scanner and the readers alike. So the whole open runs first in a
// child process (bv__probe_in_child), every file of the series read whole
// there; only when it succeeds does this process read them, and a child
// killed by a signal is a damaged file, not a crash.
struct Probe {
  const char *path;
  const bv_source_opts *o;
};

int probe_open(void *ctx, bv_diag *d) {
  const Probe *p = static_cast<const Probe *>(ctx);
  bv_source tmp{};
  try {
    const int rc = dicom_open_impl(&tmp, p->path, p->o, d, true);
    delete static_cast<Dicom *>(tmp.impl);
    return rc;
  } catch (...) {
    return bv_diag_set(d, BV_EFORMAT, "%s: DICOM: GDCM failed", p->path);
  }
}

int checked_in_child(const char *path, const bv_source_opts *o, bv_diag *d) {
  Probe p{path, o};
  int sig = -1;
  const int rc = bv__probe_in_child(probe_open, &p, 1, &sig, d);
  if (rc == BV_ECHILD)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: GDCM gave up reading it (%s %d): a damaged or truncated DICOM file",
                       path, sig > 0 ? "signal" : "status", sig);
  return rc;
}

// n decoded voxels of the pixel format as the source's type, rescaled.
template <typename T>
void put(const T *src, uint64_t n, const bv_source_info *i, double slope, double inter, void *dst) {
  for (uint64_t k = 0; k < n; k++) {
    const double v = double(src[k]) * slope + inter;
    switch (i->type) {
    case BV_TYPE_U8: static_cast<uint8_t *>(dst)[k] = uint8_t(v); break;
    case BV_TYPE_U16: static_cast<uint16_t *>(dst)[k] = uint16_t(v); break;
    case BV_TYPE_I16: static_cast<int16_t *>(dst)[k] = int16_t(v); break;
    default: static_cast<float *>(dst)[k] = float(v); break;
    }
  }
}

int convert(const Dicom *m, const char *src, uint64_t n, const bv_source_info *i, double slope,
            double inter, void *dst, const char *path, bv_diag *d) {
  switch (m->pf.GetScalarType()) {
  case gdcm::PixelFormat::UINT8: put((const uint8_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::INT8: put((const int8_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::UINT16: put((const uint16_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::INT16: put((const int16_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::UINT32: put((const uint32_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::INT32: put((const int32_t *)src, n, i, slope, inter, dst); break;
  case gdcm::PixelFormat::FLOAT32: put((const float *)src, n, i, slope, inter, dst); break;
  default: put((const double *)src, n, i, slope, inter, dst); break;
  }
  if (i->type == BV_TYPE_F32)
    for (uint64_t k = 0; k < n; k++)
      if (!std::isfinite(static_cast<float *>(dst)[k]))
        return bv_diag_set(d, BV_ERANGE, "%s: voxel %llu is not finite after rescaling", path,
                           (unsigned long long)k);
  return 0;
}

// The decoded bytes of file, checked against the series' geometry.
int pixels(Dicom *m, const std::string &file, std::vector<char> &out, uint64_t want,
           const char *path, bv_diag *d) {
  gdcm::ImageReader r;
  int rc = decode(file, r, path, d);
  if (rc) return rc;
  const gdcm::Image &im = r.GetImage();
  if (im.GetDimension(0) != m->dims[0] || im.GetDimension(1) != m->dims[1] ||
      !(im.GetPixelFormat() == m->pf))
    return bv_diag_set(d, BV_EFORMAT, "%s: its size or pixel format differs from the series'",
                       where(path, file).c_str());
  if (im.GetBufferLength() != want)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: %lu bytes of pixels, expected %llu",
                       where(path, file).c_str(), im.GetBufferLength(), (unsigned long long)want);
  out.resize(want);
  if (!im.GetBuffer(out.data()))
    return bv_diag_set(d, BV_EFORMAT, "%s: GDCM cannot decode its pixel data",
                       where(path, file).c_str());
  return 0;
}

int dicom_read_impl(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  Dicom *m = static_cast<Dicom *>(s->impl);
  const bv_source_info *i = &s->info;
  const uint64_t px = m->dims[0] * m->dims[1], es = m->pf.GetPixelSize(),
                 ts = bv_type_size(i->type);
  for (uint64_t k = 0; k < nz; k++) {
    const uint64_t z = z0 + k;
    char *out = static_cast<char *>(dst) + k * px * ts;
    int rc;
    if (m->multiframe) {
      if (m->whole.empty() &&
          (rc = pixels(m, m->slices[0].file, m->whole, px * es * m->dims[2], s->path, d)) != 0)
        return rc;
      rc = convert(m, m->whole.data() + z * px * es, px, i, m->slices[0].slope, m->slices[0].inter,
                   out, s->path, d);
    } else {
      if ((rc = pixels(m, m->slices[z].file, m->buf, px * es, s->path, d)) != 0) return rc;
      rc =
          convert(m, m->buf.data(), px, i, m->slices[z].slope, m->slices[z].inter, out, s->path, d);
    }
    if (rc) return rc;
  }
  return 0;
}

} // namespace

extern "C" {

static int dicom_open(bv_source *s, const char *path, const bv_source_opts *o, bv_diag *d) {
  int rc = checked_in_child(path, o, d);
  if (rc != 0) return rc;
  try {
    return dicom_open_impl(s, path, o, d, false);
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_EFORMAT, "%s: DICOM: %s", path, e.what());
  } catch (...) {
    return bv_diag_set(d, BV_EFORMAT, "%s: DICOM: GDCM failed", path);
  }
}

static int dicom_read(bv_source *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  try {
    return dicom_read_impl(s, z0, nz, dst, d);
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_EFORMAT, "%s: DICOM: %s", s->path, e.what());
  } catch (...) {
    return bv_diag_set(d, BV_EFORMAT, "%s: DICOM: GDCM failed", s->path);
  }
}

static void dicom_close(bv_source *s) {
  delete static_cast<Dicom *>(s->impl);
  s->impl = nullptr;
}

const bv_source_format bv__dicom_format = {"dicom", dicom_open, dicom_read, dicom_close};
}
