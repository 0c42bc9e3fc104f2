// bv_vdb.cc - the OpenVDB shim (with formats/dicom, brickvol's C++).
// It reads grids with OpenVDB and hands leaf nodes and tiles to C through the
// extern "C" API of bv_vdb.h. Every OpenVDB exception is caught here and
// becomes a BV_E* code with a message; none crosses into C.
#include "bv_vdb.h"

#include <openvdb/openvdb.h>
#include <openvdb/tools/LevelSetSphere.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

namespace {

struct Leaf {
  int64_t origin[3];
  float values[512];
  uint8_t active[512];
};

struct Tile {
  int64_t origin[3];
  int64_t dim;
  float value;
};

std::once_flag init_once;

void init() {
  std::call_once(init_once, [] { openvdb::initialize(); });
}

template <typename GridT>
void collect(const GridT &grid, const openvdb::CoordBBox &bb, std::vector<Leaf> &leaves,
             std::vector<Tile> &tiles) {
  const auto &tree = grid.tree();
  for (auto it = tree.cbeginLeaf(); it; ++it) {
    Leaf l;
    const openvdb::Coord o = it->origin();
    for (int a = 0; a < 3; a++) l.origin[a] = o[a] - bb.min()[a];
    for (int x = 0; x < 8; x++)
      for (int y = 0; y < 8; y++)
        for (int z = 0; z < 8; z++) {
          openvdb::Index n = it->coordToOffset(o + openvdb::Coord(x, y, z));
          int i = x + 8 * (y + 8 * z);
          l.values[i] = static_cast<float>(it->getValue(n));
          l.active[i] = it->isValueOn(n) ? 1 : 0;
        }
    leaves.push_back(l);
  }
  for (auto it = tree.cbeginValueOn(); it; ++it) {
    if (!it.isTileValue()) continue;
    openvdb::CoordBBox tb = it.getBoundingBox();
    Tile t;
    for (int a = 0; a < 3; a++) t.origin[a] = tb.min()[a] - bb.min()[a];
    t.dim = tb.dim()[0];
    t.value = static_cast<float>(*it);
    tiles.push_back(t);
  }
}

template <typename GridT>
float probe(const GridT &grid, const openvdb::Coord &c, int *active) {
  auto acc = grid.getConstUnsafeAccessor(); // not registered with the tree: cheap to make
  *active = acc.isValueOn(c) ? 1 : 0;
  return *active ? static_cast<float>(acc.getValue(c)) : static_cast<float>(grid.background());
}

} // namespace

struct bv_vdb {
  std::string path;
  std::vector<bv_vdb_grid_info> infos;
  openvdb::GridBase::Ptr grid;
  openvdb::CoordBBox bbox;
  bv_vdb_meta meta;
  std::vector<Leaf> leaves; // sorted by origin z
  std::vector<Tile> tiles;
};

extern "C" {

int bv_vdb_open(const char *path, bv_vdb **out, bv_diag *d) {
  *out = nullptr;
  try {
    init();
    FILE *probe_f = std::fopen(path, "rb");
    if (probe_f == nullptr)
      return bv_diag_set(d, BV_EIO, "%s: cannot open: %s", path, std::strerror(errno));
    std::fclose(probe_f);
    std::unique_ptr<bv_vdb> v(new bv_vdb());
    v->path = path;
    openvdb::io::File file(path);
    file.open(false);
    openvdb::GridPtrVecPtr grids = file.readAllGridMetadata();
    for (const auto &g : *grids) {
      bv_vdb_grid_info gi{};
      std::snprintf(gi.name, sizeof gi.name, "%s", g->getName().c_str());
      std::snprintf(gi.type, sizeof gi.type, "%s", g->valueType().c_str());
      std::snprintf(gi.grid_class, sizeof gi.grid_class, "%s",
                    openvdb::GridBase::gridClassToString(g->getGridClass()).c_str());
      gi.scalar = g->isType<openvdb::FloatGrid>() || g->isType<openvdb::DoubleGrid>() ||
                  g->isType<openvdb::Int32Grid>();
      v->infos.push_back(gi);
    }
    file.close();
    if (v->infos.empty())
      return bv_diag_set(d, BV_EFORMAT, "%s: no grids in the file (empty or truncated)", path);
    *out = v.release();
    return 0;
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_EFORMAT, "%s: not a readable OpenVDB file: %s", path, e.what());
  }
}

void bv_vdb_close(bv_vdb *v) { delete v; }

int bv_vdb_grid_count(const bv_vdb *v) { return static_cast<int>(v->infos.size()); }

const bv_vdb_grid_info *bv_vdb_grid(const bv_vdb *v, int i) {
  return &v->infos[static_cast<size_t>(i)];
}

/* The grid named name, or the file's first scalar one: its index, or -1
 * with d saying why. */
static int find_grid(const bv_vdb *v, const char *name, bv_diag *d) {
  const char *path = v->path.c_str();
  for (size_t i = 0; i < v->infos.size(); i++)
    if (name ? std::strcmp(v->infos[i].name, name) == 0 : v->infos[i].scalar)
      return static_cast<int>(i);
  if (name)
    bv_diag_set(d, BV_ENOTFOUND, "%s: no grid named '%s' (see bricktool info)", path, name);
  else if (v->infos.empty())
    bv_diag_set(d, BV_EINVAL, "%s: the file holds no grids", path);
  else
    bv_diag_set(d, BV_EUNSUPPORTED,
                "%s: no scalar grid: grid '%s' has type %s (only float, "
                "double, half and int32 grids can be bricked)",
                path, v->infos[0].name, v->infos[0].type);
  return -1;
}

/* Whether the grid's transform is a scale and translation only (an affine
 * map may still be one). */
static bool axis_aligned(const openvdb::math::MapBase &map) {
  if (map.isType<openvdb::math::ScaleMap>() || map.isType<openvdb::math::UniformScaleMap>() ||
      map.isType<openvdb::math::ScaleTranslateMap>() ||
      map.isType<openvdb::math::UniformScaleTranslateMap>() ||
      map.isType<openvdb::math::TranslationMap>())
    return true;
  if (!map.isLinear()) return false;
  openvdb::math::Mat4d m = map.getAffineMap()->getMat4();
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++)
      if (r != c && std::fabs(m(r, c)) > 1e-12) return false;
  for (int a = 0; a < 3; a++)
    if (!(m(a, a) > 0)) return false;
  return true;
}

/* The grid's active leaves and tiles inside bb, sorted by z; its background. */
static int collect_grid(bv_vdb *v, const openvdb::CoordBBox &bb, const char *gname,
                        double *background, bv_diag *d) {
  v->leaves.clear();
  v->tiles.clear();
  try {
    if (auto fg = openvdb::gridPtrCast<openvdb::FloatGrid>(v->grid)) {
      collect(*fg, bb, v->leaves, v->tiles);
      *background = fg->background();
    } else if (auto dg = openvdb::gridPtrCast<openvdb::DoubleGrid>(v->grid)) {
      collect(*dg, bb, v->leaves, v->tiles);
      *background = dg->background();
    } else if (auto ig = openvdb::gridPtrCast<openvdb::Int32Grid>(v->grid)) {
      collect(*ig, bb, v->leaves, v->tiles);
      *background = ig->background();
    }
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_ENOMEM, "%s: grid '%s': %s", v->path.c_str(), gname, e.what());
  }
  std::sort(v->leaves.begin(), v->leaves.end(),
            [](const Leaf &a, const Leaf &b) { return a.origin[2] < b.origin[2]; });
  return 0;
}

static void fill_meta(bv_vdb *v, const openvdb::CoordBBox &bb, double background) {
  const openvdb::GridBase &g = *v->grid;
  bv_vdb_meta &m = v->meta;
  std::memset(&m, 0, sizeof m);
  openvdb::Vec3d vs = g.transform().voxelSize(), o = g.transform().indexToWorld(bb.min());
  for (int a = 0; a < 3; a++) {
    m.bbox_min[a] = bb.min()[a];
    m.dims[a] = bb.dim()[a];
    m.spacing[a] = vs[a];
    m.origin[a] = o[a];
  }
  m.background = background;
  m.level_set = g.getGridClass() == openvdb::GRID_LEVEL_SET;
  m.active_voxels = g.activeVoxelCount();
  m.leaves = v->leaves.size();
  m.tiles = v->tiles.size();
}

int bv_vdb_select(bv_vdb *v, const char *name, bv_vdb_meta *meta, bv_diag *d) {
  const char *path = v->path.c_str();
  const int index = find_grid(v, name, d);
  if (index < 0) return d->code;
  const bv_vdb_grid_info &gi = v->infos[static_cast<size_t>(index)];
  if (!gi.scalar)
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: grid '%s' has type %s: only scalar grids (float, "
                       "double, half, int32) can be bricked",
                       path, gi.name, gi.type);
  try {
    openvdb::io::File file(path);
    file.open(false);
    v->grid = file.readGrid(gi.name);
    file.close();
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_EFORMAT, "%s: grid '%s' cannot be read: %s", path, gi.name, e.what());
  }
  openvdb::math::MapBase::ConstPtr map = v->grid->transform().baseMap();
  if (!axis_aligned(*map))
    return bv_diag_set(d, BV_EUNSUPPORTED,
                       "%s: grid '%s' has a %s transform (rotated, sheared or "
                       "non-linear), which a brick file cannot represent",
                       path, gi.name, map->type().c_str());
  openvdb::CoordBBox bb = v->grid->evalActiveVoxelBoundingBox();
  if (bb.empty() || v->grid->activeVoxelCount() == 0)
    return bv_diag_set(d, BV_EINVAL, "%s: grid '%s' has no active voxels", path, gi.name);
  v->bbox = bb;
  double background = 0;
  int rc = collect_grid(v, bb, gi.name, &background, d);
  if (rc) return rc;
  fill_meta(v, bb, background);
  if (!std::isfinite(background))
    return bv_diag_set(d, BV_ERANGE, "%s: grid '%s' has a non-finite background", path, gi.name);
  if (meta) *meta = v->meta;
  return 0;
}

int bv_vdb_blocks(const bv_vdb *v, int64_t z0, int64_t z1, bv_vdb_block_fn fn, void *ctx) {
  /* leaves are sorted by origin z: start at the first that can reach z0 */
  auto it = std::lower_bound(v->leaves.begin(), v->leaves.end(), z0 - 7,
                             [](const Leaf &l, int64_t z) { return l.origin[2] < z; });
  for (; it != v->leaves.end() && it->origin[2] < z1; ++it) {
    bv_vdb_block b{};
    std::memcpy(b.origin, it->origin, sizeof b.origin);
    b.dim = 8;
    b.values = it->values;
    b.active = it->active;
    int rc = fn(ctx, &b);
    if (rc) return rc;
  }
  for (const Tile &t : v->tiles) {
    if (t.origin[2] >= z1 || t.origin[2] + t.dim <= z0) continue;
    bv_vdb_block b{};
    std::memcpy(b.origin, t.origin, sizeof b.origin);
    b.dim = t.dim;
    b.value = t.value;
    int rc = fn(ctx, &b);
    if (rc) return rc;
  }
  return 0;
}

void bv_vdb__meta(const bv_vdb *v, bv_vdb_meta *m) { *m = v->meta; }

float bv_vdb_value_at(const bv_vdb *v, const int64_t ijk[3], int *active) {
  openvdb::Coord c(static_cast<int>(ijk[0]), static_cast<int>(ijk[1]), static_cast<int>(ijk[2]));
  if (auto fg = openvdb::gridConstPtrCast<openvdb::FloatGrid>(v->grid))
    return probe(*fg, c, active);
  if (auto dg = openvdb::gridConstPtrCast<openvdb::DoubleGrid>(v->grid))
    return probe(*dg, c, active);
  if (auto ig = openvdb::gridConstPtrCast<openvdb::Int32Grid>(v->grid))
    return probe(*ig, c, active);
  *active = 0;
  return 0;
}

} // extern "C"

/* Test grids (bv_vdb.h): each kind made by one function, on transform xf. */
typedef openvdb::math::Transform::Ptr xform;

/* Sets value f(q) at every voxel of a ball of radius r around c, q the
 * distance over r (q <= 1). */
template <typename Acc, typename F>
static void ball(Acc &acc, const int c[3], double r, F f) {
  const int R = static_cast<int>(std::ceil(r));
  for (int x = -R; x <= R; x++)
    for (int y = -R; y <= R; y++)
      for (int z = -R; z <= R; z++) {
        const double q = std::sqrt(double(x * x + y * y + z * z)) / r;
        if (q <= 1) acc.setValue(openvdb::Coord(c[0] + x, c[1] + y, c[2] + z), f(q));
      }
}

/* A fog sphere of the grid's value type (blobs: a few small ones scattered
 * over a large box, about 1% active, and an active constant tile covering
 * one leaf-sized 8^3 region). */
template <typename G>
static openvdb::GridBase::Ptr fog(const std::string &k, double r, const xform &xf) {
  typename G::Ptr grid = G::create(0);
  auto acc = grid->getAccessor();
  typedef typename G::ValueType V;
  if (k == "blobs") {
    static const int centres[6][3] = {{0, 0, 0},     {90, 10, -60},   {-80, 70, 30},
                                      {40, -90, 80}, {-50, -40, -90}, {85, 85, 85}};
    for (const auto &c : centres)
      ball(acc, c, r, [](double q) { return static_cast<V>(1 - q * q); });
    grid->tree().addTile(1, openvdb::Coord(-128, -128, 0), static_cast<V>(0.5), true);
  } else {
    const int c[3] = {0, 0, 0};
    const bool integer = k == "int-sphere";
    ball(acc, c, r,
         [&](double q) { return static_cast<V>(integer ? std::floor(100 * (1 - q)) : 1 - q); });
  }
  grid->setTransform(xf);
  grid->setGridClass(openvdb::GRID_FOG_VOLUME);
  return grid;
}

/* 27 spheres of radius r on a lattice of pitch 10 r: about 1 % of the active
 * bounding box is active. Values fall off from 1 to 0. */
static openvdb::GridBase::Ptr spread(double r, const xform &xf) {
  auto grid = openvdb::FloatGrid::create(0.0f);
  auto acc = grid->getAccessor();
  const int S = static_cast<int>(10 * r);
  for (int cx = -1; cx <= 1; cx++)
    for (int cy = -1; cy <= 1; cy++)
      for (int cz = -1; cz <= 1; cz++) {
        const int c[3] = {cx * S, cy * S, cz * S};
        ball(acc, c, r, [](double q) { return static_cast<float>(1 - q); });
      }
  grid->setTransform(xf);
  grid->setGridClass(openvdb::GRID_FOG_VOLUME);
  return grid;
}

/* A small sphere and, beside it, one active 128^3 tile of value 0.75. */
static openvdb::GridBase::Ptr sphere_and_tile(double r, const xform &xf) {
  auto grid = openvdb::FloatGrid::create(0.0f);
  auto acc = grid->getAccessor();
  const int c[3] = {0, 0, 0};
  ball(acc, c, r, [](double q) { return static_cast<float>(1 - q); });
  grid->tree().addTile(2, openvdb::Coord(128, 0, 0), 0.75f, true);
  grid->setTransform(xf);
  return grid;
}

/* The grids the importer refuses or finds nothing in: a vector grid, an
 * empty one, a rotated one. NULL for another kind. */
static openvdb::GridBase::Ptr refused(const std::string &k) {
  if (k == "vector") {
    auto g = openvdb::Vec3SGrid::create();
    g->getAccessor().setValue(openvdb::Coord(1, 2, 3), openvdb::Vec3s(1, 0, 0));
    return g;
  }
  if (k == "empty") return openvdb::FloatGrid::create(0.0f);
  if (k != "rotated") return nullptr;
  auto g = openvdb::FloatGrid::create(0.0f);
  g->getAccessor().setValue(openvdb::Coord(1, 2, 3), 1.0f);
  auto rx = openvdb::math::Transform::createLinearTransform(1.0);
  rx->postRotate(0.3, openvdb::math::Z_AXIS);
  g->setTransform(rx);
  return g;
}

extern "C" {

int bv_vdb_write_test_grid(const char *path, const char *kind, const char *name, double r,
                           double voxel, bv_diag *d) {
  try {
    init();
    std::string k(kind);
    auto xf = openvdb::math::Transform::createLinearTransform(voxel);
    xf->postTranslate(openvdb::Vec3d(1.5, -2.0, 0.25));
    openvdb::GridBase::Ptr g;
    if (k == "level-set") {
      g = openvdb::tools::createLevelSetSphere<openvdb::FloatGrid>(
          static_cast<float>(r * voxel), openvdb::Vec3f(0, 0, 0), static_cast<float>(voxel), 3.0f);
      g->setTransform(xf);
    } else if (k == "double-sphere") {
      g = fog<openvdb::DoubleGrid>(k, r, xf);
    } else if (k == "int-sphere") {
      g = fog<openvdb::Int32Grid>(k, r, xf);
    } else if (k == "fog-sphere" || k == "blobs") {
      g = fog<openvdb::FloatGrid>(k, r, xf);
    } else if (k == "spread") {
      g = spread(r, xf);
    } else if (k == "tile") {
      g = sphere_and_tile(r, xf);
    } else if ((g = refused(k)) == nullptr) {
      return bv_diag_set(d, BV_EINVAL, "unknown test grid kind '%s'", kind);
    }
    g->setName(name);
    openvdb::GridPtrVec grids{g};
    openvdb::io::File(path).write(grids);
    return 0;
  } catch (const std::exception &e) {
    return bv_diag_set(d, BV_EIO, "%s: cannot write test grid: %s", path, e.what());
  }
}

} // extern "C"
