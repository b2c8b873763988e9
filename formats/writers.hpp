#pragma once
// Writers of outside formats, so users can open tvz's volumes (features, decoded fields) in
// ParaView, teem or their own scripts. Volumes are float32, x fastest.
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::formats {

struct NamedField {
  std::string name;
  const FieldData* data = nullptr;  // voxel_count * components floats
};

// NRRD with attached header (gzip encoding when `gzip`), one field: scalar (dimension 3) or a
// 3-vector (dimension 4, component axis first, kinds "vector"), with space origin and spacing.
// NRRD cannot hold per-axis coordinate arrays, so a rectilinear grid is ErrorCode::unsupported
// (resample first, or write .vtr).
Status write_nrrd(const std::string& path, const Grid& grid, const NamedField& field, bool gzip = true);  // formats/nrrd.cpp

// VTK XML: .vti (ImageData) for uniform grids, .vtr (RectilinearGrid) for rectilinear ones; the
// extension of `path` must match the grid kind (ErrorCode::bad_argument otherwise). Binary
// appended raw data, zlib-compressed, header_type UInt64. All fields as PointData.
Status write_vtk_xml(const std::string& path, const Grid& grid, const std::vector<NamedField>& fields);  // formats/vtk_xml.cpp

// ParaView collection (.pvd) listing one .vti/.vtr file per time step, so a series written as
// numbered files opens in ParaView with its time values. `files` are written as given (relative
// to the .pvd's folder, as ParaView resolves them); one per time, times finite and strictly
// increasing (ErrorCode::bad_argument, not_finite, non_monotone otherwise). Not checked: that the
// files exist. Written beside the target and renamed into place.
Status write_pvd(const std::string& path, const std::vector<std::string>& files, const std::vector<double>& times);  // formats/vtk_xml.cpp

}  // namespace tvz::formats
