// Record log (FORMAT.md "Record log"): header = magic, version, key size, key, checksum; then
// records = type, reserved, size, bytes, checksum. Little endian, XXH64 (seed 0).
#include "formats/record_log.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <xxhash.h>

#include <cerrno>
#include <cstring>
#include <filesystem>

#include "formats/io.hpp"

namespace tvz::formats {

namespace {

constexpr char kMagic[8] = {'T', 'V', 'Z', 'R', 'L', 'O', 'G', '\n'};
constexpr uint32_t kVersion = 1;
constexpr size_t kHeaderFixed = 16;   // magic, version, key size
constexpr size_t kRecordHead = 16;    // type, reserved, size
constexpr uint64_t kMaxKey = 1 << 20;

void put32(std::vector<uint8_t>& v, uint32_t x) {
  for (int i = 0; i < 4; ++i) v.push_back(static_cast<uint8_t>(x >> (8 * i)));
}
void put64(std::vector<uint8_t>& v, uint64_t x) {
  for (int i = 0; i < 8; ++i) v.push_back(static_cast<uint8_t>(x >> (8 * i)));
}
uint32_t get32(const uint8_t* p) {
  uint32_t x = 0;
  for (int i = 0; i < 4; ++i) x |= uint32_t{p[i]} << (8 * i);
  return x;
}
uint64_t get64(const uint8_t* p) {
  uint64_t x = 0;
  for (int i = 0; i < 8; ++i) x |= uint64_t{p[i]} << (8 * i);
  return x;
}

Status write_at(int fd, const std::vector<uint8_t>& v, uint64_t offset, const std::string& path) {
  size_t done = 0;
  while (done < v.size()) {
    const ssize_t w = ::pwrite(fd, v.data() + done, v.size() - done, static_cast<off_t>(offset + done));
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return Error{ErrorCode::io, path + ": write failed at offset " + std::to_string(offset + done) + ": " + std::strerror(errno)};
    done += static_cast<size_t>(w);
  }
  return {};
}

Status sync_fd(int fd, const std::string& path) {
  if (::fsync(fd) != 0) return Error{ErrorCode::io, path + ": fsync failed: " + std::strerror(errno)};
  return {};
}

// A new file's name is durable once its folder is synced.
void sync_folder(const std::string& path) {
  const auto dir = std::filesystem::absolute(path).parent_path();
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd < 0) return;
  ::fsync(dfd);
  ::close(dfd);
}

}  // namespace

RecordLog::RecordLog(RecordLog&& o) noexcept
    : path_(std::move(o.path_)), key_(std::move(o.key_)), records_(std::move(o.records_)), fd_(o.fd_), end_(o.end_) {
  o.fd_ = -1;
}

RecordLog& RecordLog::operator=(RecordLog&& o) noexcept {
  if (this != &o) {
    if (fd_ >= 0) ::close(fd_);
    path_ = std::move(o.path_);
    key_ = std::move(o.key_);
    records_ = std::move(o.records_);
    fd_ = o.fd_;
    end_ = o.end_;
    o.fd_ = -1;
  }
  return *this;
}

RecordLog::~RecordLog() {
  if (fd_ >= 0) ::close(fd_);
}

Result<RecordLog> RecordLog::create(const std::string& path, const std::string& key) {
  if (key.size() > kMaxKey) return Error{ErrorCode::too_large, path + ": record log key of " + std::to_string(key.size()) + " bytes"};
  RecordLog log;
  log.path_ = path;
  log.key_ = key;
  log.fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (log.fd_ < 0) return Error{ErrorCode::io, path + ": cannot create: " + std::strerror(errno)};
  std::vector<uint8_t> h(kMagic, kMagic + 8);
  put32(h, kVersion);
  put32(h, static_cast<uint32_t>(key.size()));
  h.insert(h.end(), key.begin(), key.end());
  put64(h, XXH64(h.data(), h.size(), 0));
  TVZ_TRY(write_at(log.fd_, h, 0, path));
  TVZ_TRY(sync_fd(log.fd_, path));
  sync_folder(path);
  log.end_ = h.size();
  return log;
}

Result<RecordLog> RecordLog::open(const std::string& path, uint64_t max_bytes) {
  auto text = read_file(path, max_bytes);
  if (!text) return text.error();
  const auto* p = reinterpret_cast<const uint8_t*>(text->data());
  const uint64_t n = text->size();
  if (n < kHeaderFixed || std::memcmp(p, kMagic, 8) != 0) return Error{ErrorCode::bad_magic, path + ": not a tvz record log"};
  if (get32(p + 8) != kVersion)
    return Error{ErrorCode::bad_version, path + ": record log version " + std::to_string(get32(p + 8)) + ", this build reads " + std::to_string(kVersion)};
  const uint64_t key_size = get32(p + 12);
  if (key_size > kMaxKey || kHeaderFixed + key_size + 8 > n || get64(p + kHeaderFixed + key_size) != XXH64(p, kHeaderFixed + key_size, 0))
    return Error{ErrorCode::corrupt, path + ": record log header fails its checksum"};
  RecordLog log;
  log.path_ = path;
  log.key_.assign(text->data() + kHeaderFixed, key_size);
  uint64_t pos = kHeaderFixed + key_size + 8;
  while (pos + kRecordHead + 8 <= n) {
    const uint64_t size = get64(p + pos + 8);
    if (size > n - pos - kRecordHead - 8 || get32(p + pos + 4) != 0) break;
    const uint64_t body = kRecordHead + size;
    if (get64(p + pos + body) != XXH64(p + pos, body, 0)) break;
    Record r;
    r.type = get32(p + pos);
    r.bytes.assign(p + pos + kRecordHead, p + pos + body);
    log.records_.push_back(std::move(r));
    pos += body + 8;
  }
  log.fd_ = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (log.fd_ < 0) return Error{ErrorCode::io, path + ": cannot open for appending: " + std::strerror(errno)};
  if (pos < n && ::ftruncate(log.fd_, static_cast<off_t>(pos)) != 0)
    return Error{ErrorCode::io, path + ": cannot cut off the torn record at offset " + std::to_string(pos) + ": " + std::strerror(errno)};
  log.end_ = pos;
  return log;
}

Status RecordLog::append(uint32_t type, const std::vector<uint8_t>& bytes) {
  std::vector<uint8_t> r;
  r.reserve(kRecordHead + bytes.size() + 8);
  put32(r, type);
  put32(r, 0);
  put64(r, bytes.size());
  r.insert(r.end(), bytes.begin(), bytes.end());
  put64(r, XXH64(r.data(), r.size(), 0));
  TVZ_TRY(write_at(fd_, r, end_, path_));
  TVZ_TRY(sync_fd(fd_, path_));
  end_ += r.size();
  return {};
}

}  // namespace tvz::formats
