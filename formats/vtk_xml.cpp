#include "formats/writers.hpp"
namespace tvz::formats {
Result<DatasetPtr> open_vtk_xml(const std::string& p) { return Error{ErrorCode::unsupported, p}; }
Result<DatasetPtr> open_pvd(const std::string& p) { return Error{ErrorCode::unsupported, p}; }
}
