#include "formats/writers.hpp"
namespace tvz::formats {
Result<DatasetPtr> open_opendx(const std::string& p) { return Error{ErrorCode::unsupported, p}; }
}
