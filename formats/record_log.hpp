#pragma once
// A durable, checksummed, append-only log of typed records behind a key (FORMAT.md "Record
// log"): the sidecar state of an interrupted `tvz convert` ("<out>.tsp.state"). Every append is
// written and fsynced before it returns, so after a kill the log holds every record whose append
// returned, and at most one torn record at the end, which open() cuts off.
#include <cstdint>
#include <string>
#include <vector>

#include "core/status.hpp"

namespace tvz::formats {

class RecordLog {
 public:
  struct Record {
    uint32_t type = 0;
    std::vector<uint8_t> bytes;
  };
  // Creates (truncates) the log at `path` holding `key` (any bytes: what the records belong to),
  // fsyncs it and its folder. Errors: io.
  static Result<RecordLog> create(const std::string& path, const std::string& key);
  // Opens an existing log for appending and reads its key and records. A record whose checksum
  // or size does not hold ends the log: it and anything after it (an append cut short by a kill)
  // are truncated away. Errors: io (missing, unreadable), bad_magic / bad_version / corrupt (a
  // header that is not a record log of this version or fails its checksum), too_large (over
  // `max_bytes`).
  static Result<RecordLog> open(const std::string& path, uint64_t max_bytes = uint64_t{1} << 36);
  RecordLog(RecordLog&& o) noexcept;
  RecordLog& operator=(RecordLog&& o) noexcept;
  RecordLog(const RecordLog&) = delete;
  RecordLog& operator=(const RecordLog&) = delete;
  ~RecordLog();

  const std::string& path() const { return path_; }
  const std::string& key() const { return key_; }
  // The records open() found, in order (create: none). Appends do not add to it.
  const std::vector<Record>& records() const { return records_; }
  // Frees the records open() read (a caller that has parsed them need not hold them twice).
  void release_records() { std::vector<Record>().swap(records_); }
  // Appends one record and fsyncs. Errors: io.
  Status append(uint32_t type, const std::vector<uint8_t>& bytes);

 private:
  RecordLog() = default;
  std::string path_, key_;
  std::vector<Record> records_;
  int fd_ = -1;
  uint64_t end_ = 0;
};

}  // namespace tvz::formats
