// The thin C++ side of cumulus's OpenVDB bridge (see src/vdb.rs).
//
// Everything here is a direct use of OpenVDB: dense <-> sparse copies,
// transforms, metadata and file I/O. Policy (temporary files, error context,
// memory checks, NaN checks) lives on the Rust side.
#pragma once

#include <memory>
#include <vector>

#include <openvdb/openvdb.h>

#include "rust/cxx.h"

namespace cumulus {

struct MetaValue;
struct GridHeader;
struct FileHeader;

// Grids collected for one output file.
struct VdbWriter {
  openvdb::GridPtrVec grids;
};

// One grid read from a file, tree and all.
struct LoadedGrid {
  openvdb::GridBase::Ptr grid;
};

std::unique_ptr<VdbWriter> new_writer();

uint64_t add_scalar_grid(VdbWriter& writer, rust::Str name, rust::Str grid_class,
                     std::array<int32_t, 3> index_min, std::array<uint64_t, 3> dims,
                     rust::Slice<const float> data, double voxel_size,
                     std::array<double, 3> origin, bool half, float background,
                     float tolerance, rust::Slice<const MetaValue> meta);

uint64_t add_vector_grid(VdbWriter& writer, rust::Str name, rust::Str grid_class,
                     std::array<int32_t, 3> index_min, std::array<uint64_t, 3> dims,
                     rust::Slice<const float> data, double voxel_size,
                     std::array<double, 3> origin, bool half, float tolerance,
                     rust::Slice<const MetaValue> meta);

void write_file(const VdbWriter& writer, rust::Str path, uint32_t compression,
                rust::Slice<const MetaValue> meta);

void write_nanovdb_file(const VdbWriter& writer, rust::Str path, rust::Slice<const uint8_t> encodings);

void initialize();

FileHeader read_file_header(rust::Str path, bool with_stats);

std::unique_ptr<LoadedGrid> load_grid(rust::Str path, rust::Str name);

GridHeader loaded_header(const LoadedGrid& grid);

void copy_scalar(const LoadedGrid& grid, std::array<int32_t, 3> index_min,
                 std::array<uint64_t, 3> dims, rust::Slice<float> out);

void copy_vector(const LoadedGrid& grid, std::array<int32_t, 3> index_min,
                 std::array<uint64_t, 3> dims, rust::Slice<float> out);

}  // namespace cumulus
