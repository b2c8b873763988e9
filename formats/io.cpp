#include "formats/io.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <bit>
#include <cctype>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace tvz::formats {

Result<uint64_t> file_size(const std::string& path) {
  std::error_code ec;
  auto st = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::is_regular_file(st))
    return Error{ErrorCode::io, path + ": no such file (or not a regular file)"};
  const auto n = std::filesystem::file_size(path, ec);
  if (ec) return Error{ErrorCode::io, path + ": cannot get size: " + ec.message()};
  return static_cast<uint64_t>(n);
}

Result<std::string> read_file(const std::string& path, uint64_t max_bytes) {
  auto size = file_size(path);
  if (!size) return size.error();
  if (*size > max_bytes)
    return Error{ErrorCode::too_large, path + ": " + std::to_string(*size) + " bytes, more than the " +
                                           std::to_string(max_bytes) + " allowed for this kind of file"};
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{ErrorCode::io, path + ": cannot open"};
  std::string s(static_cast<size_t>(*size), '\0');
  in.read(s.data(), static_cast<std::streamsize>(s.size()));
  if (static_cast<uint64_t>(in.gcount()) != *size) return Error{ErrorCode::io, path + ": read failed"};
  return s;
}

Result<std::vector<uint8_t>> read_range(const std::string& path, uint64_t offset, uint64_t size) {
  auto fsize = file_size(path);
  if (!fsize) return fsize.error();
  if (offset > *fsize || size > *fsize - offset)
    return Error{ErrorCode::truncated, path + ": needs " + std::to_string(size) + " bytes at offset " +
                                           std::to_string(offset) + " but the file has " +
                                           std::to_string(*fsize) + " bytes"};
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{ErrorCode::io, path + ": cannot open"};
  in.seekg(static_cast<std::streamoff>(offset));
  std::vector<uint8_t> out(static_cast<size_t>(size));
  in.read(reinterpret_cast<char*>(out.data()), static_cast<std::streamsize>(size));
  if (static_cast<uint64_t>(in.gcount()) != size)
    return Error{ErrorCode::io, path + ": read failed at offset " + std::to_string(offset)};
  return out;
}

std::string resolve_relative(const std::string& base_file, const std::string& name) {
  std::filesystem::path p(name);
  if (p.is_absolute()) return name;
  return (std::filesystem::path(base_file).parent_path() / p).lexically_normal().string();
}

bool host_is_little_endian() { return std::endian::native == std::endian::little; }

namespace {
template <class T, class Out>
void convert_typed(const uint8_t* src, bool swap, size_t count, Out* dst) {
  for (size_t i = 0; i < count; ++i) {
    uint8_t b[sizeof(T)];
    std::memcpy(b, src + i * sizeof(T), sizeof(T));
    if (swap) std::reverse(b, b + sizeof(T));
    T v;
    std::memcpy(&v, b, sizeof(T));
    dst[i] = static_cast<Out>(v);
  }
}

template <class Out>
void convert_any(const uint8_t* src, DType t, bool swap, size_t count, Out* dst) {
  switch (t) {
    case DType::u8: convert_typed<uint8_t>(src, false, count, dst); break;
    case DType::i8: convert_typed<int8_t>(src, false, count, dst); break;
    case DType::u16: convert_typed<uint16_t>(src, swap, count, dst); break;
    case DType::i16: convert_typed<int16_t>(src, swap, count, dst); break;
    case DType::u32: convert_typed<uint32_t>(src, swap, count, dst); break;
    case DType::i32: convert_typed<int32_t>(src, swap, count, dst); break;
    case DType::u64: convert_typed<uint64_t>(src, swap, count, dst); break;
    case DType::i64: convert_typed<int64_t>(src, swap, count, dst); break;
    case DType::f32: convert_typed<float>(src, swap, count, dst); break;
    case DType::f64: convert_typed<double>(src, swap, count, dst); break;
  }
}
}  // namespace

void convert_to_float(const uint8_t* src, DType t, bool swap, size_t count, float* dst) {
  convert_any(src, t, swap, count, dst);
}

void convert_to_double(const uint8_t* src, DType t, bool swap, size_t count, double* dst) {
  convert_any(src, t, swap, count, dst);
}

Result<std::vector<uint8_t>> inflate_exact(const uint8_t* src, size_t size, size_t expected, bool gzip,
                                           std::string_view where) {
  // Check before allocating: deflate expands at most 1032:1, so a header that promises more
  // than that from `size` compressed bytes is lying and must not make us allocate.
  if (size > UINT32_MAX || expected > UINT32_MAX)
    return Error{ErrorCode::unsupported, std::string(where) + ": compressed block larger than 4 GiB"};
  if (expected > size * 1032 + 64)
    return Error{ErrorCode::corrupt, std::string(where) + ": " + std::to_string(size) + " compressed bytes cannot inflate to the " +
                                         std::to_string(expected) + " bytes declared"};
  std::vector<uint8_t> out(expected);
  z_stream zs{};
  // 15 + 16: gzip wrapper only; 15: zlib wrapper.
  if (inflateInit2(&zs, gzip ? 15 + 16 : 15) != Z_OK)
    return Error{ErrorCode::io, std::string(where) + ": zlib init failed"};
  zs.next_in = const_cast<Bytef*>(src);
  zs.avail_in = static_cast<uInt>(size);
  zs.next_out = out.data();
  zs.avail_out = static_cast<uInt>(expected);
  int rc = inflate(&zs, Z_FINISH);
  const size_t produced = expected - zs.avail_out;
  const std::string zmsg = zs.msg ? zs.msg : "error " + std::to_string(rc);
  inflateEnd(&zs);
  if (rc == Z_STREAM_END && produced == expected) return out;
  if (rc == Z_BUF_ERROR && zs.avail_out == 0)
    return Error{ErrorCode::corrupt, std::string(where) + ": compressed data inflates to more than the " +
                                         std::to_string(expected) + " bytes the header declares"};
  if (rc == Z_STREAM_END)
    return Error{ErrorCode::truncated, std::string(where) + ": compressed data inflates to " +
                                           std::to_string(produced) + " bytes, expected " +
                                           std::to_string(expected)};
  if (rc == Z_BUF_ERROR)
    return Error{ErrorCode::truncated, std::string(where) + ": compressed stream ends early (" +
                                           std::to_string(produced) + " of " + std::to_string(expected) +
                                           " bytes)"};
  return Error{ErrorCode::corrupt, std::string(where) + ": invalid compressed data (zlib: " +
                                       zmsg + ")"};
}

Result<std::vector<uint8_t>> decode_base64(std::string_view text, std::string_view where) {
  auto val = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  std::vector<uint8_t> out;
  out.reserve(text.size() / 4 * 3 + 3);
  uint32_t acc = 0;
  int bits = 0;
  size_t pad = 0;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (std::isspace(static_cast<unsigned char>(c))) continue;
    if (c == '=') {
      ++pad;
      continue;
    }
    const int v = val(c);
    if (v < 0 || pad > 0)
      return Error{ErrorCode::syntax, std::string(where) + ": invalid base64 character at offset " + std::to_string(i)};
    acc = (acc << 6) | static_cast<uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<uint8_t>((acc >> bits) & 0xFF));
    }
  }
  return out;
}

bool mul_overflows(uint64_t a, uint64_t b, uint64_t* out) {
  return __builtin_mul_overflow(a, b, out);
}

std::string to_lower(std::string_view s) {
  std::string r(s);
  for (auto& c : r) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return r;
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

Result<SpillFile> SpillFile::create(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return Error{ErrorCode::io, path + ": cannot create: " + std::strerror(errno)};
  return SpillFile(path, fd);
}

Result<SpillFile> SpillFile::open(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (fd < 0) return Error{ErrorCode::io, path + ": cannot open: " + std::strerror(errno)};
  return SpillFile(path, fd);
}

SpillFile::~SpillFile() {
  if (fd_ < 0) return;
  ::close(fd_);
  if (keep_) return;
  std::error_code ec;
  std::filesystem::remove(path_, ec);
}

Status SpillFile::sync() const {
  if (::fdatasync(fd_) != 0) return Error{ErrorCode::io, path_ + ": fdatasync failed: " + std::strerror(errno)};
  return {};
}

Result<uint64_t> SpillFile::size() const {
  struct stat st{};
  if (::fstat(fd_, &st) != 0) return Error{ErrorCode::io, path_ + ": stat failed: " + std::strerror(errno)};
  return static_cast<uint64_t>(st.st_size);
}

Status SpillFile::write(const void* data, size_t n, uint64_t offset) const {
  return transfer(true, const_cast<void*>(data), n, offset);  // pwrite only reads the buffer
}

Status SpillFile::read(void* data, size_t n, uint64_t offset) const { return transfer(false, data, n, offset); }

Status SpillFile::transfer(bool write, void* data, size_t n, uint64_t offset) const {
  auto* p = static_cast<uint8_t*>(data);
  size_t done = 0;
  while (done < n) {
    const ssize_t r = write ? ::pwrite(fd_, p + done, n - done, static_cast<off_t>(offset + done))
                            : ::pread(fd_, p + done, n - done, static_cast<off_t>(offset + done));
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0)
      return Error{ErrorCode::io, path_ + ": " + (write ? "write" : "read") + " failed at offset " +
                                      std::to_string(offset + done) + (r < 0 ? std::string(": ") + std::strerror(errno) : std::string(": end of file"))};
    done += static_cast<size_t>(r);
  }
  return {};
}

}  // namespace tvz::formats
