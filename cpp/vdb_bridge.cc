// See vdb_bridge.h. Exceptions thrown here reach Rust as `cxx::Exception`
// (every bridge function is declared as returning Result).
#include "cumulus/cpp/vdb_bridge.h"

#include <cmath>
#include <mutex>
#include <limits>
#include <sstream>
#include <stdexcept>



#include <openvdb/io/File.h>
#include <openvdb/io/GridDescriptor.h>
#include <fstream>
#include <openvdb/tools/Dense.h>
#include <openvdb/tools/Prune.h>
#include <nanovdb/util/IO.h>
#include <nanovdb/util/OpenToNanoVDB.h>
#include <tbb/parallel_for.h>
#include <algorithm>

#include "cumulus/src/vdb.rs.h"

namespace cumulus {
namespace {

using openvdb::Coord;
using openvdb::CoordBBox;

void init_once() {
  // Without initialize() grid types are unregistered and every read fails.
  static std::once_flag flag;
  std::call_once(flag, [] { openvdb::initialize(); });
}

std::string to_std(rust::Str s) { return std::string(s.data(), s.size()); }

// Reads run in cumulus's reader child (src/vdb/sandbox.rs) under a cap on
// address space, so an allocation that a corrupted size field asks for
// throws std::bad_alloc: say what that means.
template <typename F>
auto guarded_read(F&& read) -> decltype(read()) {
  try {
    return read();
  } catch (const std::bad_alloc&) {
    throw std::runtime_error(
        "reading it needs far more memory than a file of its size can: it is damaged or not a VDB file");
  }
}

CoordBBox box_of(std::array<int32_t, 3> index_min, std::array<uint64_t, 3> dims) {
  for (auto d : dims) {
    if (d == 0 || d > uint64_t(std::numeric_limits<int32_t>::max()))
      throw std::invalid_argument("grid dimensions must be between 1 and 2^31-1");
  }
  Coord lo(index_min[0], index_min[1], index_min[2]);
  Coord hi(lo.x() + int32_t(dims[0]) - 1, lo.y() + int32_t(dims[1]) - 1,
           lo.z() + int32_t(dims[2]) - 1);
  return CoordBBox(lo, hi);
}

openvdb::GridClass class_of(rust::Str name) {
  auto c = openvdb::GridBase::stringToGridClass(to_std(name));
  if (c == openvdb::GRID_UNKNOWN && to_std(name) != "unknown" && !name.empty())
    throw std::invalid_argument("unknown grid class '" + to_std(name) + "'");
  return c;
}

void insert_meta(openvdb::MetaMap& map, rust::Slice<const MetaValue> meta) {
  for (const MetaValue& m : meta) {
    std::string key = to_std(m.key), kind = to_std(m.kind);
    if (kind == "string") {
      map.insertMeta(key, openvdb::StringMetadata(to_std(m.text)));
    } else if (kind == "int") {
      if (m.int_value >= std::numeric_limits<int32_t>::min() &&
          m.int_value <= std::numeric_limits<int32_t>::max())
        map.insertMeta(key, openvdb::Int32Metadata(int32_t(m.int_value)));
      else
        map.insertMeta(key, openvdb::Int64Metadata(m.int_value));
    } else if (kind == "float") {
      map.insertMeta(key, openvdb::DoubleMetadata(m.float_value));
    } else if (kind == "bool") {
      map.insertMeta(key, openvdb::BoolMetadata(m.int_value != 0));
    } else if (kind == "vec3") {
      map.insertMeta(key, openvdb::Vec3DMetadata(openvdb::Vec3d(
                              m.vec3_value[0], m.vec3_value[1], m.vec3_value[2])));
    } else {
      throw std::invalid_argument("metadata '" + key + "': unsupported kind '" + kind + "'");
    }
  }
}

rust::Vec<MetaValue> meta_of(const openvdb::MetaMap& map) {
  rust::Vec<MetaValue> out;
  for (auto it = map.beginMeta(); it != map.endMeta(); ++it) {
    const openvdb::Metadata& v = *it->second;
    MetaValue m;
    m.key = rust::String::lossy(it->first);
    m.text = rust::String::lossy(v.str());
    m.int_value = 0;
    m.float_value = 0;
    m.vec3_value = {0, 0, 0};
    std::string t = v.typeName();
    if (t == "string") {
      m.kind = "string";
    } else if (t == "int32" || t == "int64") {
      m.kind = "int";
      m.int_value = t == "int32" ? static_cast<const openvdb::Int32Metadata&>(v).value()
                                 : static_cast<const openvdb::Int64Metadata&>(v).value();
    } else if (t == "bool") {
      m.kind = "bool";
      m.int_value = static_cast<const openvdb::BoolMetadata&>(v).value() ? 1 : 0;
    } else if (t == "float" || t == "double") {
      m.kind = "float";
      m.float_value = t == "float" ? static_cast<const openvdb::FloatMetadata&>(v).value()
                                   : static_cast<const openvdb::DoubleMetadata&>(v).value();
    } else if (t == "vec3s" || t == "vec3d" || t == "vec3i") {
      m.kind = "vec3";
      openvdb::Vec3d x(0.0);
      if (t == "vec3s") x = static_cast<const openvdb::Vec3SMetadata&>(v).value();
      if (t == "vec3d") x = static_cast<const openvdb::Vec3DMetadata&>(v).value();
      if (t == "vec3i") x = static_cast<const openvdb::Vec3IMetadata&>(v).value();
      m.vec3_value = {x[0], x[1], x[2]};
    } else {
      m.kind = rust::String::lossy(t);  // reported as text
    }
    out.push_back(std::move(m));
  }
  return out;
}

struct Stats {
  double min = std::numeric_limits<double>::infinity();
  double max = -std::numeric_limits<double>::infinity();
  double sum = 0;
  uint64_t count = 0, nonfinite = 0;
  void add(double v, uint64_t n) {
    if (!std::isfinite(v)) { nonfinite += n; return; }
    min = std::min(min, v);
    max = std::max(max, v);
    sum += v * double(n);
    count += n;
  }
};

// Statistics over active values (tiles weighted by their voxel count);
// vectors by magnitude.
template <typename GridT>
Stats stats_of(const GridT& grid) {
  Stats s;
  for (auto it = grid.cbeginValueOn(); it; ++it) {
    double v;
    if constexpr (openvdb::VecTraits<typename GridT::ValueType>::IsVec)
      v = double(it->length());
    else
      v = double(*it);
    s.add(v, it.getVoxelCount());
  }
  return s;
}

// `metadata_only`: the grid was read without its tree (readAllGridMetadata),
// so its bounding box, voxel count and half flag come from the statistics
// OpenVDB writes as metadata (absent in files written with stats disabled).
GridHeader header_of(const openvdb::GridBase& grid, bool with_stats, bool metadata_only = false) {
  GridHeader h;
  h.name = rust::String::lossy(grid.getName());
  h.value_type = rust::String::lossy(grid.valueType());
  h.grid_class = openvdb::GridBase::gridClassToString(grid.getGridClass());
  h.half_float = grid.saveFloatAsHalf();
  CoordBBox box = grid.evalActiveVoxelBoundingBox();
  h.active_voxels = grid.activeVoxelCount();
  if (metadata_only) {
    auto lo = grid.getMetadata<openvdb::Vec3IMetadata>(openvdb::GridBase::META_FILE_BBOX_MIN);
    auto hi = grid.getMetadata<openvdb::Vec3IMetadata>(openvdb::GridBase::META_FILE_BBOX_MAX);
    auto count = grid.getMetadata<openvdb::Int64Metadata>(openvdb::GridBase::META_FILE_VOXEL_COUNT);
    auto half = grid.getMetadata<openvdb::BoolMetadata>(openvdb::GridBase::META_SAVE_HALF_FLOAT);
    box = lo && hi ? CoordBBox(Coord(lo->value()), Coord(hi->value())) : CoordBBox();
    h.active_voxels = count ? uint64_t(count->value()) : 0;
    h.half_float = half && half->value();
  }
  h.empty = box.empty();
  h.bbox_min = {box.min().x(), box.min().y(), box.min().z()};
  h.bbox_max = {box.max().x(), box.max().y(), box.max().z()};
  const openvdb::math::Transform& xf = grid.transform();
  openvdb::Vec3d vs = xf.voxelSize();
  h.voxel_size = {vs[0], vs[1], vs[2]};
  h.linear = xf.isLinear();
  openvdb::Mat4d m = xf.baseMap()->getAffineMap()->getMat4();
  // OpenVDB stores row vectors (p' = p * M); hand Rust the column form.
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) h.index_to_world[r * 4 + c] = m[c][r];
  h.metadata = meta_of(grid);
  h.background = 0;
  h.has_stats = false;
  h.min = h.max = h.mean = 0;
  h.nonfinite = 0;
  Stats s;
  if (auto g = dynamic_cast<const openvdb::FloatGrid*>(&grid)) {
    h.background = g->background();
    if (with_stats) { s = stats_of(*g); h.has_stats = true; }
  } else if (auto g = dynamic_cast<const openvdb::DoubleGrid*>(&grid)) {
    h.background = g->background();
    if (with_stats) { s = stats_of(*g); h.has_stats = true; }
  } else if (auto g = dynamic_cast<const openvdb::Int32Grid*>(&grid)) {
    h.background = g->background();
    if (with_stats) { s = stats_of(*g); h.has_stats = true; }
  } else if (auto g = dynamic_cast<const openvdb::Vec3SGrid*>(&grid)) {
    if (with_stats) { s = stats_of(*g); h.has_stats = true; }
  } else if (auto g = dynamic_cast<const openvdb::Vec3DGrid*>(&grid)) {
    if (with_stats) { s = stats_of(*g); h.has_stats = true; }
  }
  if (h.has_stats) {
    h.nonfinite = s.nonfinite;
    if (s.count > 0) { h.min = s.min; h.max = s.max; h.mean = s.sum / double(s.count); }
  }
  return h;
}

openvdb::math::Transform::Ptr transform_of(double voxel_size, std::array<double, 3> origin) {
  if (!(voxel_size > 0) || !std::isfinite(voxel_size))
    throw std::invalid_argument("voxel size must be a positive finite number");
  auto xf = openvdb::math::Transform::createLinearTransform(voxel_size);
  xf->postTranslate(openvdb::Vec3d(origin[0], origin[1], origin[2]));
  return xf;
}

// Reads a .vdb the way io::File does (header, descriptors, grids at their
// offsets), and checks that every read consumed exactly the bytes the
// descriptors give it: OpenVDB 10 reads past the end of a stream without a
// word, so a damaged file could read as a different cloud. The frame itself
// (every length inside the file, each grid ending where the next begins, the
// last where the file ends) was checked before this worker started
// (src/vdb/layout.rs); docs/robustness.md, "Exact reads".
class ExactFile : public openvdb::io::Archive {
 public:
  explicit ExactFile(const std::string& path) {
    init_once();
    is_.open(path, std::ios_base::in | std::ios_base::binary);
    if (!is_) throw std::runtime_error("cannot open the file");
    is_.seekg(0, std::ios_base::end);
    size_ = is_.tellg();
    is_.seekg(0);
    readHeader(is_);
    expect_ok("the header");
    stream_meta_ = std::make_shared<openvdb::io::StreamMetadata>();
    stream_meta_->setSeekable(true);
    openvdb::io::setStreamMetadataPtr(is_, stream_meta_, /*transfer=*/false);
    setFormatVersion(is_);
    setLibraryVersion(is_);
    setDataCompression(is_);
    file_meta_.readMeta(is_);
    expect_ok("the file's metadata");
    const int32_t count = readGridCount(is_);
    expect_ok("the grid count");
    for (int32_t i = 0; i < count; ++i) {
      openvdb::io::GridDescriptor gd;
      gd.read(is_);
      expect_ok("grid " + std::to_string(i + 1) + "'s descriptor");
      descriptors_.push_back(gd);
      if (inputHasGridOffsets()) {
        gd.seekToEnd(is_);
      } else {
        // A streamed file: the grids follow their descriptors, without offsets.
        streamed_.push_back(create(gd));
        within(i, [&] { Archive::readGrid(streamed_.back(), gd, is_); });
        expect_ok(label(i));
      }
    }
    if (!inputHasGridOffsets() && std::streamoff(is_.tellg()) != size_)
      throw std::runtime_error("damaged file: its last grid ends at byte " +
                               std::to_string(std::streamoff(is_.tellg())) + " but the file has " +
                               std::to_string(size_) + " bytes");
  }

  size_t count() const { return descriptors_.size(); }
  const openvdb::MetaMap& metadata() const { return file_meta_; }

  // Grid i with its tree, or with only its metadata and transform.
  openvdb::GridBase::Ptr read(size_t i, bool tree) {
    const openvdb::io::GridDescriptor& gd = descriptors_.at(i);
    if (!inputHasGridOffsets()) return with_parent(i, streamed_.at(i));
    openvdb::GridBase::Ptr grid = create(gd);
    gd.seekToGrid(is_);
    if (!tree && fileVersion() >= openvdb::OPENVDB_FILE_VERSION_GRID_INSTANCING) {
      // As io::File::readGridPartial: compression, metadata, transform.
      within(i, [&] {
        readGridCompression(is_);
        grid->readMeta(is_);
        grid->readTransform(is_);
      });
      grid->removeMeta(openvdb::GridBase::META_FILE_DELAYED_LOAD);
      const std::streamoff at = is_.tellg();
      if (is_.fail() || at > gd.getBlockPos())
        throw std::runtime_error(label(i) + ": damaged file: its metadata and transform run past byte " +
                                 std::to_string(gd.getBlockPos()) + ", where its descriptor puts its leaf buffers");
      return grid;
    }
    within(i, [&] { Archive::readGrid(grid, gd, is_); });
    const std::streamoff at = is_.tellg();
    if (is_.fail())
      throw std::runtime_error(label(i) + ": damaged file: reading it ran past the end of its data (byte " +
                               std::to_string(gd.getEndPos()) + ")");
    if (at != gd.getEndPos())
      throw std::runtime_error(label(i) + ": damaged file: reading it ended at byte " + std::to_string(at) +
                               " but its descriptor says it ends at byte " + std::to_string(gd.getEndPos()));
    return tree ? with_parent(i, grid) : grid;
  }

  // The first grid named `name` in file order (`name[N]` picks the Nth of one name).
  size_t find(const std::string& name) const {
    for (size_t i = 0; i < descriptors_.size(); ++i)
      if (descriptors_[i].gridName() == name || descriptors_[i].uniqueName() == name) return i;
    std::string names;
    for (const auto& gd : descriptors_)
      names += (names.empty() ? "" : ", ") + openvdb::io::GridDescriptor::nameAsString(gd.uniqueName());
    throw openvdb::KeyError("no grid named '" + name + "' (grids in file: " + (names.empty() ? "none" : names) + ")");
  }

 private:
  std::string label(size_t i) const {
    return "grid '" + openvdb::io::GridDescriptor::nameAsString(descriptors_[i].uniqueName()) + "' (" +
           std::to_string(i + 1) + " of " + std::to_string(descriptors_.size()) + ")";
  }

  void expect_ok(const std::string& what) const {
    if (is_.fail()) throw std::runtime_error("truncated or damaged file: " + what + " runs past the end of the file");
  }

  // Names the grid in any error OpenVDB raises while reading it.
  template <typename F>
  void within(size_t i, F&& f) {
    try {
      f();
    } catch (const std::bad_alloc&) {
      throw;
    } catch (const std::exception& e) {
      throw std::runtime_error(label(i) + ": " + e.what());
    }
  }

  openvdb::GridBase::Ptr create(const openvdb::io::GridDescriptor& gd) const {
    openvdb::GridBase::Ptr grid = openvdb::GridBase::createGrid(gd.gridType());
    grid->setSaveFloatAsHalf(gd.saveFloatAsHalf());
    return grid;
  }

  // An instance shares its parent's tree (io::Archive::connectInstance).
  openvdb::GridBase::Ptr with_parent(size_t i, openvdb::GridBase::Ptr grid) {
    const openvdb::io::GridDescriptor& gd = descriptors_[i];
    if (!gd.isInstance()) return grid;
    for (size_t p = 0; p < descriptors_.size(); ++p) {
      if (p != i && descriptors_[p].uniqueName() == gd.instanceParentName() && !descriptors_[p].isInstance()) {
        grid->setTree(read(p, true)->baseTreePtr());
        return grid;
      }
    }
    throw std::runtime_error(label(i) + ": damaged file: its instance parent '" +
                             openvdb::io::GridDescriptor::nameAsString(gd.instanceParentName()) + "' is not in the file");
  }

  std::ifstream is_;
  std::streamoff size_ = 0;
  openvdb::io::StreamMetadata::Ptr stream_meta_;
  openvdb::MetaMap file_meta_;
  std::vector<openvdb::io::GridDescriptor> descriptors_;
  std::vector<openvdb::GridBase::Ptr> streamed_;
};

inline bool nan_value(float v) { return std::isnan(v); }
inline bool nan_value(const openvdb::Vec3f& v) { return std::isnan(v[0]) || std::isnan(v[1]) || std::isnan(v[2]); }
inline bool finite_value(float v) { return std::isfinite(v); }
inline bool finite_value(const openvdb::Vec3f& v) {
  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
}

// OpenVDB's tools::copyFromDense / copyToDense walk each leaf block with z
// innermost and the blocks themselves z-fastest: right for numpy's C order
// (LayoutZYX), but on cumulus's x-fastest arrays (LayoutXYZ) every step jumps
// nx*ny values and each cache line is fetched once per x. These do the same
// work (same tolerance test, constant blocks to tiles, pruneTiles; every
// voxel of the box from the tree) with x innermost and blocks x-fastest.
template <typename LeafT>
std::vector<CoordBBox> leaf_blocks_x_fastest(const CoordBBox& box) {
  std::vector<CoordBBox> blocks;
  for (CoordBBox sub = box; sub.min()[2] <= box.max()[2]; sub.min()[2] = sub.max()[2] + 1)
    for (sub.min()[1] = box.min()[1]; sub.min()[1] <= box.max()[1]; sub.min()[1] = sub.max()[1] + 1)
      for (sub.min()[0] = box.min()[0]; sub.min()[0] <= box.max()[0]; sub.min()[0] = sub.max()[0] + 1) {
        sub.max() = Coord::minComponent(
            box.max(), (sub.min() & (~(LeafT::DIM - 1u))).offsetBy(LeafT::DIM - 1u));
        blocks.push_back(sub);
      }
  return blocks;
}

template <typename TreeT>
uint64_t from_dense_xyz(const typename TreeT::ValueType* d, const CoordBBox& box, TreeT& tree,
                    typename TreeT::ValueType tol) {
  using LeafT = typename TreeT::LeafNodeType;
  using ValueT = typename TreeT::ValueType;
  const ValueT bg = tree.background();
  const size_t nx = box.dim().x(), ny = box.dim().y();
  const std::vector<CoordBBox> blocks = leaf_blocks_x_fastest<LeafT>(box);
  struct Out { LeafT* leaf = nullptr; ValueT tile{}; bool tile_on = false; uint64_t nonfinite = ~uint64_t(0); };
  std::vector<Out> out(blocks.size());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, blocks.size()), [&](const tbb::blocked_range<size_t>& r) {
    LeafT* leaf = new LeafT();
    for (size_t b = r.begin(); b != r.end(); ++b) {
      const CoordBBox bb = blocks[b];
      leaf->fill(bg, false);
      ValueT* buf = leaf->buffer().data();
      typename LeafT::NodeMaskType mask;
      const openvdb::Int32 x0 = bb.min().x(), x1 = bb.max().x();
      for (openvdb::Int32 z = bb.min().z(); z <= bb.max().z(); ++z)
        for (openvdb::Int32 y = bb.min().y(); y <= bb.max().y(); ++y) {
          const ValueT* row = d + size_t(x0 - box.min().x()) +
                              nx * (size_t(y - box.min().y()) + ny * size_t(z - box.min().z()));
          const openvdb::Index o = ((y & (LeafT::DIM - 1u)) << LeafT::LOG2DIM) | (z & (LeafT::DIM - 1u));
          for (openvdb::Int32 x = x0; x <= x1; ++x) {
            const ValueT v = row[x - x0];
            const openvdb::Index n = ((x & (LeafT::DIM - 1u)) << 2 * LeafT::LOG2DIM) | o;
            if (!finite_value(v)) out[b].nonfinite = std::min<uint64_t>(out[b].nonfinite, uint64_t(&row[x - x0] - d));
            if (!nan_value(v) && openvdb::math::isApproxEqual(bg, v, tol)) {  // NaN stays active
              buf[n] = bg;
            } else {
              buf[n] = v;
              mask.setOn(n);
            }
          }
        }
      leaf->setValueMask(mask);
      if (leaf->isConstant(out[b].tile, out[b].tile_on, tol)) continue;
      leaf->setOrigin(bb.min() & (~(LeafT::DIM - 1u)));
      out[b].leaf = leaf;
      leaf = new LeafT();
    }
    delete leaf;
  });
  openvdb::tree::ValueAccessor<TreeT> acc(tree);
  uint64_t first = ~uint64_t(0);
  for (size_t b = 0; b < blocks.size(); ++b) {
    first = std::min(first, out[b].nonfinite);
    if (out[b].leaf) acc.addLeaf(out[b].leaf);
    else if (out[b].tile_on) acc.addTile(1, blocks[b].min(), out[b].tile, true);
  }
  openvdb::tools::pruneTiles(tree, tol);
  return first;
}

template <typename DenseValueT, typename TreeT>
void to_dense_xyz(const TreeT& tree, const CoordBBox& box, DenseValueT* d) {
  using LeafT = typename TreeT::LeafNodeType;
  const size_t nx = box.dim().x(), ny = box.dim().y();
  const std::vector<CoordBBox> blocks = leaf_blocks_x_fastest<LeafT>(box);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, blocks.size()), [&](const tbb::blocked_range<size_t>& r) {
    openvdb::tree::ValueAccessor<const TreeT> acc(tree);
    for (size_t b = r.begin(); b != r.end(); ++b) {
      const CoordBBox bb = blocks[b];
      const openvdb::Int32 x0 = bb.min().x(), x1 = bb.max().x();
      const LeafT* leaf = acc.probeConstLeaf(bb.min());
      const auto* buf = leaf ? leaf->buffer().data() : nullptr;
      const DenseValueT tile = leaf ? DenseValueT() : DenseValueT(acc.getValue(bb.min()));
      for (openvdb::Int32 z = bb.min().z(); z <= bb.max().z(); ++z)
        for (openvdb::Int32 y = bb.min().y(); y <= bb.max().y(); ++y) {
          DenseValueT* row = d + size_t(x0 - box.min().x()) +
                             nx * (size_t(y - box.min().y()) + ny * size_t(z - box.min().z()));
          if (!buf) { std::fill(row, row + (x1 - x0 + 1), tile); continue; }
          const openvdb::Index o = ((y & (LeafT::DIM - 1u)) << LeafT::LOG2DIM) | (z & (LeafT::DIM - 1u));
          for (openvdb::Int32 x = x0; x <= x1; ++x)
            *row++ = DenseValueT(buf[((x & (LeafT::DIM - 1u)) << 2 * LeafT::LOG2DIM) | o]);
        }
    }
  });
}

template <typename DenseValueT, typename GridT>
void copy_to(const GridT& grid, const CoordBBox& box, DenseValueT* out) {
  to_dense_xyz(grid.tree(), box, out);
}

}  // namespace

std::unique_ptr<VdbWriter> new_writer() {
  init_once();
  return std::make_unique<VdbWriter>();
}

uint64_t add_scalar_grid(VdbWriter& writer, rust::Str name, rust::Str grid_class,
                     std::array<int32_t, 3> index_min, std::array<uint64_t, 3> dims,
                     rust::Slice<const float> data, double voxel_size,
                     std::array<double, 3> origin, bool half, float background,
                     float tolerance, rust::Slice<const MetaValue> meta) {
  CoordBBox box = box_of(index_min, dims);
  if (uint64_t(box.volume()) != data.size())
    throw std::invalid_argument("grid '" + to_std(name) + "': data length does not match dimensions");
  auto grid = openvdb::FloatGrid::create(background);
  const uint64_t first_nonfinite = from_dense_xyz(data.data(), box, grid->tree(), tolerance);
  grid->setName(to_std(name));
  grid->setGridClass(class_of(grid_class));
  grid->setTransform(transform_of(voxel_size, origin));
  grid->setSaveFloatAsHalf(half);
  insert_meta(*grid, meta);
  writer.grids.push_back(grid);
  return first_nonfinite;
}

uint64_t add_vector_grid(VdbWriter& writer, rust::Str name, rust::Str grid_class,
                     std::array<int32_t, 3> index_min, std::array<uint64_t, 3> dims,
                     rust::Slice<const float> data, double voxel_size,
                     std::array<double, 3> origin, bool half, float tolerance,
                     rust::Slice<const MetaValue> meta) {
  CoordBBox box = box_of(index_min, dims);
  if (uint64_t(box.volume()) * 3 != data.size())
    throw std::invalid_argument("grid '" + to_std(name) + "': data length does not match dimensions");
  static_assert(sizeof(openvdb::Vec3f) == 3 * sizeof(float), "Vec3f must be three packed floats");
  auto grid = openvdb::Vec3SGrid::create(openvdb::Vec3f(0));
  auto* cells = reinterpret_cast<const openvdb::Vec3f*>(data.data());
  const uint64_t first_nonfinite = from_dense_xyz(cells, box, grid->tree(), openvdb::Vec3f(tolerance));
  grid->setName(to_std(name));
  grid->setGridClass(class_of(grid_class));
  grid->setTransform(transform_of(voxel_size, origin));
  grid->setSaveFloatAsHalf(half);
  insert_meta(*grid, meta);
  writer.grids.push_back(grid);
  return first_nonfinite;
}

void write_file(const VdbWriter& writer, rust::Str path, uint32_t compression,
                rust::Slice<const MetaValue> meta) {
  init_once();
  openvdb::MetaMap file_meta;
  insert_meta(file_meta, meta);
  openvdb::io::File file(to_std(path));
  file.setCompression(compression);
  file.write(writer.grids, file_meta);
  file.close();
}

// Grids as NanoVDB (one handle per grid, in order); encodings[i] is 0 for
// 32-bit floats, 1 for NanoVDB's 16-bit quantisation (Fp16) and 2 for its
// 8-bit one (Fp8), each block scaled between its own min and max. Vector
// grids stay 32-bit (NanoVDB quantises only floats).
void write_nanovdb_file(const VdbWriter& writer, rust::Str path, rust::Slice<const uint8_t> encodings) {
  init_once();
  if (encodings.size() != writer.grids.size())
    throw std::invalid_argument("one encoding per grid expected");
  std::vector<nanovdb::GridHandle<nanovdb::HostBuffer>> handles;
  for (size_t i = 0; i < writer.grids.size(); ++i) {
    const auto& base = writer.grids[i];
    if (auto g = openvdb::GridBase::grid<openvdb::FloatGrid>(base)) {
      switch (encodings[i]) {
        case 0: handles.push_back(nanovdb::openToNanoVDB(*g)); break;
        case 1:
          handles.push_back(nanovdb::openToNanoVDB<nanovdb::HostBuffer, openvdb::FloatTree, nanovdb::Fp16>(*g));
          break;
        case 2:
          handles.push_back(nanovdb::openToNanoVDB<nanovdb::HostBuffer, openvdb::FloatTree, nanovdb::Fp8>(*g));
          break;
        default: throw std::invalid_argument("grid '" + base->getName() + "': unknown encoding");
      }
    } else if (auto g = openvdb::GridBase::grid<openvdb::Vec3SGrid>(base)) {
      if (encodings[i] != 0)
        throw std::invalid_argument("grid '" + base->getName() + "': NanoVDB quantises only float grids");
      handles.push_back(nanovdb::openToNanoVDB(*g));
    } else {
      throw std::invalid_argument("grid '" + base->getName() + "': no NanoVDB form for " + base->valueType());
    }
  }
  std::ofstream os(to_std(path), std::ios::out | std::ios::binary | std::ios::trunc);
  if (!os.is_open()) throw std::runtime_error("cannot open the file for writing");
  nanovdb::io::writeGrids<nanovdb::HostBuffer, std::vector>(os, handles, nanovdb::io::Codec::NONE);
  os.close();
  // writeGrids does not check the stream: a full disk would pass silently.
  if (os.fail()) throw std::runtime_error("writing failed (disk full?)");
}

void initialize() { init_once(); }

FileHeader read_file_header(rust::Str path, bool with_stats) {
  return guarded_read([&] {
    ExactFile file(to_std(path));
    FileHeader h;
    h.library_version = std::to_string(file.libraryVersion().first) + "." +
                        std::to_string(file.libraryVersion().second);
    h.file_version = file.fileVersion();
    h.metadata = meta_of(file.metadata());
    // Without statistics only metadata and transforms are read, not trees.
    for (size_t i = 0; i < file.count(); ++i)
      h.grids.push_back(header_of(*file.read(i, with_stats), with_stats, !with_stats));
    return h;
  });
}

std::unique_ptr<LoadedGrid> load_grid(rust::Str path, rust::Str name) {
  return guarded_read([&] {
    ExactFile file(to_std(path));
    auto out = std::make_unique<LoadedGrid>();
    out->grid = file.read(file.find(to_std(name)), true);
    return out;
  });
}

GridHeader loaded_header(const LoadedGrid& grid) { return header_of(*grid.grid, false); }

void copy_scalar(const LoadedGrid& grid, std::array<int32_t, 3> index_min,
                 std::array<uint64_t, 3> dims, rust::Slice<float> out) {
  CoordBBox box = box_of(index_min, dims);
  if (uint64_t(box.volume()) != out.size()) throw std::invalid_argument("output buffer size mismatch");
  if (auto g = openvdb::GridBase::grid<openvdb::FloatGrid>(grid.grid)) {
    copy_to(*g, box, out.data());
  } else if (auto g = openvdb::GridBase::grid<openvdb::DoubleGrid>(grid.grid)) {
    copy_to(*g, box, out.data());
  } else {
    throw openvdb::TypeError("grid '" + grid.grid->getName() + "' holds " +
                             grid.grid->valueType() + " values, not scalars (float or double)");
  }
}

void copy_vector(const LoadedGrid& grid, std::array<int32_t, 3> index_min,
                 std::array<uint64_t, 3> dims, rust::Slice<float> out) {
  CoordBBox box = box_of(index_min, dims);
  if (uint64_t(box.volume()) * 3 != out.size()) throw std::invalid_argument("output buffer size mismatch");
  auto* cells = reinterpret_cast<openvdb::Vec3f*>(out.data());
  if (auto g = openvdb::GridBase::grid<openvdb::Vec3SGrid>(grid.grid)) {
    copy_to(*g, box, cells);
  } else if (auto g = openvdb::GridBase::grid<openvdb::Vec3DGrid>(grid.grid)) {
    copy_to(*g, box, cells);
  } else {
    throw openvdb::TypeError("grid '" + grid.grid->getName() + "' holds " +
                             grid.grid->valueType() + " values, not 3-vectors (vec3s or vec3d)");
  }
}

}  // namespace cumulus
