#pragma once
// Byte-level helpers shared by the readers (internal to formats/). Every function checks sizes
// before it allocates and reports failures as typed errors naming the file.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.hpp"
#include "formats/dataset.hpp"

namespace tvz::formats {

// Size of the file in bytes, or ErrorCode::io.
Result<uint64_t> file_size(const std::string& path);

// Whole file, refusing files larger than max_bytes (ErrorCode::too_large).
Result<std::string> read_file(const std::string& path, uint64_t max_bytes);

// `size` bytes at `offset`; ErrorCode::truncated if the file is shorter.
Result<std::vector<uint8_t>> read_range(const std::string& path, uint64_t offset, uint64_t size);

// Path of `name` relative to the folder of `base_file` (absolute names are returned unchanged).
std::string resolve_relative(const std::string& base_file, const std::string& name);

bool host_is_little_endian();

// Converts `count` elements of type `t` at `src` (byte order swapped when `swap`) to float.
// `src` needs count * dtype_size(t) bytes; no alignment is required.
void convert_to_float(const uint8_t* src, DType t, bool swap, size_t count, float* dst);
// The same to double (coordinates keep their precision).
void convert_to_double(const uint8_t* src, DType t, bool swap, size_t count, double* dst);

// Inflates a zlib (RFC 1950) stream, or a gzip (RFC 1952) stream when `gzip` is set, into
// exactly `expected` bytes. Output larger or smaller than expected is an error (corrupt/
// truncated), so a lying header can never make us allocate more than it declared.
Result<std::vector<uint8_t>> inflate_exact(const uint8_t* src, size_t size, size_t expected,
                                           bool gzip, std::string_view where);

// Decodes RFC 4648 base64, skipping whitespace; ErrorCode::syntax on other characters.
Result<std::vector<uint8_t>> decode_base64(std::string_view text, std::string_view where);

// Checked a*b for non-negative values: false on overflow.
bool mul_overflows(uint64_t a, uint64_t b, uint64_t* out);

// Lower-cased copy; whitespace trimmed from both ends.
// A scratch file for data that does not fit in memory (the TSP spills): created (truncated) at
// `path`, written and read at explicit offsets from any number of threads (pwrite/pread, retried
// on EINTR and short transfers), closed and removed when the object goes away unless keep() was
// called (an interrupted conversion keeps its spills for --resume). Errors: io, with the path,
// the operation and the offset.
class SpillFile {
 public:
  static Result<SpillFile> create(const std::string& path);
  // Opens an existing spill without truncating it (resume); io when it does not exist.
  static Result<SpillFile> open(const std::string& path);
  SpillFile(SpillFile&& o) noexcept : path_(std::move(o.path_)), fd_(o.fd_), keep_(o.keep_) { o.fd_ = -1; }
  SpillFile& operator=(SpillFile&&) = delete;
  SpillFile(const SpillFile&) = delete;
  ~SpillFile();
  Status write(const void* data, size_t n, uint64_t offset) const;
  Status read(void* data, size_t n, uint64_t offset) const;
  // Makes everything written so far durable (fdatasync): what a resume record may then rely on.
  Status sync() const;
  // Current size in bytes (io on failure).
  Result<uint64_t> size() const;
  // Leave the file on disk when the object goes away.
  void keep() { keep_ = true; }
  const std::string& path() const { return path_; }

 private:
  SpillFile(std::string path, int fd) : path_(std::move(path)), fd_(fd) {}
  Status transfer(bool write, void* data, size_t n, uint64_t offset) const;
  std::string path_;
  int fd_ = -1;
  bool keep_ = false;
};

std::string to_lower(std::string_view s);
std::string_view trim(std::string_view s);

}  // namespace tvz::formats
