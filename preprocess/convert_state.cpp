// Conversion state records (FORMAT.md "Conversion state"): little endian, doubles as their
// IEEE-754 bits, so a resumed run continues from exactly the values the interrupted one had.
#include "preprocess/convert_state.hpp"

#include <bit>
#include <cstring>

namespace tvz::preprocess {

namespace {

enum RecordType : uint32_t { kRanges = 1, kStep = 2, kBlocks = 3, kCodingComplete = 4 };

struct Out {
  std::vector<uint8_t> v;
  void u32(uint32_t x) {
    for (int i = 0; i < 4; ++i) v.push_back(static_cast<uint8_t>(x >> (8 * i)));
  }
  void u64(uint64_t x) {
    for (int i = 0; i < 8; ++i) v.push_back(static_cast<uint8_t>(x >> (8 * i)));
  }
  void f64(double x) { u64(std::bit_cast<uint64_t>(x)); }
};

struct In {
  const std::vector<uint8_t>& v;
  size_t pos = 0;
  bool ok = true;
  uint64_t get(int bytes) {
    if (!ok || v.size() - pos < static_cast<size_t>(bytes)) {
      ok = false;
      return 0;
    }
    uint64_t x = 0;
    for (int i = 0; i < bytes; ++i) x |= uint64_t{v[pos + static_cast<size_t>(i)]} << (8 * i);
    pos += static_cast<size_t>(bytes);
    return x;
  }
  uint32_t u32() { return static_cast<uint32_t>(get(4)); }
  uint64_t u64() { return get(8); }
  double f64() { return std::bit_cast<double>(get(8)); }
  // A count of items of at least `item_bytes` each that the rest of the record can hold.
  bool count_fits(uint64_t count, size_t item_bytes) {
    ok = ok && count <= (v.size() - pos) / item_bytes;
    return ok;
  }
  bool done() const { return ok && pos == v.size(); }
};

constexpr size_t kRefBytes = 8 + 4 + 4 * archive::kArchiveMaxLevels + archive::kBlockStatsBytes;
constexpr size_t kSumsBytes = 8 + 8 * (4 + archive::kArchiveMaxLevels) + 8;

void put_ref(Out& o, const PayloadRef& r) {
  o.u64(r.offset);
  o.u32(r.size);
  for (uint32_t e : r.ends) o.u32(e);
  static_assert(sizeof(archive::BlockStats) == archive::kBlockStatsBytes, "BlockStats has no padding");
  uint8_t b[archive::kBlockStatsBytes];
  std::memcpy(b, &r.stats, sizeof b);
  o.v.insert(o.v.end(), b, b + sizeof b);
}

PayloadRef get_ref(In& in) {
  PayloadRef r;
  r.offset = in.u64();
  r.size = in.u32();
  for (uint32_t& e : r.ends) e = in.u32();
  uint8_t b[archive::kBlockStatsBytes];
  for (uint8_t& x : b) x = static_cast<uint8_t>(in.get(1));
  std::memcpy(&r.stats, b, sizeof b);
  return r;
}

void put_sums(Out& o, const BlockErrorSums& s) {
  o.u64(s.stored ? 1 : 0);
  o.f64(s.temporal_max);
  o.f64(s.temporal_sigma);
  for (double m : s.spatial_max) o.f64(m);
  o.f64(s.sum);
  o.f64(s.sum2);
  o.u64(static_cast<uint64_t>(s.voxels));
}

BlockErrorSums get_sums(In& in) {
  BlockErrorSums s;
  s.stored = in.u64() != 0;
  s.temporal_max = in.f64();
  s.temporal_sigma = in.f64();
  for (double& m : s.spatial_max) m = in.f64();
  s.sum = in.f64();
  s.sum2 = in.f64();
  s.voxels = static_cast<int64_t>(in.u64());
  return s;
}

}  // namespace

Result<ConvertState> ConvertState::create(const std::string& path, const std::string& key) {
  auto log = formats::RecordLog::create(path, key);
  if (!log) return log.error();
  return ConvertState(std::move(*log));
}

Result<ConvertState> ConvertState::open(const std::string& path) {
  auto log = formats::RecordLog::open(path);
  if (!log) return log.error();
  ConvertState st(std::move(*log));
  size_t index = 0;
  for (const auto& rec : st.log_.records()) {
    In in{rec.bytes};
    const std::string where = path + ": record " + std::to_string(index++);
    switch (rec.type) {
      case kRanges: {
        const uint32_t count = in.u32();
        if (st.ranges_ || !st.steps_.empty() || !in.count_fits(count, 20)) return Error{ErrorCode::corrupt, where + ": ranges out of place"};
        std::vector<Quantizer> q(count);
        for (auto& x : q) {
          x.lo = in.f64();
          x.hi = in.f64();
          x.bits = static_cast<int>(in.u32());
        }
        if (!in.done()) return Error{ErrorCode::corrupt, where + ": ranges record does not parse"};
        st.ranges_ = std::move(q);
        break;
      }
      case kStep: {
        StepTally t;
        t.step = in.u64();
        const uint32_t nf = in.u32();
        if (!st.ranges_ || t.step != st.steps_.size() || !in.count_fits(nf, 32) || nf != st.ranges_->size())
          return Error{ErrorCode::corrupt, where + ": step " + std::to_string(t.step) + " out of order (expected step " +
                                               std::to_string(st.steps_.size()) + " after the ranges)"};
        for (uint32_t f = 0; f < nf; ++f) {
          t.clamped.push_back(in.u64());
          t.voxels.push_back(in.u64());
          t.quant_err.push_back(in.f64());
          t.quant_err_all.push_back(in.f64());
        }
        if (!in.done()) return Error{ErrorCode::corrupt, where + ": step record does not parse"};
        st.steps_.push_back(std::move(t));
        break;
      }
      case kBlocks: {
        const uint32_t count = in.u32();
        if (!in.count_fits(count, 16 + 8 * 7)) return Error{ErrorCode::corrupt, where + ": block record does not parse"};
        for (uint32_t i = 0; i < count && in.ok; ++i) {
          CodedBlock cb;
          cb.field = in.u32();
          cb.block = static_cast<int64_t>(in.u64());
          const uint32_t nodes = in.u32(), steps = in.u32();
          if (!in.count_fits(uint64_t{nodes} + steps, kRefBytes + kSumsBytes)) break;
          for (uint32_t k = 0; k < nodes; ++k) cb.tree.push_back(get_ref(in));
          for (uint32_t k = 0; k < steps; ++k) cb.leaves.push_back(get_ref(in));
          for (uint32_t k = 0; k < nodes; ++k) cb.tree_sums.push_back(get_sums(in));
          for (uint32_t k = 0; k < steps; ++k) cb.leaf_sums.push_back(get_sums(in));
          cb.tsp_bytes = in.u64();
          cb.own_bytes = in.u64();
          cb.max_leaf_error = in.u64();
          for (uint64_t& m : cb.modes) m = in.u64();
          st.blocks_.push_back(std::move(cb));
        }
        if (!in.done()) return Error{ErrorCode::corrupt, where + ": block record does not parse"};
        break;
      }
      case kCodingComplete:
        st.coding_complete_ = true;
        break;
      default:
        return Error{ErrorCode::corrupt, where + ": unknown record type " + std::to_string(rec.type)};
    }
  }
  st.log_.release_records();
  return st;
}

Status ConvertState::record_ranges(const std::vector<Quantizer>& q) {
  Out o;
  o.u32(static_cast<uint32_t>(q.size()));
  for (const auto& x : q) {
    o.f64(x.lo);
    o.f64(x.hi);
    o.u32(static_cast<uint32_t>(x.bits));
  }
  return log_.append(kRanges, o.v);
}

Status ConvertState::record_step(const StepTally& t) {
  Out o;
  o.u64(t.step);
  o.u32(static_cast<uint32_t>(t.clamped.size()));
  for (size_t f = 0; f < t.clamped.size(); ++f) {
    o.u64(t.clamped[f]);
    o.u64(t.voxels[f]);
    o.f64(t.quant_err[f]);
    o.f64(t.quant_err_all[f]);
  }
  return log_.append(kStep, o.v);
}

Status ConvertState::record_blocks(const std::vector<CodedBlock>& blocks) {
  Out o;
  o.u32(static_cast<uint32_t>(blocks.size()));
  for (const auto& cb : blocks) {
    o.u32(cb.field);
    o.u64(static_cast<uint64_t>(cb.block));
    o.u32(static_cast<uint32_t>(cb.tree.size()));
    o.u32(static_cast<uint32_t>(cb.leaves.size()));
    for (const auto& r : cb.tree) put_ref(o, r);
    for (const auto& r : cb.leaves) put_ref(o, r);
    for (const auto& s : cb.tree_sums) put_sums(o, s);
    for (const auto& s : cb.leaf_sums) put_sums(o, s);
    o.u64(cb.tsp_bytes);
    o.u64(cb.own_bytes);
    o.u64(cb.max_leaf_error);
    for (uint64_t m : cb.modes) o.u64(m);
  }
  return log_.append(kBlocks, o.v);
}

Status ConvertState::record_coding_complete() { return log_.append(kCodingComplete, {}); }

}  // namespace tvz::preprocess
