#include "formats/writers.hpp"
namespace tvz::formats {
Result<DatasetPtr> open_nrrd(const std::string& p) { return Error{ErrorCode::unsupported, p}; }
}
