#include "formats/writers.hpp"
namespace tvz::formats {
Result<DatasetPtr> open_vtk_legacy(const std::string& p) { return Error{ErrorCode::unsupported, p}; }
}
